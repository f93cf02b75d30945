// locd.v1.Query: reads the latest snapshots and the bounded history of devices.
#include <grpcpp/grpcpp.h>

#include <limits>
#include <memory>
#include <string>

#include "locd/v1/query.grpc.pb.h"
#include "server/catalog.h"
#include "server/convert.h"
#include "server/fair_executor.h"
#include "server/names.h"
#include "server/quota.h"
#include "server/raw_call.h"
#include "server/reads.h"
#include "server/services.h"

namespace locd::server {

namespace reads {

StatusOr<std::shared_ptr<Device>> FindDevice(const ServiceEnv& env, const Caller& caller, const std::string& name,
                                             std::string_view field, Access access) {
  LOCD_ASSIGN_OR_RETURN(DeviceName n, ParseDeviceName(name, field));
  LOCD_RETURN_IF_ERROR(Authorize(caller, n.tenant, access));
  return env.catalog->FindDevice(n.tenant, n.site, n.device);
}

Status GetPose(const ServiceEnv& env, const Caller& caller, const v1::GetPoseRequest& req, v1::Pose* resp) {
  LOCD_ASSIGN_OR_RETURN(auto dev, FindDevice(env, caller, req.device(), "device", Access::kRead));
  PoseToProto(*dev->latest(), resp);
  return Status::Ok();
}

namespace {

// ListPoses' filters on one pose (the latest snapshot or a pose at a time): kind, status, and
// for zone and bbox only a tracking device (the others have no meaningful position).
template <class Zones>
bool Selected(const v1::ListPosesRequest& req, v1::DeviceKind kind, v1::TrackStatus status, const Zones& zones,
              double x, double y) {
  if (req.kind() != v1::DEVICE_KIND_UNSPECIFIED && kind != req.kind()) return false;
  if (req.status() != v1::TRACK_STATUS_UNSPECIFIED && status != req.status()) return false;
  const bool tracking = status == v1::TRACK_STATUS_TRACKING;
  if (!req.zone().empty() && (!tracking || std::find(zones.begin(), zones.end(), req.zone()) == zones.end()))
    return false;
  if (req.has_bbox()) {
    const auto& b = req.bbox();
    if (!tracking || x < b.xmin() || x > b.xmax() || y < b.ymin() || y > b.ymax()) return false;
  }
  return true;
}

// The pose of `dev` at device time t (GetPoseAt): the latest if t is at or after it, else the
// retained history entry. OUT_OF_RANGE without history then, UNAVAILABLE while it loads.
Status PoseAt(const Device& dev, int64_t t, const SiteMap* map, v1::Pose* resp) {
  auto latest = dev.latest();
  if (latest->t_ns > 0 && t >= latest->t_ns) {
    PoseToProto(*latest, resp);
    return Status::Ok();
  }
  if (!dev.history_ready())
    return Status::Unavailable("device '" + dev.name + "': its history is still loading after a restart; retry");
  HistoryEntry h;
  int64_t oldest = 0;
  if (!dev.HistoryAt(t, &h, &oldest)) {
    if (oldest == 0) return Status::OutOfRange("time: device '" + dev.name + "' has no history yet");
    return Status::OutOfRange("time: before the oldest retained history entry (" +
                              std::to_string(SecondsFromNanos(oldest)) + " s)");
  }
  HistoryToProto(*latest, h, map, resp);
  return Status::Ok();
}

}  // namespace

Status ListPoses(const ServiceEnv& env, const Caller& caller, const v1::ListPosesRequest& req, v1::ListPosesResponse* resp) {
  LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteName(req.site(), "site"));
  LOCD_RETURN_IF_ERROR(Authorize(caller, n.tenant, Access::kRead));
  LOCD_ASSIGN_OR_RETURN(auto site, env.catalog->FindSite(n.tenant, n.site));
  if (!req.zone().empty() && site->map().map->FindZone(req.zone()) == nullptr)
    return Status::NotFound("zone: zone '" + req.zone() + "' not in the map of '" + site->name + "'");
  if (req.has_bbox()) {
    const auto& b = req.bbox();
    if (!(std::isfinite(b.xmin()) && std::isfinite(b.xmax()) && std::isfinite(b.ymin()) && std::isfinite(b.ymax())))
      return Status::InvalidArgument("bbox: not finite");
    if (b.xmin() > b.xmax() || b.ymin() > b.ymax())
      return Status::InvalidArgument("bbox: xmin <= xmax and ymin <= ymax required");
  }
  std::string next;
  if (req.has_time()) {
    // Every device's pose at that time; the filters apply to it.
    LOCD_ASSIGN_OR_RETURN(const int64_t t, convert::NanosFromTimestamp(req.time(), "time"));
    const auto map = site->map().map;
    std::vector<v1::Pose> at;
    int32_t missing = 0;
    for (const auto& d : site->Devices()) {
      v1::Pose p;
      Status st = PoseAt(*d, t, map.get(), &p);
      if (st.code() == StatusCode::kOutOfRange || st.code() == StatusCode::kUnavailable) {
        ++missing;
        continue;
      }
      LOCD_RETURN_IF_ERROR(st);
      if (Selected(req, p.kind(), p.status(), p.zones(), p.x(), p.y())) at.push_back(std::move(p));
    }
    LOCD_RETURN_IF_ERROR(Paginate(&at, req.page_size(), req.page_token(),
                                  [](const v1::Pose& p) { return p.device(); }, &next));
    for (auto& p : at) *resp->add_poses() = std::move(p);
    resp->set_next_page_token(next);
    resp->set_missing(missing);
    return Status::Ok();
  }
  std::vector<std::shared_ptr<const PoseSnapshot>> poses;
  for (const auto& d : site->Devices()) {
    auto p = d->latest();
    if (Selected(req, convert::DeviceKindToProto(p->kind), TrackStatusToProto(p->est.status), p->zones,
                 p->est.pose.x(), p->est.pose.y()))
      poses.push_back(std::move(p));
  }
  LOCD_RETURN_IF_ERROR(Paginate(&poses, req.page_size(), req.page_token(),
                                [](const std::shared_ptr<const PoseSnapshot>& p) { return p->device_name; }, &next));
  for (const auto& p : poses) PoseToProto(*p, resp->add_poses());
  resp->set_next_page_token(next);
  return Status::Ok();
}

Status GetPoseAt(const ServiceEnv& env, const Caller& caller, const v1::GetPoseAtRequest& req, v1::Pose* resp) {
  LOCD_ASSIGN_OR_RETURN(auto dev, FindDevice(env, caller, req.device(), "device", Access::kRead));
  if (!req.has_time()) return Status::InvalidArgument("time: required");
  LOCD_ASSIGN_OR_RETURN(int64_t t, convert::NanosFromTimestamp(req.time(), "time"));
  auto site = env.catalog->FindSite(dev->tenant, dev->site);
  const auto map = site.ok() ? (*site)->map().map : nullptr;
  return PoseAt(*dev, t, map.get(), resp);
}

Status GetTrajectory(const ServiceEnv& env, const Caller& caller, const v1::GetTrajectoryRequest& req, v1::Trajectory* resp) {
  LOCD_ASSIGN_OR_RETURN(auto dev, FindDevice(env, caller, req.device(), "device", Access::kRead));
  int64_t start = std::numeric_limits<int64_t>::min(), end = std::numeric_limits<int64_t>::max();
  if (req.has_start_time()) {
    LOCD_ASSIGN_OR_RETURN(start, convert::NanosFromTimestamp(req.start_time(), "start_time"));
  }
  if (req.has_end_time()) {
    LOCD_ASSIGN_OR_RETURN(end, convert::NanosFromTimestamp(req.end_time(), "end_time"));
  }
  if (start > end) return Status::InvalidArgument("end_time: before start_time");
  if (req.max_points() < 0) return Status::InvalidArgument("max_points: must be >= 0");
  const size_t max_points = req.max_points() == 0 ? 10000 : static_cast<size_t>(req.max_points());
  if (!dev->history_ready())
    return Status::Unavailable("device '" + dev->name + "': its history is still loading after a restart; retry");
  std::vector<HistoryEntry> entries;
  int64_t oldest = 0, newest = 0;
  const bool truncated = dev->History(start, end, max_points, &entries, &oldest, &newest);
  auto latest = dev->latest();
  auto site = env.catalog->FindSite(dev->tenant, dev->site);
  const auto map = site.ok() ? (*site)->map().map : nullptr;
  resp->set_device(dev->name);
  for (const auto& h : entries) HistoryToProto(*latest, h, map.get(), resp->add_poses());
  resp->set_truncated(truncated);
  if (!entries.empty() || oldest != 0 || newest != 0) {
    convert::SetTimestampNanos(oldest, resp->mutable_oldest_time());
    convert::SetTimestampNanos(newest, resp->mutable_newest_time());
  }
  return Status::Ok();
}

Status GetDeviceStats(const ServiceEnv& env, const Caller& caller, const v1::GetDeviceStatsRequest& req,
                        v1::DeviceStats* resp) {
  LOCD_ASSIGN_OR_RETURN(auto dev, FindDevice(env, caller, req.device(), "device", Access::kRead));
  const DeviceStatsSnapshot s = dev->stats();
  resp->set_device(dev->name);
  resp->set_accepted_seq(s.accepted_seq);
  resp->set_applied_seq(s.applied_seq);
  resp->set_events_applied(s.events_applied);
  resp->set_duplicates_dropped(s.duplicates_dropped);
  resp->set_rejected_late(s.rejected_late);
  resp->set_buffer_overflows(s.buffer_overflows);
  resp->set_rejected_invalid(s.rejected_invalid);
  resp->set_rejected_by_filter(s.rejected_by_filter);
  resp->set_wifi_readings_ignored(s.wifi_readings_ignored);
  resp->set_wifi_readings_gated(s.wifi_readings_gated);
  resp->set_buffered(s.buffered);
  if (s.latest_event_ns != std::numeric_limits<int64_t>::min())
    convert::SetTimestampNanos(s.latest_event_ns, resp->mutable_latest_event_time());
  if (s.watermark_ns >= 0) convert::SetTimestampNanos(s.watermark_ns, resp->mutable_watermark());
  resp->set_history_size(static_cast<uint32_t>(dev->history_size()));
  resp->set_estimator_bytes(s.estimator_bytes);
  return Status::Ok();
}

}  // namespace reads

namespace {

class QueryService final : public RawService<v1::Query::CallbackService> {
 public:
  explicit QueryService(const ServiceEnv& env) : env_(env) {
    // Registered raw (server/raw_call.h): undecodable requests are INVALID_ARGUMENT.
    // They run on the query executor, keyed by the caller's tenant (server/fair_executor.h): one
    // tenant's many or costly reads wait for each other, not for — or in front of — another
    // tenant's; their CPU is the tenant's max_query_cpu_ms_per_s (MeteredRead). A caller without
    // valid credentials is answered at once.
#define LOCD_SYNC_UNARY(Method, Req, Resp)                                                              \
  RegisterRawUnary<Req, Resp>(this, "locd.v1.Query", #Method, [this](UnaryCall<Req, Resp>* c) {         \
    Caller caller = CallerOf(c->ctx(), env_);                                                            \
    if (env_.query_executor == nullptr || !caller.principal.ok()) {                                      \
      c->Done(reads::Method(env_, caller, c->req, &c->resp));                                            \
      return;                                                                                            \
    }                                                                                                    \
    const std::string key = caller.principal->global ? std::string() : caller.principal->tenant;         \
    std::shared_ptr<TenantUsage> usage;                                                                  \
    if (!key.empty())                                                                                    \
      if (auto u = env_.catalog->Usage(key); u.ok()) usage = *u;                                         \
    env_.query_executor->Submit(key, [this, c, caller = std::move(caller), usage] {                      \
      Status admitted =                                                                                  \
          MeteredRead(usage.get(), [&] { c->Done(reads::Method(env_, caller, c->req, &c->resp)); });     \
      if (!admitted.ok()) c->Done(admitted);                                                             \
    });                                                                                                  \
  });
    LOCD_SYNC_UNARY(GetPose, v1::GetPoseRequest, v1::Pose)
    LOCD_SYNC_UNARY(ListPoses, v1::ListPosesRequest, v1::ListPosesResponse)
    LOCD_SYNC_UNARY(GetPoseAt, v1::GetPoseAtRequest, v1::Pose)
    LOCD_SYNC_UNARY(GetTrajectory, v1::GetTrajectoryRequest, v1::Trajectory)
    LOCD_SYNC_UNARY(GetDeviceStats, v1::GetDeviceStatsRequest, v1::DeviceStats)
#undef LOCD_SYNC_UNARY
  }

 private:
  const ServiceEnv env_;
};


}  // namespace

std::unique_ptr<grpc::Service> MakeQueryService(const ServiceEnv& env) {
  return std::make_unique<QueryService>(env);
}

}  // namespace locd::server
