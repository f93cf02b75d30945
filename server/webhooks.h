// Zone webhooks: every zone enter/exit of a site is POSTed as signed JSON to the site's webhook
// targets (docs/api.md "Webhooks", docs/operations.md "Webhooks", docs/architecture.md).
//
// - WebhookAllowList: the operator's --webhook-allow (host names, "*.domain", IPv4/IPv6
//   addresses and CIDRs). Nothing is allowed by default. A URL is checked at creation (its host
//   listed by name, an address inside a listed CIDR, or a name resolving into one) and again at
//   every delivery against the address it resolved to: the delivery resolves once, checks that
//   address and connects to it (no second lookup a DNS rebinding could answer differently).
//   Redirects are never followed (a 3xx is a failed attempt).
// - WebhookDispatcher: owns one Target per webhook — a bounded FIFO of events (the oldest
//   dropped and counted when full) and one delivery thread with its own connection and
//   timeouts, so a slow or dead receiver delays only its own queue. Events are delivered in
//   order, at least once while the server runs: a failed attempt is retried with exponential
//   backoff and jitter, bounded by retry_max, until it succeeds or is pushed out of the queue.
//   The producer (a shard worker, through WatchHub's ZoneEventListener) only matches the
//   filters and appends to the queues under a short mutex; it never formats, signs or waits.
//
// The durable configuration lives in the catalog (server/catalog.h: CreateWebhook etc., the
// "w/" keys of the store); the dispatcher holds the live copy and the delivery state, which is
// in memory only (docs/operations.md "Webhooks": what at-least-once means across a restart).
//
// Thread safety: all public members are thread-safe. Lock order: WebhookDispatcher::mu_ before
// Target::mu_; no lock is held during a network call.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include "core/common/status.h"
#include "server/device.h"
#include "server/quota.h"
#include "server/watch_hub.h"

namespace locd::v1 {
class Webhook;
class WebhookStatus;
}  // namespace locd::v1

namespace locd::server {

// An IPv4 or IPv6 address (IPv4 stored as such; IPv4-mapped IPv6 is folded to IPv4).
struct IpAddress {
  bool v6 = false;
  uint8_t bytes[16] = {};
  // Parses a literal ("10.0.0.1", "::1", "[::1]"); false if it is not one.
  static bool Parse(const std::string& text, IpAddress* out);
  std::string ToString() const;
  // Loopback, unspecified, link-local (169.254/16 — cloud metadata — and fe80::/10) or
  // multicast: never reached through a name-only allow entry.
  bool IsSpecial() const;
};

class WebhookAllowList {
 public:
  WebhookAllowList() = default;  // allows nothing
  // "host,*.domain,10.0.0.0/8,192.168.1.5,::1,fd00::/8" (spaces ignored). INVALID_ARGUMENT
  // naming a malformed entry.
  static StatusOr<WebhookAllowList> Parse(const std::string& csv);

  bool empty() const { return names_.empty() && suffixes_.empty() && nets_.empty(); }
  // The host (a name, case-insensitive) is listed by name or by a "*.domain" entry.
  bool ListsName(const std::string& host) const;
  // The address is inside a listed address or CIDR.
  bool ListsAddress(const IpAddress& a) const;
  // Whether a connection to `a` for a URL whose host is `host` is allowed: `a` is inside a
  // listed CIDR, or `host` is listed by name and `a` is not special (IsSpecial).
  bool AllowsConnection(const std::string& host, const IpAddress& a) const;
  // The entries as given (for messages and logs).
  const std::string& text() const { return text_; }

 private:
  struct Net {
    IpAddress base;
    int prefix = 0;
  };
  std::string text_;
  std::set<std::string> names_;
  std::vector<std::string> suffixes_;  // ".domain" of "*.domain"
  std::vector<Net> nets_;
};

// A parsed http(s) URL.
struct WebhookUrl {
  bool https = false;
  std::string host;  // a name, or an address without brackets
  int port = 0;
  std::string target;  // path and query, "/" at least
  // Parses and checks an http:// or https:// URL (no user info, no fragment, <= 2048
  // characters). INVALID_ARGUMENT naming `field`.
  static StatusOr<WebhookUrl> Parse(const std::string& url, const std::string& field);
  std::string HostPort() const;  // "host:port" ("[v6]:port")
};

// Resolves `host` (one getaddrinfo call; a literal is parsed without DNS). UNAVAILABLE naming
// the host if it does not resolve.
StatusOr<std::vector<IpAddress>> ResolveHost(const std::string& host, int port);

// One webhook's configuration (catalog).
struct WebhookSpec {
  std::string tenant, site, id;  // site = site id
  std::string display_name;
  std::string url;
  std::string secret;
  bool enter = true, exit = true;  // which events
  std::set<std::string> zones;     // zone ids; empty = all
  std::set<std::string> devices;   // device ids; empty = all
  int64_t create_ns = 0;
  std::string name() const;        // tenants/t/sites/s/webhooks/w
  std::string site_name() const;   // tenants/t/sites/s
};

// Delivery counters of one webhook.
struct WebhookStats {
  uint64_t delivered = 0, failed_attempts = 0, dropped = 0, queued = 0, consecutive_failures = 0;
  std::string last_error;
  int64_t last_error_ns = 0, last_success_ns = 0;
};

// API/store message <-> spec. FromProto reads display_name, url, secret, event_types, zones,
// devices (INVALID_ARGUMENT naming webhook.<field>); the ids come from the caller.
StatusOr<WebhookSpec> WebhookSpecFromProto(const v1::Webhook& in);
// The secret only if with_secret (the store; CreateWebhook's answer); secret_hint always.
void WebhookSpecToProto(const WebhookSpec& spec, bool with_secret, v1::Webhook* out);
void WebhookStatsToProto(const WebhookStats& s, v1::WebhookStatus* out);

// "sha256=" + hex HMAC-SHA256(secret, body): the X-Locd-Signature header.
std::string WebhookSignature(const std::string& secret, const std::string& body);
// The event's id: 32 hex digits of SHA-256 over (device, zone, enter/exit, device time), so the
// same transition re-produced by the log replay after a restart has the same id.
std::string WebhookEventId(const ZoneEventRecord& ev);
// The JSON body POSTed for `ev` (docs/api.md "Webhooks" has the schema).
std::string WebhookPayload(const WebhookSpec& spec, const ZoneEventRecord& ev, uint64_t sequence);
// A random secret (32 bytes as 64 hex digits).
std::string NewWebhookSecret();

class WebhookDispatcher final : public ZoneEventListener {
 public:
  struct Options {
    WebhookAllowList allow;
    size_t queue_capacity = 10'000;                       // events per webhook (--webhook-queue)
    std::chrono::milliseconds connect_timeout{2000};
    std::chrono::milliseconds response_timeout{5000};     // send and receive (--webhook-timeout-ms)
    std::chrono::milliseconds retry_min{500};             // first retry after ~this
    std::chrono::milliseconds retry_max{60'000};          // backoff bound (--webhook-retry-max-ms)
    std::chrono::milliseconds shutdown_drain{2000};       // Stop(): deliver what is queued for this long
    std::string ca_file;  // https:// targets: PEM roots to verify against (--webhook-ca-file; empty = system's)
  };
  explicit WebhookDispatcher(Options options);
  ~WebhookDispatcher() override;  // Stop()
  WebhookDispatcher(const WebhookDispatcher&) = delete;
  WebhookDispatcher& operator=(const WebhookDispatcher&) = delete;

  const Options& options() const { return options_; }

  // Checks a new webhook: ids, URL, secret (generated if empty), filters, and the URL's host
  // against the allow list (PERMISSION_DENIED naming the host and --webhook-allow; a host name
  // that is not listed is resolved once and allowed if an address is inside a listed CIDR).
  Status Validate(WebhookSpec* spec) const;
  // Starts delivering to `spec` (create, or restore at recovery: no allow-list check then;
  // deliveries are checked). `usage` receives the tenant's counters.
  void Add(const WebhookSpec& spec, std::shared_ptr<TenantUsage> usage);
  // Stops a webhook (its queued events are dropped and counted). Returns false if unknown.
  bool Remove(const std::string& name);
  // Stops every webhook of a site (site or tenant deleted).
  void RemoveSite(const std::string& site_name);

  // The spec (secret included) and counters; false if unknown.
  bool Get(const std::string& name, WebhookSpec* spec, WebhookStats* stats) const;
  // Webhook names of a site, sorted.
  std::vector<std::string> List(const std::string& site_name) const;
  int64_t CountTenant(const std::string& tenant) const;

  // ZoneEventListener (a shard worker): enqueues `ev` for every matching webhook of the site.
  void OnZoneEvent(const std::string& site_name, const ZoneEventRecord& ev) override;

  // Delivers what is queued for at most shutdown_drain, then stops every delivery thread (the
  // rest is dropped and counted). Idempotent; later events are dropped.
  void Stop();

 private:
  struct Target;
  void Run(std::shared_ptr<Target> t);
  // One POST attempt; returns "" on a 2xx, else the error.
  std::string Attempt(Target& t, const std::string& body, const std::string& event_id, uint64_t attempt);
  void Retire(std::shared_ptr<Target> t);
  void JoinRetired(bool all);

  const Options options_;
  mutable std::mutex mu_;
  // Protected by mu_.
  std::map<std::string, std::shared_ptr<Target>> targets_;  // by webhook name
  // site name -> its targets (copy-on-write, read by the producers).
  std::unordered_map<std::string, std::shared_ptr<const std::vector<std::shared_ptr<Target>>>> by_site_;
  std::vector<std::shared_ptr<Target>> retired_;  // stopping; joined later
  bool stopped_ = false;
};

}  // namespace locd::server
