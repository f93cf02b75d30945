#include "server/http_api.h"

#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/time_util.h>

#include <algorithm>
#include <charconv>
#include <condition_variable>
#include <initializer_list>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/text.h"
#include "server/convert.h"
#include "server/json.h"
#include "server/key_limiter.h"
#include "server/metrics.h"
#include "server/names.h"
#include "server/ordering.h"
#include "server/quota.h"
#include "server/reads.h"
#include "server/thread_annotations.h"
#include "server/watch_hub.h"

namespace locd::server {

namespace {

using google::protobuf::Message;

const char* GrpcCodeName(int code) {
  static const char* const kNames[] = {"OK",
                                       "CANCELLED",
                                       "UNKNOWN",
                                       "INVALID_ARGUMENT",
                                       "DEADLINE_EXCEEDED",
                                       "NOT_FOUND",
                                       "ALREADY_EXISTS",
                                       "PERMISSION_DENIED",
                                       "RESOURCE_EXHAUSTED",
                                       "FAILED_PRECONDITION",
                                       "ABORTED",
                                       "OUT_OF_RANGE",
                                       "UNIMPLEMENTED",
                                       "INTERNAL",
                                       "UNAVAILABLE",
                                       "DATA_LOSS",
                                       "UNAUTHENTICATED"};
  return code >= 0 && code <= 16 ? kNames[code] : "UNKNOWN";
}

// The proto3 JSON mapping of `m`, default values included (a consumer never has to know that
// a missing "x" means 0): server/json.h.
std::string ToJson(const Message& m) { return ProtoJson(m); }

HttpResponse Json(std::string body) { return HttpResponse{200, "application/json", std::move(body)}; }

HttpResponse JsonOf(const Status& st, const Message& m) { return st.ok() ? Json(ToJson(m)) : JsonError(st); }

// A JSON object from (name, value) pairs, values as google.protobuf.Value.
std::string JsonObject(std::initializer_list<std::pair<const char*, google::protobuf::Value>> fields) {
  google::protobuf::Struct s;
  for (const auto& [k, v] : fields) (*s.mutable_fields())[k] = v;
  return ToJson(s);
}
google::protobuf::Value Str(std::string v) {
  google::protobuf::Value x;
  x.set_string_value(std::move(v));
  return x;
}
google::protobuf::Value Num(double v) {
  google::protobuf::Value x;
  x.set_number_value(v);
  return x;
}
google::protobuf::Value Bool(bool v) {
  google::protobuf::Value x;
  x.set_bool_value(v);
  return x;
}

// The query parameters of one request, checked against the resource's known ones.
class Params {
 public:
  static StatusOr<Params> Parse(const std::string& query, std::initializer_list<const char*> known) {
    LOCD_ASSIGN_OR_RETURN(auto values, ParseQuery(query));
    for (const auto& [k, v] : values) {
      if (k == "key" || k == "api_key" || k == "apiKey" || k == "access_token")
        return Status::InvalidArgument("query parameter '" + k +
                                       "': API keys are not accepted in the URL (URLs end up in logs): send "
                                       "'Authorization: Bearer <key>'");
      bool ok = false;
      std::string names;
      for (const char* n : known) {
        ok = ok || k == n;
        names += (names.empty() ? "" : ", ") + std::string(n);
      }
      if (!ok)
        return Status::InvalidArgument("query parameter '" + EscapeForMessage(k) + "': unknown for this resource" +
                                       (names.empty() ? std::string(" (it takes none)") : " (known: " + names + ")"));
    }
    Params p;
    p.values_ = std::move(values);
    return p;
  }

  const std::string* Get(const char* name) const {
    auto it = values_.find(name);
    return it == values_.end() ? nullptr : &it->second;
  }
  StatusOr<int32_t> Int(const char* name) const {
    const std::string* v = Get(name);
    if (v == nullptr) return 0;
    int32_t out = 0;
    auto [end, ec] = std::from_chars(v->data(), v->data() + v->size(), out);
    if (ec != std::errc() || end != v->data() + v->size() || v->empty())
      return Status::InvalidArgument(std::string(name) + ": '" + EscapeForMessage(*v) + "' is not an integer");
    return out;
  }
  StatusOr<double> Double(const char* name) const {
    const std::string* v = Get(name);
    if (v == nullptr) return 0.0;
    char* end = nullptr;
    const double out = std::strtod(v->c_str(), &end);
    if (v->empty() || end != v->c_str() + v->size())
      return Status::InvalidArgument(std::string(name) + ": '" + EscapeForMessage(*v) + "' is not a number");
    return out;
  }
  StatusOr<bool> Flag(const char* name, bool dflt) const {
    const std::string* v = Get(name);
    if (v == nullptr) return dflt;
    if (*v == "true" || *v == "1" || v->empty()) return true;
    if (*v == "false" || *v == "0") return false;
    return Status::InvalidArgument(std::string(name) + ": '" + EscapeForMessage(*v) + "' is not true or false");
  }
  // RFC 3339 ("2026-12-15T16:00:00Z", "...T16:00:00.250+01:00"); nullopt if absent.
  StatusOr<std::optional<google::protobuf::Timestamp>> Time(const char* name) const {
    const std::string* v = Get(name);
    if (v == nullptr) return std::optional<google::protobuf::Timestamp>();
    google::protobuf::Timestamp ts;
    if (!google::protobuf::util::TimeUtil::FromString(*v, &ts))
      return Status::InvalidArgument(std::string(name) + ": '" + EscapeForMessage(*v) +
                                     "' is not an RFC 3339 time (e.g. 2026-12-15T16:00:00Z)");
    return std::optional<google::protobuf::Timestamp>(ts);
  }
  // pageSize and pageToken into a List request.
  template <class Req>
  Status Page(Req* r) const {
    LOCD_ASSIGN_OR_RETURN(const int32_t size, Int("pageSize"));
    r->set_page_size(size);
    if (const std::string* t = Get("pageToken")) r->set_page_token(*t);
    return Status::Ok();
  }
  // A comma-separated list ("a,b"); empty if absent.
  std::vector<std::string> List(const char* name) const {
    std::vector<std::string> out;
    const std::string* v = Get(name);
    if (v == nullptr) return out;
    std::string_view s = *v;
    while (!s.empty()) {
      const size_t comma = s.find(',');
      if (comma != 0) out.emplace_back(s.substr(0, comma));
      if (comma == std::string_view::npos) break;
      s.remove_prefix(comma + 1);
    }
    return out;
  }
  // An enum given by its name, with or without the type's prefix ("VEHICLE", "DEVICE_KIND_VEHICLE").
  template <class E, class ParseFn>
  StatusOr<E> Enum(const char* name, const char* prefix, ParseFn parse) const {
    const std::string* v = Get(name);
    if (v == nullptr) return static_cast<E>(0);
    E out{};
    if (parse(*v, &out) || parse(prefix + *v, &out)) return out;
    return Status::InvalidArgument(std::string(name) + ": unknown value '" + EscapeForMessage(*v) + "'");
  }

 private:
  std::map<std::string, std::string> values_;
};

#define LOCD_PARAMS(var, req, ...)                                              \
  auto var##_or = Params::Parse((req).query, {__VA_ARGS__});                     \
  if (!var##_or.ok()) return JsonError(var##_or.status());                       \
  [[maybe_unused]] const Params& var = *var##_or

#define LOCD_HTTP_ASSIGN(lhs, expr)                                             \
  auto LOCD_CONCAT(_http_, __LINE__) = (expr);                                    \
  if (!LOCD_CONCAT(_http_, __LINE__).ok()) return JsonError(LOCD_CONCAT(_http_, __LINE__).status()); \
  lhs = std::move(LOCD_CONCAT(_http_, __LINE__)).value()

// One SSE stream: the WatchWriter of a subscriber (server/watch_hub.h), written from the
// HTTP worker that serves the stream. The subscriber hands an item to Write (on its own
// thread: timer or producer wake-up); Run writes it to the socket and reports OnWriteDone, so
// exactly one write is in flight, as with the gRPC reactor.
class SseSession final : public WatchWriter {
 public:
  SseSession(const ServiceEnv& env, std::unique_ptr<reads::WatchRegistration> reg, std::string site,
             std::chrono::milliseconds keepalive)
      : metrics_(env.metrics), reg_(std::move(reg)), site_(std::move(site)), keepalive_(keepalive) {}

  void Write(WatchItem item) override {
    MutexLock l(&mu_);
    item_ = std::move(item);
    cv_.notify_one();
  }
  void Finish(Status status) override {
    MutexLock l(&mu_);
    finished_ = true;
    finish_status_ = std::move(status);
    cv_.notify_one();
  }

  void Run(HttpStream& out) {
    out.OnClose([this] {
      MutexLock l(&mu_);
      closed_ = true;
      cv_.notify_one();
    });
    WatchSubscriber* sub = reg_->sub();
    bool ok = out.Write(": locd watch of " + site_ + "\n\n");
    sub->Attach(this);
    while (ok) {
      std::optional<WatchItem> item;
      {
        UniqueLock l(&mu_);
        l.WaitFor(cv_, keepalive_, [&]() LOCD_REQUIRES(mu_) { return item_ || finished_ || closed_; });
        if (finished_ || closed_) break;
        item = std::move(item_);
        item_.reset();
      }
      if (!item) {
        ok = out.Write(": keepalive\n\n");
        continue;
      }
      ok = out.Write(Format(*item));
      sub->OnWriteDone(ok);
    }
    // End: the subscriber finishes (calls Finish) once no write is in flight; a write it
    // started meanwhile is dropped. Close and OnWriteDone call Finish synchronously when idle.
    sub->Close(Status::Aborted("the HTTP client went away or the server is stopping"));
    bool finished = false;
    Status status;
    for (;;) {
      std::optional<WatchItem> dropped;
      {
        UniqueLock l(&mu_);
        l.WaitFor(cv_, std::chrono::seconds(1),
                  [&]() LOCD_REQUIRES(mu_) { return item_.has_value() || finished_; });
        if (finished_ && !item_) {
          finished = true;
          status = finish_status_;
          break;
        }
        dropped = std::move(item_);
        item_.reset();
      }
      if (dropped) sub->OnWriteDone(false);
    }
    // The server ended the stream (site deleted, shutdown): say why, if the client is there.
    if (finished && !status.ok() && status.code() != StatusCode::kAborted)
      out.Write("event: error\ndata: " + JsonError(status).body + "\n\n");
    reg_.reset();  // detach, unsubscribe, give the watcher slot back
  }

 private:
  std::string Format(const WatchItem& item) {
    std::string chunk;
    if (item.update) {
      const std::string& pose = item.update->Json([](const PoseSnapshot& p) {
        v1::Pose proto;
        PoseToProto(p, &proto);
        return ToJson(proto);
      });
      chunk += "event: pose\ndata: " + pose + "\n\n";
      if (metrics_ != nullptr && item.pose) metrics_->watch_delivery.ObserveNs(WallNowNs() - item.pose->update_ns);
    }
    if (item.zone_event) {
      v1::ZoneEvent z;
      ZoneEventToProto(*item.zone_event, &z);
      chunk += "event: zone\ndata: " + ToJson(z) + "\n\n";
    }
    if (item.conflated_total != conflated_total_ || item.zone_events_dropped_total != dropped_total_) {
      conflated_total_ = item.conflated_total;
      dropped_total_ = item.zone_events_dropped_total;
      google::protobuf::Timestamp now;
      convert::SetTimestampNanos(WallNowNs(), &now);
      chunk += "event: status\ndata: {\"conflatedTotal\":\"" + std::to_string(conflated_total_) +
               "\",\"zoneEventsDroppedTotal\":\"" + std::to_string(dropped_total_) + "\",\"serverTime\":\"" +
               google::protobuf::util::TimeUtil::ToString(now) + "\"}\n\n";
    }
    return chunk;
  }

  Metrics* const metrics_;
  std::unique_ptr<reads::WatchRegistration> reg_;
  const std::string site_;
  const std::chrono::milliseconds keepalive_;
  uint64_t conflated_total_ = 0;  // last sent (Run's thread only)
  uint64_t dropped_total_ = 0;

  Mutex mu_;
  std::condition_variable cv_;
  std::optional<WatchItem> item_ LOCD_GUARDED_BY(mu_);
  bool finished_ LOCD_GUARDED_BY(mu_) = false;
  bool closed_ LOCD_GUARDED_BY(mu_) = false;
  Status finish_status_ LOCD_GUARDED_BY(mu_);
};

class HttpApi {
 public:
  HttpApi(const ServiceEnv& env, HttpApiOptions options)
      : env_(env), options_(options), requests_(options.tenant_requests), streams_(options.tenant_streams) {}

  // Serves `req` (ServeInShare) and counts it in locd_http_requests_total.
  HttpResponse Serve(const HttpRequest& req) const {
    HttpResponse resp = ServeInShare(req);
    if (env_.metrics != nullptr) {
      const std::vector<std::string> seg = Segments(req.path);
      std::string tenant = seg.size() >= 2 && seg[0] == "tenants" ? seg[1] : "";
      if (!tenant.empty() && !env_.catalog->Usage(tenant).ok()) tenant.clear();  // bounded: known tenants only
      env_.metrics->CountHttp(tenant, RouteTemplate(seg), resp.status);
    }
    return resp;
  }

 private:
  // The path's segments after "/v1/".
  static std::vector<std::string> Segments(const std::string& path) {
    std::vector<std::string> seg;
    std::string_view rest = std::string_view(path).substr(std::string_view("/v1/").size());
    while (true) {
      const size_t slash = rest.find('/');
      seg.emplace_back(rest.substr(0, slash));
      if (slash == std::string_view::npos) break;
      rest.remove_prefix(slash + 1);
    }
    return seg;
  }
  // The route of `seg` as a template ("/v1/tenants/{tenant}/sites/{site}/poses"), "other" if it
  // is none of Route's: the metric's label set stays bounded whatever paths clients send.
  static std::string RouteTemplate(const std::vector<std::string>& seg) {
    static const char* const kIds[] = {nullptr, "{tenant}", nullptr, "{site}", nullptr, "{device}"};
    static const std::set<std::string> kRoutes = {
        "/v1/principal", "/v1/tenants", "/v1/tenants/{tenant}", "/v1/tenants/{tenant}/sites",
        "/v1/tenants/{tenant}/sites/{site}", "/v1/tenants/{tenant}/sites/{site}/map",
        "/v1/tenants/{tenant}/sites/{site}/zones", "/v1/tenants/{tenant}/sites/{site}/devices",
        "/v1/tenants/{tenant}/sites/{site}/poses", "/v1/tenants/{tenant}/sites/{site}/events",
        "/v1/tenants/{tenant}/sites/{site}/devices/{device}",
        "/v1/tenants/{tenant}/sites/{site}/devices/{device}/pose",
        "/v1/tenants/{tenant}/sites/{site}/devices/{device}/trajectory",
        "/v1/tenants/{tenant}/sites/{site}/devices/{device}/stats",
        "/v1/tenants/{tenant}/sites/{site}/devices/{device}/vda5050"};
    std::string t = "/v1";
    for (size_t i = 0; i < seg.size(); ++i) t += "/" + (i < 6 && kIds[i] != nullptr ? std::string(kIds[i]) : seg[i]);
    return kRoutes.count(t) ? t : "other";
  }

  // Serves `req` within the caller's share of the HTTP workers: an authenticated caller's
  // tenant (the global admin counts as one) holds at most tenant_requests requests and
  // tenant_streams SSE streams at a time, the slot kept until the response is written or the
  // stream ends (HttpResponse::hold). A caller without valid credentials takes no slot: its
  // request is refused before any work.
  HttpResponse ServeInShare(const HttpRequest& req) const {
    const std::string* x_tenant = req.Header("x-tenant");
    const Caller caller = CallerFromHeaders(req.Header("authorization"), x_tenant ? *x_tenant : "", env_);
    if (!caller.principal.ok()) return Route(req, caller);
    const server::Principal& p = *caller.principal;
    const std::string key = p.global ? std::string() : p.tenant;
    const bool stream = req.path.size() > 7 && req.path.compare(req.path.size() - 7, 7, "/events") == 0;
    KeyLimiter& limiter = stream ? streams_ : requests_;
    std::shared_ptr<const void> slot = limiter.TryAcquire(key, options_.tenant_grace);
    if (slot == nullptr) {
      const std::string who = p.global ? std::string("the global admin") : "tenant '" + EscapeForMessage(p.tenant) + "'";
      HttpResponse r = JsonError(Status::ResourceExhausted(
          who + " already has " + std::to_string(limiter.limit()) +
          (stream ? " SSE streams open on this server (the limit per tenant, --http-tenant-streams)"
                  : " HTTP API requests in progress on this server (the limit per tenant, --http-tenant-requests)") +
          "; retry when one has finished"));
      r.headers.emplace_back("Retry-After", "1");
      return r;
    }
    HttpResponse resp;
    std::shared_ptr<TenantUsage> usage;  // a tenant's reads are metered (max_query_cpu_ms_per_s), not its streams
    if (!p.global && !stream)
      if (auto u = env_.catalog->Usage(p.tenant); u.ok()) usage = *u;
    if (Status admitted = MeteredRead(usage.get(), [&] { resp = Route(req, caller); }); !admitted.ok()) {
      resp = JsonError(admitted);
      resp.headers.emplace_back("Retry-After", "1");
    }
    resp.hold = std::move(slot);
    return resp;
  }

  HttpResponse Route(const HttpRequest& req, const Caller& caller) const {
    const std::vector<std::string> seg = Segments(req.path);
    const size_t n = seg.size();
    auto is = [&](size_t i, const char* s) { return i < n && seg[i] == s; };
    if (n == 1 && is(0, "principal")) return Principal(req, caller);
    if (is(0, "tenants")) {
      if (n == 1) return ListTenants(req, caller);
      const std::string tenant = "tenants/" + seg[1];
      if (n == 2) return GetTenant(req, caller, tenant);
      if (n == 3 && is(2, "sites")) return ListSites(req, caller, tenant);
      if (n >= 4 && is(2, "sites")) {
        const std::string site = tenant + "/sites/" + seg[3];
        if (n == 4) return GetSite(req, caller, site);
        if (n == 5 && seg[4] == "map") return GetMap(req, caller, site, false);
        if (n == 5 && seg[4] == "zones") return GetMap(req, caller, site, true);
        if (n == 5 && seg[4] == "devices") return ListDevices(req, caller, site);
        if (n == 5 && seg[4] == "poses") return ListPoses(req, caller, site);
        if (n == 5 && seg[4] == "events") return Events(req, caller, site);
        if (n >= 6 && seg[4] == "devices") {
          const std::string device = site + "/devices/" + seg[5];
          if (n == 6) return GetDevice(req, caller, device);
          if (n == 7 && seg[6] == "pose") return GetPose(req, caller, device);
          if (n == 7 && seg[6] == "trajectory") return GetTrajectory(req, caller, device);
          if (n == 7 && seg[6] == "stats") return GetStats(req, caller, device);
          if (n == 7 && seg[6] == "vda5050") return GetVda5050(req, caller, device);
        }
      }
    }
    return JsonError(Status::NotFound("no such resource: " + EscapeForMessage(req.path) +
                                      " (docs/api.md \"HTTP/JSON API\" lists them)"));
  }

  HttpResponse Principal(const HttpRequest& req, const Caller& caller) const {
    LOCD_PARAMS(params, req);
    if (!caller.principal.ok()) return JsonError(caller.principal.status());
    const server::Principal& p = *caller.principal;
    return Json(JsonObject({{"tenant", Str(p.global ? "" : p.tenant)},
                            {"role", Str(RoleName(p.role))},
                            {"global", Bool(p.global)},
                            {"keyName", Str(p.key_name)}}));
  }

  HttpResponse ListTenants(const HttpRequest& req, const Caller& caller) const {
    LOCD_PARAMS(params, req, "pageSize", "pageToken");
    v1::ListTenantsRequest r;
    if (Status st = params.Page(&r); !st.ok()) return JsonError(st);
    v1::ListTenantsResponse resp;
    return JsonOf(reads::ListTenants(env_, caller, r, &resp), resp);
  }
  // A Get method of a request with only `name`, without query parameters.
  template <class Req, class Resp>
  HttpResponse GetByName(const HttpRequest& req, const Caller& caller, const std::string& name,
                         Status (*read)(const ServiceEnv&, const Caller&, const Req&, Resp*)) const {
    LOCD_PARAMS(params, req);
    Req r;
    r.set_name(name);
    Resp resp;
    return JsonOf(read(env_, caller, r, &resp), resp);
  }
  HttpResponse GetTenant(const HttpRequest& req, const Caller& caller, const std::string& name) const {
    return GetByName(req, caller, name, &reads::GetTenant);
  }
  HttpResponse ListSites(const HttpRequest& req, const Caller& caller, const std::string& tenant) const {
    LOCD_PARAMS(params, req, "pageSize", "pageToken");
    v1::ListSitesRequest r;
    r.set_parent(tenant);
    if (Status st = params.Page(&r); !st.ok()) return JsonError(st);
    v1::ListSitesResponse resp;
    return JsonOf(reads::ListSites(env_, caller, r, &resp), resp);
  }
  HttpResponse GetSite(const HttpRequest& req, const Caller& caller, const std::string& site) const {
    return GetByName(req, caller, site, &reads::GetSite);
  }
  HttpResponse GetMap(const HttpRequest& req, const Caller& caller, const std::string& site, bool zones_only) const {
    LOCD_PARAMS(params, req);
    v1::GetSiteMapRequest r;
    r.set_name(site + "/map");
    v1::SiteMap resp;
    Status st = reads::GetSiteMap(env_, caller, r, &resp);
    if (!st.ok() || !zones_only) return JsonOf(st, resp);
    std::string body = "{\"zones\":[";
    for (int i = 0; i < resp.zones_size(); ++i) body += (i ? "," : "") + ToJson(resp.zones(i));
    return Json(body + "]}");
  }
  HttpResponse ListDevices(const HttpRequest& req, const Caller& caller, const std::string& site) const {
    LOCD_PARAMS(params, req, "kind", "pageSize", "pageToken");
    v1::ListDevicesRequest r;
    r.set_parent(site);
    LOCD_HTTP_ASSIGN(const auto kind, params.Enum<v1::DeviceKind>("kind", "DEVICE_KIND_", v1::DeviceKind_Parse));
    r.set_kind(kind);
    if (Status st = params.Page(&r); !st.ok()) return JsonError(st);
    v1::ListDevicesResponse resp;
    return JsonOf(reads::ListDevices(env_, caller, r, &resp), resp);
  }

  HttpResponse ListPoses(const HttpRequest& req, const Caller& caller, const std::string& site) const {
    LOCD_PARAMS(params, req, "kind", "status", "zone", "pageSize", "pageToken", "time");
    v1::ListPosesRequest r;
    r.set_site(site);
    LOCD_HTTP_ASSIGN(const auto kind, params.Enum<v1::DeviceKind>("kind", "DEVICE_KIND_", v1::DeviceKind_Parse));
    r.set_kind(kind);
    LOCD_HTTP_ASSIGN(const auto status, params.Enum<v1::TrackStatus>("status", "TRACK_STATUS_", v1::TrackStatus_Parse));
    r.set_status(status);
    if (auto* z = params.Get("zone")) r.set_zone(*z);
    if (Status st = params.Page(&r); !st.ok()) return JsonError(st);
    LOCD_HTTP_ASSIGN(const auto time, params.Time("time"));
    if (time) *r.mutable_time() = *time;  // every device's pose at that time, "missing" counted
    v1::ListPosesResponse resp;
    return JsonOf(reads::ListPoses(env_, caller, r, &resp), resp);
  }

  HttpResponse GetDevice(const HttpRequest& req, const Caller& caller, const std::string& device) const {
    return GetByName(req, caller, device, &reads::GetDevice);
  }
  // The latest pose, or with ?time= the pose at that time.
  Status PoseOf(const Params& params, const Caller& caller, const std::string& device, v1::Pose* resp) const {
    LOCD_ASSIGN_OR_RETURN(const auto time, params.Time("time"));
    if (time) {
      v1::GetPoseAtRequest r;
      r.set_device(device);
      *r.mutable_time() = *time;
      return reads::GetPoseAt(env_, caller, r, resp);
    }
    v1::GetPoseRequest r;
    r.set_device(device);
    return reads::GetPose(env_, caller, r, resp);
  }
  HttpResponse GetPose(const HttpRequest& req, const Caller& caller, const std::string& device) const {
    LOCD_PARAMS(params, req, "time");
    v1::Pose resp;
    return JsonOf(PoseOf(params, caller, device, &resp), resp);
  }
  // VDA 5050's own names: {"agvPosition": {x, y, theta, mapId, positionInitialized,
  // localizationScore, deviationRange}, "timestamp"} (the state message's fields).
  HttpResponse GetVda5050(const HttpRequest& req, const Caller& caller, const std::string& device) const {
    LOCD_PARAMS(params, req, "time");
    v1::Pose pose;
    Status st = PoseOf(params, caller, device, &pose);
    if (!st.ok()) return JsonError(st);
    return Json("{\"agvPosition\":" + ToJson(pose.vda5050()) + ",\"timestamp\":\"" +
                google::protobuf::util::TimeUtil::ToString(pose.time()) + "\"}");
  }
  HttpResponse GetTrajectory(const HttpRequest& req, const Caller& caller, const std::string& device) const {
    LOCD_PARAMS(params, req, "start", "end", "maxPoints");
    v1::GetTrajectoryRequest r;
    r.set_device(device);
    LOCD_HTTP_ASSIGN(const auto start, params.Time("start"));
    LOCD_HTTP_ASSIGN(const auto end, params.Time("end"));
    LOCD_HTTP_ASSIGN(const int32_t max_points, params.Int("maxPoints"));
    if (start) *r.mutable_start_time() = *start;
    if (end) *r.mutable_end_time() = *end;
    r.set_max_points(max_points);
    v1::Trajectory resp;
    return JsonOf(reads::GetTrajectory(env_, caller, r, &resp), resp);
  }
  HttpResponse GetStats(const HttpRequest& req, const Caller& caller, const std::string& device) const {
    LOCD_PARAMS(params, req);
    v1::GetDeviceStatsRequest r;
    r.set_device(device);
    v1::DeviceStats resp;
    return JsonOf(reads::GetDeviceStats(env_, caller, r, &resp), resp);
  }

  HttpResponse Events(const HttpRequest& req, const Caller& caller, const std::string& site) const {
    LOCD_PARAMS(params, req, "devices", "zones", "zoneEventsOnly", "maxRateHz", "sendInitial");
    v1::WatchRequest r;
    r.set_site(site);
    for (auto& d : params.List("devices")) r.add_devices(d);
    for (auto& z : params.List("zones")) r.add_zones(z);
    LOCD_HTTP_ASSIGN(const bool zone_only, params.Flag("zoneEventsOnly", false));
    LOCD_HTTP_ASSIGN(const bool initial, params.Flag("sendInitial", true));
    LOCD_HTTP_ASSIGN(const double rate, params.Double("maxRateHz"));
    r.set_zone_events_only(zone_only);
    r.set_send_initial(initial);
    r.set_max_rate_hz(rate);
    auto reg = reads::StartWatch(env_, caller, r);
    if (!reg.ok()) return JsonError(reg.status());
    auto session = std::make_shared<SseSession>(env_, std::move(reg).value(), site, options_.keepalive);
    HttpResponse resp{200, "text/event-stream; charset=utf-8", ""};
    resp.stream = [session](HttpStream& out) { session->Run(out); };
    return resp;
  }

  const ServiceEnv env_;
  const HttpApiOptions options_;
  mutable KeyLimiter requests_;  // JSON API requests per tenant
  mutable KeyLimiter streams_;   // SSE streams per tenant
};

}  // namespace

int HttpStatusOf(StatusCode code) {
  switch (code) {
    case StatusCode::kOk: return 200;
    case StatusCode::kInvalidArgument:
    case StatusCode::kFailedPrecondition:
    case StatusCode::kOutOfRange: return 400;
    case StatusCode::kUnauthenticated: return 401;
    case StatusCode::kPermissionDenied: return 403;
    case StatusCode::kNotFound: return 404;
    case StatusCode::kAlreadyExists:
    case StatusCode::kAborted: return 409;
    case StatusCode::kResourceExhausted: return 429;
    case StatusCode::kUnimplemented: return 501;
    case StatusCode::kUnavailable: return 503;
    case StatusCode::kInternal: return 500;
  }
  return 500;
}

HttpResponse JsonError(const Status& st) {
  const int code = GrpcCode(st.code());
  HttpResponse r{HttpStatusOf(st.code()), "application/json",
                 JsonObject({{"code", Num(code)}, {"status", Str(GrpcCodeName(code))}, {"message", Str(st.message())}}),
                 };
  if (st.code() == StatusCode::kUnauthenticated) r.headers.emplace_back("WWW-Authenticate", "Bearer");
  return r;
}

void RegisterHttpApi(HttpServer* http, const ServiceEnv& env, HttpApiOptions options) {
  auto api = std::make_shared<const HttpApi>(env, options);
  http->HandlePrefix("/v1/", [api](const HttpRequest& req) { return api->Serve(req); });
}

}  // namespace locd::server
