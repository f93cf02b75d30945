// locd.v1.Query: reads the latest snapshots and the bounded history of devices.
#include <grpcpp/grpcpp.h>

#include <limits>
#include <memory>

#include "locd/v1/query.grpc.pb.h"
#include "server/catalog.h"
#include "server/convert.h"
#include "server/names.h"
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
  std::vector<std::shared_ptr<const PoseSnapshot>> poses;
  for (const auto& d : site->Devices()) {
    auto p = d->latest();
    if (req.kind() != v1::DEVICE_KIND_UNSPECIFIED && convert::DeviceKindToProto(p->kind) != req.kind()) continue;
    if (req.status() != v1::TRACK_STATUS_UNSPECIFIED && TrackStatusToProto(p->est.status) != req.status()) continue;
    const bool tracking = p->est.status == TrackStatus::kTracking;
    if (!req.zone().empty()) {
      if (!tracking || std::find(p->zones.begin(), p->zones.end(), req.zone()) == p->zones.end()) continue;
    }
    if (req.has_bbox()) {
      const auto& b = req.bbox();
      const double x = p->est.pose.x(), y = p->est.pose.y();
      if (!tracking || x < b.xmin() || x > b.xmax() || y < b.ymin() || y > b.ymax()) continue;
    }
    poses.push_back(std::move(p));
  }
  std::string next;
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
  auto latest = dev->latest();
  if (latest->t_ns > 0 && t >= latest->t_ns) {
    PoseToProto(*latest, resp);
    return Status::Ok();
  }
  if (!dev->history_ready())
    return Status::Unavailable("device '" + dev->name + "': its history is still loading after a restart; retry");
  HistoryEntry h;
  int64_t oldest = 0;
  if (!dev->HistoryAt(t, &h, &oldest)) {
    if (oldest == 0) return Status::OutOfRange("time: device '" + dev->name + "' has no history yet");
    return Status::OutOfRange("time: before the oldest retained history entry (" +
                              std::to_string(SecondsFromNanos(oldest)) + " s)");
  }
  auto site = env.catalog->FindSite(dev->tenant, dev->site);
  const auto map = site.ok() ? (*site)->map().map : nullptr;
  HistoryToProto(*latest, h, map.get(), resp);
  return Status::Ok();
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
#define LOCD_SYNC_UNARY(Method, Req, Resp)                                                                 \
  RegisterRawUnary<Req, Resp>(this, "locd.v1.Query", #Method,                                               \
                              [this](UnaryCall<Req, Resp>* c) {                             \
                                c->Done(reads::Method(env_, CallerOf(c->ctx(), env_), c->req, &c->resp)); \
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
