#include "server/convert.h"

#include <Eigen/Eigenvalues>
#include <cmath>

#include "server/names.h"

namespace locd::server {
int GrpcCode(StatusCode c) {
  switch (c) {
    case StatusCode::kOk: return grpc::StatusCode::OK;
    case StatusCode::kInvalidArgument: return grpc::StatusCode::INVALID_ARGUMENT;
    case StatusCode::kNotFound: return grpc::StatusCode::NOT_FOUND;
    case StatusCode::kAlreadyExists: return grpc::StatusCode::ALREADY_EXISTS;
    case StatusCode::kFailedPrecondition: return grpc::StatusCode::FAILED_PRECONDITION;
    case StatusCode::kOutOfRange: return grpc::StatusCode::OUT_OF_RANGE;
    case StatusCode::kPermissionDenied: return grpc::StatusCode::PERMISSION_DENIED;
    case StatusCode::kUnauthenticated: return grpc::StatusCode::UNAUTHENTICATED;
    case StatusCode::kResourceExhausted: return grpc::StatusCode::RESOURCE_EXHAUSTED;
    case StatusCode::kUnavailable: return grpc::StatusCode::UNAVAILABLE;
    case StatusCode::kAborted: return grpc::StatusCode::ABORTED;
    case StatusCode::kInternal: return grpc::StatusCode::INTERNAL;
    case StatusCode::kUnimplemented: return grpc::StatusCode::UNIMPLEMENTED;
  }
  return grpc::StatusCode::UNKNOWN;
}

grpc::Status ToGrpc(const Status& s) {
  if (s.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(GrpcCode(s.code())), s.message());
}

Status ParseRequest(const grpc::ByteBuffer* raw, google::protobuf::Message* out) {
  if (raw == nullptr) return Status::InvalidArgument("request: missing");
  grpc::ByteBuffer copy(*raw);  // shares the slices; Deserialize consumes its argument
  const size_t bytes = copy.Length();
  grpc::ProtoBufferReader reader(&copy);
  if (!reader.status().ok() || !out->ParseFromZeroCopyStream(&reader))
    return Status::InvalidArgument("request: " + std::to_string(bytes) + " bytes are not a valid " +
                                   out->GetTypeName() + " message");
  return Status::Ok();
}

void SiteMapToProto(const std::string& tenant, const std::string& site, const MapInfo& info, v1::SiteMap* out) {
  out->set_name(SiteMapResource(tenant, site));
  convert::SiteMapSpecToProto(info.map->spec(), out);
  out->set_revision(info.revision);
  convert::SetTimestampNanos(info.update_ns, out->mutable_update_time());
  out->set_tag_count(static_cast<int32_t>(info.map->tags().size()));
}

void DeviceToProto(const Device& dev, const DeviceSpec& spec, int64_t update_ns, v1::Device* out) {
  out->set_name(dev.name);
  convert::DeviceSpecToProto(spec, out);
  convert::SetTimestampNanos(dev.create_ns, out->mutable_create_time());
  convert::SetTimestampNanos(update_ns, out->mutable_update_time());
  out->set_effective_filter(spec.config.filter.kind);
}

v1::Role RoleToProto(Role r) {
  switch (r) {
    case Role::kAdmin: return v1::ROLE_ADMIN;
    case Role::kIngest: return v1::ROLE_INGEST;
    case Role::kRead: return v1::ROLE_READ;
  }
  return v1::ROLE_UNSPECIFIED;
}

StatusOr<Role> RoleFromProto(v1::Role r, const std::string& field) {
  switch (r) {
    case v1::ROLE_ADMIN: return Role::kAdmin;
    case v1::ROLE_INGEST: return Role::kIngest;
    case v1::ROLE_READ: return Role::kRead;
    default: return Status::InvalidArgument(field + ": required (ROLE_ADMIN, ROLE_INGEST or ROLE_READ)");
  }
}

v1::TrackStatus TrackStatusToProto(TrackStatus s) {
  switch (s) {
    case TrackStatus::kInitializing: return v1::TRACK_STATUS_INITIALIZING;
    case TrackStatus::kTracking: return v1::TRACK_STATUS_TRACKING;
    case TrackStatus::kDiverged: return v1::TRACK_STATUS_DIVERGED;
  }
  return v1::TRACK_STATUS_UNSPECIFIED;
}

namespace {

void FillEstimate(const Estimate& e, int64_t t_ns, const std::string& site_name, v1::Pose* out) {
  convert::SetTimestampNanos(t_ns, out->mutable_time());
  out->set_x(e.pose.x());
  out->set_y(e.pose.y());
  out->set_theta(e.pose.z());
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out->add_covariance(e.cov(i, j));
  out->set_has_velocity(e.has_velocity);
  if (e.has_velocity) {
    out->set_vx(e.velocity.x());
    out->set_vy(e.velocity.y());
    for (int i = 0; i < 2; ++i)
      for (int j = 0; j < 2; ++j) out->add_velocity_covariance(e.velocity_cov(i, j));
  }
  out->set_status(TrackStatusToProto(e.status));
  out->set_reason(e.reason);
  auto* v = out->mutable_vda5050();
  v->set_x(e.pose.x());
  v->set_y(e.pose.y());
  v->set_theta(e.pose.z());
  v->set_map_id(site_name);
  const bool tracking = e.status == TrackStatus::kTracking;
  v->set_position_initialized(tracking);
  double range = 0;
  const Mat2 P = e.cov.topLeftCorner<2, 2>();
  if (P.allFinite()) {
    Eigen::SelfAdjointEigenSolver<Mat2> es(P, Eigen::EigenvaluesOnly);
    const double lmax = std::max(0.0, es.eigenvalues().maxCoeff());
    range = 2.4477 * std::sqrt(lmax);
  }
  v->set_deviation_range(range);
  v->set_localization_score(tracking ? 1.0 / (1.0 + range / 0.1) : 0.0);
  auto* o = out->mutable_omlox();
  o->set_position_type("Point");
  o->add_coordinates(e.pose.x());
  o->add_coordinates(e.pose.y());
  o->set_crs("local");
  o->set_accuracy(tracking ? range / 2.4477 : 0.0);
  o->set_source(site_name);
  *o->mutable_timestamp_generated() = out->time();
}

void FillOmloxProvider(v1::Pose* out) {
  auto* o = out->mutable_omlox();
  o->set_provider_type(out->kind() == v1::DEVICE_KIND_VEHICLE ? "rfid" : "wifi");
  o->set_provider_id(out->device());
  *o->mutable_timestamp_sent() = out->update_time();
}

}  // namespace

void PoseToProto(const PoseSnapshot& p, v1::Pose* out) {
  out->set_device(p.device_name);
  FillEstimate(p.est, p.t_ns, p.site_name, out);
  out->set_kind(convert::DeviceKindToProto(p.kind));
  for (const auto& z : p.zones) out->add_zones(z);
  out->set_seq(p.seq);
  convert::SetTimestampNanos(p.update_ns, out->mutable_update_time());
  out->set_filter(p.filter);
  FillOmloxProvider(out);
}

void HistoryToProto(const PoseSnapshot& latest, const HistoryEntry& h, const SiteMap* map, v1::Pose* out) {
  out->set_device(latest.device_name);
  const Estimate e = EstimateFromHistory(h);
  FillEstimate(e, h.t_ns, latest.site_name, out);
  out->set_kind(convert::DeviceKindToProto(latest.kind));
  if (map != nullptr && e.status == TrackStatus::kTracking) {
    std::vector<size_t> zs;
    map->ZonesContaining(e.pose.head<2>(), &zs);
    std::sort(zs.begin(), zs.end());
    for (size_t z : zs) out->add_zones(map->zones()[z].id);
  }
  out->set_seq(h.seq);
  convert::SetTimestampNanos(h.update_ns, out->mutable_update_time());
  out->set_filter(latest.filter);
  FillOmloxProvider(out);
}

void ZoneEventToProto(const ZoneEventRecord& z, v1::ZoneEvent* out) {
  out->set_device(z.device_name);
  out->set_zone(z.zone);
  out->set_transition(z.enter ? v1::ZoneEvent::TRANSITION_ENTER : v1::ZoneEvent::TRANSITION_EXIT);
  convert::SetTimestampNanos(z.t_ns, out->mutable_time());
  out->set_x(z.x);
  out->set_y(z.y);
}

}  // namespace locd::server
