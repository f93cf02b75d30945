#include "server/webhooks.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <sys/socket.h>

// The flags Debian's libcpp-httplib was built with (its pkg-config Cflags), also for builds
// that compile this file without them (tests/thread_safety_check.sh).
#ifndef CPPHTTPLIB_OPENSSL_SUPPORT
#define CPPHTTPLIB_OPENSSL_SUPPORT
#endif
#ifndef CPPHTTPLIB_ZLIB_SUPPORT
#define CPPHTTPLIB_ZLIB_SUPPORT
#endif
#ifndef CPPHTTPLIB_BROTLI_SUPPORT
#define CPPHTTPLIB_BROTLI_SUPPORT
#endif
#include <httplib.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>
#include <openssl/sha.h>
#include <openssl/x509.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <random>

#include "core/common/text.h"
#include "locd/v1/resources.pb.h"
#include "server/auth.h"
#include "server/json.h"
#include "proto/convert/convert.h"
#include "server/names.h"
#include "server/ordering.h"

namespace locd::server {
namespace {

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string Trim(const std::string& s) {
  size_t b = 0, e = s.size();
  while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
  return s.substr(b, e - b);
}

// A DNS name: labels of [a-z0-9-_], dots between.
bool IsHostName(const std::string& h) {
  if (h.empty() || h.size() > 253 || h.front() == '.' || h.back() == '.') return false;
  for (char c : h)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '.' || c == '_')) return false;
  return h.find("..") == std::string::npos;
}


bool InNet(const IpAddress& a, const IpAddress& base, int prefix) {
  if (a.v6 != base.v6) return false;
  const int bits = a.v6 ? 128 : 32;
  if (prefix > bits) return false;
  for (int i = 0; i < prefix / 8; ++i)
    if (a.bytes[i] != base.bytes[i]) return false;
  if (prefix % 8 != 0) {
    const uint8_t mask = static_cast<uint8_t>(0xff << (8 - prefix % 8));
    if ((a.bytes[prefix / 8] & mask) != (base.bytes[prefix / 8] & mask)) return false;
  }
  return true;
}

}  // namespace

// ---- addresses, allow list, URLs --------------------------------------------------------------

bool IpAddress::Parse(const std::string& text, IpAddress* out) {
  std::string t = text;
  if (t.size() >= 2 && t.front() == '[' && t.back() == ']') t = t.substr(1, t.size() - 2);
  IpAddress a;
  in_addr v4{};
  in6_addr v6{};
  if (inet_pton(AF_INET, t.c_str(), &v4) == 1) {
    std::memcpy(a.bytes, &v4, 4);
  } else if (inet_pton(AF_INET6, t.c_str(), &v6) == 1) {
    static const uint8_t kMapped[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xff, 0xff};
    if (std::memcmp(&v6, kMapped, 12) == 0) {
      std::memcpy(a.bytes, reinterpret_cast<const uint8_t*>(&v6) + 12, 4);
    } else {
      a.v6 = true;
      std::memcpy(a.bytes, &v6, 16);
    }
  } else {
    return false;
  }
  *out = a;
  return true;
}

std::string IpAddress::ToString() const {
  char buf[INET6_ADDRSTRLEN] = {};
  inet_ntop(v6 ? AF_INET6 : AF_INET, bytes, buf, sizeof buf);
  return buf;
}

bool IpAddress::IsSpecial() const {
  if (!v6) {
    const uint8_t b0 = bytes[0], b1 = bytes[1];
    return b0 == 127 || b0 == 0 || (b0 == 169 && b1 == 254) || b0 >= 224;
  }
  static const uint8_t kZero[16] = {};
  uint8_t one[16] = {};
  one[15] = 1;
  if (std::memcmp(bytes, kZero, 16) == 0 || std::memcmp(bytes, one, 16) == 0) return true;  // :: and ::1
  if (bytes[0] == 0xfe && (bytes[1] & 0xc0) == 0x80) return true;                              // fe80::/10
  return bytes[0] == 0xff;                                                                     // multicast
}

StatusOr<WebhookAllowList> WebhookAllowList::Parse(const std::string& csv) {
  WebhookAllowList l;
  l.text_ = csv;
  size_t start = 0;
  while (start <= csv.size()) {
    size_t comma = csv.find(',', start);
    if (comma == std::string::npos) comma = csv.size();
    const std::string e = Lower(Trim(csv.substr(start, comma - start)));
    start = comma + 1;
    if (e.empty()) continue;
    const std::string bad = "--webhook-allow: entry '" + e + "' ";
    const size_t slash = e.find('/');
    IpAddress a;
    if (slash != std::string::npos) {
      if (!IpAddress::Parse(e.substr(0, slash), &a))
        return Status::InvalidArgument(bad + "is not a CIDR (ADDRESS/PREFIX, e.g. 10.0.0.0/8 or fd00::/8)");
      const std::string p = e.substr(slash + 1);
      const int bits = a.v6 ? 128 : 32;
      if (p.empty() || p.size() > 3 || p.find_first_not_of("0123456789") != std::string::npos || std::stoi(p) > bits)
        return Status::InvalidArgument(bad + "has a bad prefix length (0.." + std::to_string(bits) + ")");
      l.nets_.push_back({a, std::stoi(p)});
    } else if (IpAddress::Parse(e, &a)) {
      l.nets_.push_back({a, a.v6 ? 128 : 32});
    } else if (e.rfind("*.", 0) == 0 && IsHostName(e.substr(2))) {
      l.suffixes_.push_back(e.substr(1));
    } else if (IsHostName(e)) {
      l.names_.insert(e);
    } else {
      return Status::InvalidArgument(bad + "is neither a host name, *.domain, an IP address nor a CIDR");
    }
    if (comma == csv.size()) break;
  }
  return l;
}

bool WebhookAllowList::ListsName(const std::string& host) const {
  const std::string h = Lower(host);
  if (names_.count(h)) return true;
  for (const auto& s : suffixes_)
    if (h.size() > s.size() && h.compare(h.size() - s.size(), s.size(), s) == 0) return true;
  return false;
}

bool WebhookAllowList::ListsAddress(const IpAddress& a) const {
  for (const auto& n : nets_)
    if (InNet(a, n.base, n.prefix)) return true;
  return false;
}

bool WebhookAllowList::AllowsConnection(const std::string& host, const IpAddress& a) const {
  if (ListsAddress(a)) return true;
  IpAddress literal;
  if (IpAddress::Parse(host, &literal)) return false;  // an address must be listed as such
  return ListsName(host) && !a.IsSpecial();
}

StatusOr<WebhookUrl> WebhookUrl::Parse(const std::string& url, const std::string& field) {
  auto bad = [&](const std::string& why) { return Status::InvalidArgument(field + ": '" + url + "' " + why); };
  if (url.empty()) return Status::InvalidArgument(field + ": required (an http:// or https:// URL)");
  if (url.size() > 2048) return Status::InvalidArgument(field + ": longer than 2048 characters");
  for (char c : url)
    if (static_cast<unsigned char>(c) <= 0x20 || static_cast<unsigned char>(c) >= 0x7f)
      return bad("has a space or control/non-ASCII character (percent-encode it)");
  WebhookUrl u;
  std::string rest;
  const std::string lower = Lower(url);
  if (lower.rfind("http://", 0) == 0) {
    rest = url.substr(7);
  } else if (lower.rfind("https://", 0) == 0) {
    u.https = true;
    rest = url.substr(8);
  } else {
    return bad("is not an http:// or https:// URL");
  }
  if (rest.find('#') != std::string::npos) return bad("has a fragment (#...)");
  const size_t path = rest.find_first_of("/?");
  std::string authority = rest.substr(0, path);
  u.target = path == std::string::npos ? "/" : rest.substr(path);
  if (u.target[0] == '?') u.target = "/" + u.target;
  if (authority.find('@') != std::string::npos) return bad("has user info (user@host): put credentials in the secret");
  std::string port;
  if (!authority.empty() && authority[0] == '[') {
    const size_t close = authority.find(']');
    if (close == std::string::npos) return bad("has an unterminated [IPv6] host");
    u.host = authority.substr(1, close - 1);
    std::string after = authority.substr(close + 1);
    if (!after.empty()) {
      if (after[0] != ':') return bad("has garbage after the [IPv6] host");
      port = after.substr(1);
    }
    IpAddress a;
    if (!IpAddress::Parse(u.host, &a) || !a.v6) return bad("has a bad [IPv6] host");
  } else {
    const size_t colon = authority.rfind(':');
    if (colon != std::string::npos) {
      port = authority.substr(colon + 1);
      authority = authority.substr(0, colon);
    }
    u.host = Lower(authority);
    IpAddress a;
    if (!IsHostName(u.host) && !IpAddress::Parse(u.host, &a)) return bad("has no valid host");
  }
  if (u.host.empty()) return bad("has no host");
  if (port.empty()) {
    u.port = u.https ? 443 : 80;
  } else {
    if (port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos) return bad("has a bad port");
    u.port = std::stoi(port);
    if (u.port < 1 || u.port > 65535) return bad("has a port outside 1..65535");
  }
  return u;
}

std::string WebhookUrl::HostPort() const {
  return (host.find(':') != std::string::npos ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

StatusOr<std::vector<IpAddress>> ResolveHost(const std::string& host, int port) {
  IpAddress literal;
  if (IpAddress::Parse(host, &literal)) return std::vector<IpAddress>{literal};
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  const std::string service = std::to_string(port);
  const int rc = getaddrinfo(host.c_str(), service.c_str(), &hints, &res);
  if (rc != 0) return Status::Unavailable("cannot resolve '" + host + "': " + gai_strerror(rc));
  std::vector<IpAddress> out;
  for (addrinfo* p = res; p != nullptr; p = p->ai_next) {
    char buf[INET6_ADDRSTRLEN] = {};
    const void* src = p->ai_family == AF_INET ? static_cast<const void*>(&reinterpret_cast<sockaddr_in*>(p->ai_addr)->sin_addr)
                                              : static_cast<const void*>(&reinterpret_cast<sockaddr_in6*>(p->ai_addr)->sin6_addr);
    if (p->ai_family != AF_INET && p->ai_family != AF_INET6) continue;
    inet_ntop(p->ai_family, src, buf, sizeof buf);
    IpAddress a;
    if (IpAddress::Parse(buf, &a) &&
        std::none_of(out.begin(), out.end(), [&](const IpAddress& b) { return b.ToString() == a.ToString(); }))
      out.push_back(a);
  }
  freeaddrinfo(res);
  if (out.empty()) return Status::Unavailable("cannot resolve '" + host + "': no address");
  return out;
}

// ---- conversions -------------------------------------------------------------------------------

StatusOr<WebhookSpec> WebhookSpecFromProto(const v1::Webhook& in) {
  WebhookSpec s;
  s.display_name = in.display_name();
  s.url = in.url();
  s.secret = in.secret();
  if (in.event_types_size() > 0) {
    s.enter = s.exit = false;
    for (int i = 0; i < in.event_types_size(); ++i) {
      switch (in.event_types(i)) {
        case v1::WEBHOOK_EVENT_TYPE_ZONE_ENTER: s.enter = true; break;
        case v1::WEBHOOK_EVENT_TYPE_ZONE_EXIT: s.exit = true; break;
        default:
          return Status::InvalidArgument("webhook.event_types[" + std::to_string(i) +
                                         "]: must be WEBHOOK_EVENT_TYPE_ZONE_ENTER or _ZONE_EXIT");
      }
    }
  }
  for (const auto& z : in.zones()) s.zones.insert(z);
  for (const auto& d : in.devices()) s.devices.insert(d);
  return s;
}

void WebhookSpecToProto(const WebhookSpec& spec, bool with_secret, v1::Webhook* out) {
  out->set_name(spec.name());
  out->set_display_name(spec.display_name);
  out->set_url(spec.url);
  if (with_secret) out->set_secret(spec.secret);
  out->set_secret_hint(spec.secret.size() >= 4 ? spec.secret.substr(spec.secret.size() - 4) : "");
  if (spec.enter != spec.exit)
    out->add_event_types(spec.enter ? v1::WEBHOOK_EVENT_TYPE_ZONE_ENTER : v1::WEBHOOK_EVENT_TYPE_ZONE_EXIT);
  for (const auto& z : spec.zones) out->add_zones(z);
  for (const auto& d : spec.devices) out->add_devices(d);
  convert::SetTimestampNanos(spec.create_ns, out->mutable_create_time());
}

void WebhookStatsToProto(const WebhookStats& s, v1::WebhookStatus* out) {
  out->set_delivered(s.delivered);
  out->set_failed_attempts(s.failed_attempts);
  out->set_dropped(s.dropped);
  out->set_queued(s.queued);
  out->set_consecutive_failures(s.consecutive_failures);
  out->set_last_error(s.last_error);
  if (s.last_error_ns != 0) convert::SetTimestampNanos(s.last_error_ns, out->mutable_last_error_time());
  if (s.last_success_ns != 0) convert::SetTimestampNanos(s.last_success_ns, out->mutable_last_success_time());
}

// ---- payload ----------------------------------------------------------------------------------

std::string WebhookSpec::name() const { return SiteResource(tenant, site) + "/webhooks/" + id; }
std::string WebhookSpec::site_name() const { return SiteResource(tenant, site); }

std::string WebhookSignature(const std::string& secret, const std::string& body) {
  unsigned char mac[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  HMAC(EVP_sha256(), secret.data(), static_cast<int>(secret.size()),
       reinterpret_cast<const unsigned char*>(body.data()), body.size(), mac, &len);
  return "sha256=" + Hex(mac, len);
}

std::string WebhookEventId(const ZoneEventRecord& ev) {
  std::string key = ev.device_name;
  key.push_back('\0');
  key += ev.zone;
  key.push_back('\0');
  key += ev.enter ? "enter" : "exit";
  key.push_back('\0');
  key += std::to_string(ev.t_ns);
  unsigned char d[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(key.data()), key.size(), d);
  return Hex(d, 16);
}

std::string WebhookPayload(const WebhookSpec& spec, const ZoneEventRecord& ev, uint64_t sequence) {
  std::string j = "{\"event_id\":";
  AppendJsonString(WebhookEventId(ev), &j);
  j += ",\"type\":";
  AppendJsonString(ev.enter ? "zone.enter" : "zone.exit", &j);
  j += ",\"tenant\":";
  AppendJsonString(spec.tenant, &j);
  j += ",\"site\":";
  AppendJsonString(spec.site_name(), &j);
  j += ",\"device\":";
  AppendJsonString(ev.device_name, &j);
  j += ",\"device_id\":";
  AppendJsonString(ev.device_id, &j);
  j += ",\"zone\":";
  AppendJsonString(ev.zone, &j);
  j += ",\"enter\":";
  j += ev.enter ? "true" : "false";
  j += ",\"time\":";
  AppendJsonString(FormatUtc(ev.t_ns), &j);
  j += ",\"time_ns\":" + std::to_string(ev.t_ns);
  char xy[96];
  std::snprintf(xy, sizeof xy, ",\"x\":%.17g,\"y\":%.17g", std::isfinite(ev.x) ? ev.x : 0.0,
                std::isfinite(ev.y) ? ev.y : 0.0);
  j += xy;
  j += ",\"webhook\":";
  AppendJsonString(spec.name(), &j);
  j += ",\"sequence\":" + std::to_string(sequence);
  j += "}";
  return j;
}

std::string NewWebhookSecret() {
  unsigned char b[32];
  if (RAND_bytes(b, sizeof b) != 1) {
    std::random_device rd;
    for (auto& c : b) c = static_cast<unsigned char>(rd());
  }
  return Hex(b, sizeof b);
}

// ---- dispatcher -------------------------------------------------------------------------------

struct WebhookDispatcher::Target {
  Target(WebhookSpec s, WebhookUrl u, std::shared_ptr<TenantUsage> us)
      : spec(std::move(s)), name(spec.name()), url(std::move(u)), usage(std::move(us)) {}
  // Constant after construction.
  const WebhookSpec spec;
  const std::string name;
  const WebhookUrl url;
  const std::shared_ptr<TenantUsage> usage;  // never null

  struct Pending {
    uint64_t seq;
    ZoneEventRecord ev;
  };
  std::mutex mu;
  std::condition_variable cv;
  // Protected by mu.
  std::deque<Pending> q;
  uint64_t next_seq = 1;
  bool stop = false;
  std::chrono::steady_clock::time_point drain_until{};  // with stop: deliver until then
  WebhookStats stats;
  std::thread thread;
  std::atomic<bool> done{false};

  bool Matches(const ZoneEventRecord& ev) const {
    if (ev.enter ? !spec.enter : !spec.exit) return false;
    if (!spec.zones.empty() && !spec.zones.count(ev.zone)) return false;
    return spec.devices.empty() || spec.devices.count(ev.device_id) > 0;
  }
  // Drops every queued event (mu held).
  void DropAll() {
    const auto n = q.size();
    q.clear();
    stats.dropped += n;
    stats.queued = 0;
    usage->webhook_dropped.fetch_add(n, std::memory_order_relaxed);
    usage->webhook_queued.fetch_sub(static_cast<int64_t>(n), std::memory_order_relaxed);
  }
};

WebhookDispatcher::WebhookDispatcher(Options options) : options_(std::move(options)) {}

WebhookDispatcher::~WebhookDispatcher() { Stop(); }

Status WebhookDispatcher::Validate(WebhookSpec* spec) const {
  LOCD_RETURN_IF_ERROR(ValidateId(spec->id, "webhook_id"));
  LOCD_ASSIGN_OR_RETURN(WebhookUrl u, WebhookUrl::Parse(spec->url, "webhook.url"));
  if (spec->secret.empty()) spec->secret = NewWebhookSecret();
  if (spec->secret.size() < 16 || spec->secret.size() > 256)
    return Status::InvalidArgument("webhook.secret: must be 16..256 characters (empty = generated)");
  if (!spec->enter && !spec->exit) return Status::InvalidArgument("webhook.event_types: no event type left");
  if (spec->display_name.size() > 256) return Status::InvalidArgument("webhook.display_name: longer than 256 characters");
  if (spec->zones.size() > 1000) return Status::InvalidArgument("webhook.zones: more than 1000 zone ids");
  if (spec->devices.size() > 1000) return Status::InvalidArgument("webhook.devices: more than 1000 device ids");
  for (const auto& z : spec->zones)
    if (z.empty() || z.size() > 256) return Status::InvalidArgument("webhook.zones: '" + z + "' is not a zone id");
  for (const auto& d : spec->devices) LOCD_RETURN_IF_ERROR(ValidateId(d, "webhook.devices"));
  const std::string refused = "webhook.url: host '" + u.host +
                              "' is not allowed by the server's --webhook-allow (the operator lists the hosts and "
                              "CIDRs webhooks may call";
  if (options_.allow.empty()) return Status::PermissionDenied(refused + "; it lists none)");
  IpAddress literal;
  if (IpAddress::Parse(u.host, &literal)) {
    if (!options_.allow.ListsAddress(literal)) return Status::PermissionDenied(refused + ")");
    return Status::Ok();
  }
  if (options_.allow.ListsName(u.host)) return Status::Ok();
  auto addrs = ResolveHost(u.host, u.port);
  if (addrs.ok())
    for (const auto& a : *addrs)
      if (options_.allow.ListsAddress(a)) return Status::Ok();
  return Status::PermissionDenied(refused + (addrs.ok() ? "; it resolves to " + addrs->front().ToString() + ")"
                                                        : "; " + addrs.status().message() + ")"));
}

void WebhookDispatcher::Add(const WebhookSpec& spec, std::shared_ptr<TenantUsage> usage) {
  auto u = WebhookUrl::Parse(spec.url, "url");
  if (!usage) usage = std::make_shared<TenantUsage>(spec.tenant);
  auto t = std::make_shared<Target>(spec, u.ok() ? *u : WebhookUrl{}, std::move(usage));
  if (!u.ok()) {
    t->stats.last_error = u.status().message();  // a stored URL this version cannot parse
    t->stats.last_error_ns = WallNowNs();
  }
  std::shared_ptr<Target> old;
  {
    std::lock_guard<std::mutex> l(mu_);
    if (stopped_) return;
    auto it = targets_.find(t->name);
    if (it != targets_.end()) old = it->second;
    targets_[t->name] = t;
    auto list = std::make_shared<std::vector<std::shared_ptr<Target>>>();
    auto s = by_site_.find(spec.site_name());
    if (s != by_site_.end())
      for (const auto& x : *s->second)
        if (x->name != t->name) list->push_back(x);
    list->push_back(t);
    by_site_[spec.site_name()] = std::move(list);
    t->thread = std::thread([this, t] { Run(t); });
  }
  if (old) Retire(old);
  JoinRetired(false);
}

bool WebhookDispatcher::Remove(const std::string& name) {
  std::shared_ptr<Target> t;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = targets_.find(name);
    if (it == targets_.end()) return false;
    t = it->second;
    targets_.erase(it);
    auto s = by_site_.find(t->spec.site_name());
    if (s != by_site_.end()) {
      auto list = std::make_shared<std::vector<std::shared_ptr<Target>>>();
      for (const auto& x : *s->second)
        if (x != t) list->push_back(x);
      if (list->empty())
        by_site_.erase(s);
      else
        s->second = std::move(list);
    }
  }
  Retire(t);
  JoinRetired(false);
  return true;
}

void WebhookDispatcher::RemoveSite(const std::string& site_name) {
  std::vector<std::shared_ptr<Target>> gone;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto s = by_site_.find(site_name);
    if (s == by_site_.end()) return;
    gone = *s->second;
    by_site_.erase(s);
    for (const auto& t : gone) targets_.erase(t->name);
  }
  for (auto& t : gone) Retire(t);
  JoinRetired(false);
}

void WebhookDispatcher::Retire(std::shared_ptr<Target> t) {
  {
    std::lock_guard<std::mutex> l(t->mu);
    t->stop = true;
    t->drain_until = {};
    t->DropAll();
  }
  t->cv.notify_all();
  std::lock_guard<std::mutex> l(mu_);
  retired_.push_back(std::move(t));
}

void WebhookDispatcher::JoinRetired(bool all) {
  std::vector<std::shared_ptr<Target>> join;
  {
    std::lock_guard<std::mutex> l(mu_);
    for (auto it = retired_.begin(); it != retired_.end();) {
      if (all || (*it)->done.load()) {
        join.push_back(std::move(*it));
        it = retired_.erase(it);
      } else {
        ++it;
      }
    }
  }
  // A thread in a network call ends within the timeouts; only Stop() waits for that.
  for (auto& t : join)
    if (t->thread.joinable()) t->thread.join();
}

bool WebhookDispatcher::Get(const std::string& name, WebhookSpec* spec, WebhookStats* stats) const {
  std::shared_ptr<Target> t;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = targets_.find(name);
    if (it == targets_.end()) return false;
    t = it->second;
  }
  if (spec != nullptr) *spec = t->spec;
  if (stats != nullptr) {
    std::lock_guard<std::mutex> l(t->mu);
    *stats = t->stats;
    stats->queued = t->q.size();
  }
  return true;
}

std::vector<std::string> WebhookDispatcher::List(const std::string& site_name) const {
  std::vector<std::string> out;
  std::lock_guard<std::mutex> l(mu_);
  auto s = by_site_.find(site_name);
  if (s == by_site_.end()) return out;
  for (const auto& t : *s->second) out.push_back(t->spec.id);
  std::sort(out.begin(), out.end());
  return out;
}

int64_t WebhookDispatcher::CountTenant(const std::string& tenant) const {
  std::lock_guard<std::mutex> l(mu_);
  int64_t n = 0;
  for (const auto& [name, t] : targets_) n += t->spec.tenant == tenant ? 1 : 0;
  return n;
}

void WebhookDispatcher::OnZoneEvent(const std::string& site_name, const ZoneEventRecord& ev) {
  std::shared_ptr<const std::vector<std::shared_ptr<Target>>> list;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto s = by_site_.find(site_name);
    if (s == by_site_.end()) return;
    list = s->second;
  }
  for (const auto& t : *list) {
    if (!t->Matches(ev)) continue;
    {
      std::lock_guard<std::mutex> l(t->mu);
      if (t->stop) continue;
      if (t->q.size() >= options_.queue_capacity) {  // the oldest goes
        t->q.pop_front();
        ++t->stats.dropped;
        t->usage->webhook_dropped.fetch_add(1, std::memory_order_relaxed);
      } else {
        t->usage->webhook_queued.fetch_add(1, std::memory_order_relaxed);
      }
      t->q.push_back({t->next_seq++, ev});
    }
    t->cv.notify_one();
  }
}

void WebhookDispatcher::Stop() {
  std::vector<std::shared_ptr<Target>> all;
  {
    std::lock_guard<std::mutex> l(mu_);
    if (stopped_) return;
    stopped_ = true;
    for (auto& [name, t] : targets_) all.push_back(t);
    targets_.clear();
    by_site_.clear();
  }
  const auto until = std::chrono::steady_clock::now() + options_.shutdown_drain;
  for (auto& t : all) {
    {
      std::lock_guard<std::mutex> l(t->mu);
      t->stop = true;
      t->drain_until = until;
    }
    t->cv.notify_all();
  }
  uint64_t dropped_before = 0, dropped_after = 0;
  for (auto& t : all) {
    std::lock_guard<std::mutex> l(t->mu);
    dropped_before += t->stats.dropped;
  }
  for (auto& t : all)
    if (t->thread.joinable()) t->thread.join();
  for (auto& t : all) dropped_after += t->stats.dropped;  // the threads are gone
  if (dropped_after > dropped_before)
    spdlog::warn("webhooks: {} queued zone events were not delivered before shutdown (counted as dropped)",
                 dropped_after - dropped_before);
  JoinRetired(true);
}

void WebhookDispatcher::Run(std::shared_ptr<Target> t) {
  std::mt19937_64 rng(std::hash<std::string>()(t->name) ^ static_cast<uint64_t>(WallNowNs()));
  uint64_t head_seq = 0, attempt = 0;
  std::unique_lock<std::mutex> l(t->mu);
  while (true) {
    t->cv.wait(l, [&] { return t->stop || !t->q.empty(); });
    if (t->stop && (t->q.empty() || std::chrono::steady_clock::now() >= t->drain_until)) break;
    Target::Pending p = t->q.front();
    if (p.seq != head_seq) {
      head_seq = p.seq;
      attempt = 0;
    }
    ++attempt;
    l.unlock();
    const std::string body = WebhookPayload(t->spec, p.ev, p.seq);
    const std::string error = Attempt(*t, body, WebhookEventId(p.ev), attempt);
    l.lock();
    if (error.empty()) {
      if (!t->q.empty() && t->q.front().seq == p.seq) {  // not pushed out meanwhile
        t->q.pop_front();
        t->usage->webhook_queued.fetch_sub(1, std::memory_order_relaxed);
      }
      ++t->stats.delivered;
      t->stats.consecutive_failures = 0;
      t->stats.last_success_ns = WallNowNs();
      t->usage->webhook_delivered.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    ++t->stats.failed_attempts;
    ++t->stats.consecutive_failures;
    t->stats.last_error = error;
    t->stats.last_error_ns = WallNowNs();
    t->usage->webhook_failed_attempts.fetch_add(1, std::memory_order_relaxed);
    if (t->stop) break;  // draining: no retries
    // Exponential backoff, bounded, with "equal jitter": [d/2, d].
    const double base = static_cast<double>(options_.retry_min.count());
    const double cap = static_cast<double>(std::max(options_.retry_min, options_.retry_max).count());
    const double d = std::min(cap, base * std::pow(2.0, static_cast<double>(std::min<uint64_t>(attempt - 1, 30))));
    const double wait_ms = std::uniform_real_distribution<double>(d / 2, d)(rng);
    t->cv.wait_for(l, std::chrono::microseconds(static_cast<int64_t>(wait_ms * 1000)), [&] { return t->stop; });
  }
  if (!t->q.empty()) t->DropAll();
  t->done.store(true);
}

std::string WebhookDispatcher::Attempt(Target& t, const std::string& body, const std::string& event_id,
                                       uint64_t attempt) {
  const WebhookUrl& u = t.url;
  if (u.host.empty()) return "url: cannot be parsed";
  // Resolve once, check the address, connect to exactly that address.
  auto addrs = ResolveHost(u.host, u.port);
  if (!addrs.ok()) return addrs.status().message();
  const IpAddress* chosen = nullptr;
  for (const auto& a : *addrs)
    if (options_.allow.AllowsConnection(u.host, a)) {
      chosen = &a;
      break;
    }
  if (chosen == nullptr)
    return "destination '" + u.host + "' resolved to " + addrs->front().ToString() +
           ", which --webhook-allow does not allow (not delivered)";
  const std::string ip = chosen->ToString();
  std::unique_ptr<httplib::ClientImpl> cli;
  httplib::SSLClient* tls = nullptr;
  if (u.https) {
    auto ssl = std::make_unique<httplib::SSLClient>(u.host, u.port);
    tls = ssl.get();
    ssl->enable_server_certificate_verification(true);  // chain and host name (the URL's)
    if (!options_.ca_file.empty()) ssl->set_ca_cert_path(options_.ca_file);
    cli = std::move(ssl);
  } else {
    cli = std::make_unique<httplib::ClientImpl>(u.host, u.port);
  }
  cli->set_hostname_addr_map({{u.host, ip}});
  cli->set_follow_location(false);
  cli->set_keep_alive(false);
  const auto ct = options_.connect_timeout;
  const auto rt = options_.response_timeout;
  cli->set_connection_timeout(std::chrono::duration_cast<std::chrono::microseconds>(ct));
  cli->set_read_timeout(std::chrono::duration_cast<std::chrono::microseconds>(rt));
  cli->set_write_timeout(std::chrono::duration_cast<std::chrono::microseconds>(rt));
  const std::string ts = std::to_string(WallNowNs() / 1'000'000'000);
  httplib::Headers headers = {
      {"User-Agent", "locd-webhook/1"},
      {"X-Locd-Event-Id", event_id},
      {"X-Locd-Webhook", t.name},
      {"X-Locd-Timestamp", ts},
      {"X-Locd-Delivery-Attempt", std::to_string(attempt)},
      {"X-Locd-Signature", WebhookSignature(t.spec.secret, body)},
  };
  auto res = cli->Post(u.target, headers, body, "application/json");
  const std::string where = " from " + u.HostPort() + (ip != u.host ? " (" + ip + ")" : "");
  if (!res) {
    if (tls != nullptr && res.error() == httplib::Error::SSLServerVerification) {
      const long v = tls->get_openssl_verify_result();
      const std::string roots = options_.ca_file.empty() ? "the system's roots" : "--webhook-ca-file '" + options_.ca_file + "'";
      return "POST " + u.HostPort() + ": TLS: the server certificate " +
             (v != X509_V_OK ? std::string("does not verify against ") + roots + ": " + X509_verify_cert_error_string(v)
                             : "is not for host '" + u.host + "'") +
             " (not delivered)";
    }
    if (res.error() == httplib::Error::SSLLoadingCerts)
      return "POST " + u.HostPort() + ": TLS: cannot load the CA bundle " +
             (options_.ca_file.empty() ? std::string("of the system") : "--webhook-ca-file '" + options_.ca_file + "'");
    if (res.error() == httplib::Error::SSLConnection)
      return "POST " + u.HostPort() + ": TLS handshake failed";
    return "POST " + u.HostPort() + ": " + httplib::to_string(res.error());
  }
  if (res->status >= 200 && res->status < 300) return "";
  if (res->status >= 300 && res->status < 400)
    return "HTTP " + std::to_string(res->status) + where + ": a redirect (redirects are not followed)";
  return "HTTP " + std::to_string(res->status) + where;
}

}  // namespace locd::server
