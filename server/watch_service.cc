// locd.v1.Watch: the server-streaming reactor over a WatchSubscriber (server/watch_hub.h).
#include <grpcpp/grpcpp.h>

#include <chrono>
#include <memory>

#include "core/common/text.h"
#include "locd/v1/watch.grpc.pb.h"
#include "server/catalog.h"
#include "server/convert.h"
#include "server/metrics.h"
#include "server/names.h"
#include "server/ordering.h"
#include "server/reads.h"
#include "server/services.h"
#include "server/watch_hub.h"

namespace locd::server {
namespace {

constexpr double kMinWatchRateHz = 0.01;  // a pose at least every 100 s
constexpr double kMaxWatchRateHz = 1000;

}  // namespace

namespace reads {

WatchRegistration::WatchRegistration(WatchHub* hub, std::shared_ptr<TenantUsage> usage)
    : hub_(hub), usage_(std::move(usage)) {}

WatchRegistration::~WatchRegistration() {
  if (sub_) {
    sub_->Detach();
    hub_->Unsubscribe(sub_);
  }
  usage_->watchers.fetch_sub(1);
}

StatusOr<std::unique_ptr<WatchRegistration>> StartWatch(const ServiceEnv& env, const Caller& caller,
                                                        const v1::WatchRequest& req) {
  LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteName(req.site(), "site"));
  LOCD_RETURN_IF_ERROR(Authorize(caller, n.tenant, Access::kRead));
  if (env.shutting_down != nullptr && env.shutting_down->load()) return Status::Unavailable("server shutting down");
  LOCD_ASSIGN_OR_RETURN(auto site, env.catalog->FindSite(n.tenant, n.site));
  const int64_t max_watchers = site->usage->quota().max_watchers;
  if (site->usage->watchers.fetch_add(1) >= max_watchers) {
    site->usage->watchers.fetch_sub(1);
    return QuotaExceeded(n.tenant, "max_watchers", max_watchers);
  }
  auto reg = std::make_unique<WatchRegistration>(env.hub, site->usage);  // gives the slot back
  // 0 = every pose; otherwise at most one pose per device per 1/max_rate_hz, and the latest
  // pose of a device always arrives within that interval.
  if (req.max_rate_hz() != 0 && !(req.max_rate_hz() >= kMinWatchRateHz && req.max_rate_hz() <= kMaxWatchRateHz))
    return Status::InvalidArgument("max_rate_hz: must be 0 (no limit) or within [0.01, 1000] Hz");
  WatchFilter f;
  for (int i = 0; i < req.devices_size(); ++i) {
    LOCD_RETURN_IF_ERROR(ValidateId(req.devices(i), "devices[" + std::to_string(i) + "]"));
    if (!site->FindDevice(req.devices(i)))
      return Status::NotFound("devices[" + std::to_string(i) + "]: device '" + EscapeForMessage(req.devices(i)) +
                              "' not found in site '" + site->name + "'");
    f.devices.insert(req.devices(i));
  }
  const auto map = site->map().map;
  for (int i = 0; i < req.zones_size(); ++i) {
    if (map->FindZone(req.zones(i)) == nullptr)
      return Status::NotFound("zones[" + std::to_string(i) + "]: zone '" + EscapeForMessage(req.zones(i)) +
                              "' not in the map of '" + site->name + "'");
    f.zones.insert(req.zones(i));
  }
  f.max_rate_hz = req.max_rate_hz();
  f.zone_events_only = req.zone_events_only();
  reg->sub_ = env.hub->Subscribe(site->name, std::move(f), site->usage);
  if (req.send_initial())
    for (const auto& d : site->Devices()) reg->sub_->Seed(d->latest());
  return reg;
}

}  // namespace reads

namespace {

// The wire bytes of a WatchResponse holding only `pose` (field 1): computed once per published
// pose and shared by every stream (PoseUpdate::Wire). Protobuf messages may be concatenated, so
// a stream appends its own fields (conflation counters, server time) after these bytes.
std::string EncodePoseField(const PoseSnapshot& p) {
  v1::WatchResponse r;
  PoseToProto(p, r.mutable_pose());
  return r.SerializeAsString();
}

// The method is registered raw (ByteBuffer in and out): the request is parsed here, so that
// undecodable bytes get INVALID_ARGUMENT, and a pose is serialized once for all subscribers.
class WatchStream final : public grpc::ServerWriteReactor<grpc::ByteBuffer>, public WatchWriter {
 public:
  WatchStream(const ServiceEnv& env, grpc::CallbackServerContext* ctx, const grpc::ByteBuffer* raw) : env_(env) {
    v1::WatchRequest req;
    Status st = ParseRequest(raw, &req);
    if (st.ok()) st = Start(ctx, req);
    if (!st.ok()) {
      Finish(ToGrpc(st));
      return;
    }
  }

  // WatchWriter. Exactly one call in flight (guaranteed by the subscriber).
  void Write(WatchItem item) override {
    v1::WatchResponse tail;
    if (item.zone_event) ZoneEventToProto(*item.zone_event, tail.mutable_zone_event());
    tail.set_conflated(item.conflated);
    tail.set_conflated_total(item.conflated_total);
    tail.set_zone_events_dropped_total(item.zone_events_dropped_total);
    const int64_t now_ns = WallNowNs();
    convert::SetTimestampNanos(now_ns, tail.mutable_server_time());
    tail.SerializeToString(&tail_);
    grpc::Slice slices[2];
    size_t n = 0;
    if (item.update) {
      const std::string& pose = item.update->Wire(EncodePoseField);
      slices[n++] = grpc::Slice(pose.data(), pose.size());
    }
    slices[n++] = grpc::Slice(tail_.data(), tail_.size());
    buf_ = grpc::ByteBuffer(slices, n);
    if (item.pose && env_.metrics != nullptr) env_.metrics->watch_delivery.ObserveNs(now_ns - item.pose->update_ns);
    StartWrite(&buf_);
  }
  void Finish(Status status) override { grpc::ServerWriteReactor<grpc::ByteBuffer>::Finish(ToGrpc(status)); }
  using grpc::ServerWriteReactor<grpc::ByteBuffer>::Finish;

  void OnWriteDone(bool ok) override { reg_->sub()->OnWriteDone(ok); }
  void OnCancel() override {
    if (reg_) reg_->sub()->Close(Status::Aborted("cancelled by the client"));
  }
  void OnDone() override {
    reg_.reset();
    delete this;
  }

 private:
  Status Start(grpc::CallbackServerContext* ctx, const v1::WatchRequest& req) {
    LOCD_ASSIGN_OR_RETURN(reg_, reads::StartWatch(env_, CallerOf(ctx, env_), req));
    reg_->sub()->Attach(this);
    return Status::Ok();
  }

  const ServiceEnv env_;
  std::unique_ptr<reads::WatchRegistration> reg_;  // released in OnDone
  std::string tail_;        // the stream's own fields of the write in flight
  grpc::ByteBuffer buf_;    // the write buffer (one write in flight)
};

class WatchService final : public v1::Watch::WithRawCallbackMethod_Watch<v1::Watch::Service> {
 public:
  explicit WatchService(const ServiceEnv& env) : env_(env) {}
  grpc::ServerWriteReactor<grpc::ByteBuffer>* Watch(grpc::CallbackServerContext* ctx,
                                                    const grpc::ByteBuffer* req) override {
    return new WatchStream(env_, ctx, req);
  }

 private:
  const ServiceEnv env_;
};

}  // namespace

std::unique_ptr<grpc::Service> MakeWatchService(const ServiceEnv& env) {
  return std::make_unique<WatchService>(env);
}

}  // namespace locd::server
