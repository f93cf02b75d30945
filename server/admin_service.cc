// locd.v1.Admin: tenants, sites, maps, devices, manual poses, calibration, API keys.
#include <grpcpp/grpcpp.h>

#include <cmath>
#include <memory>

#include "locd/v1/admin.grpc.pb.h"
#include "server/catalog.h"
#include "server/convert.h"
#include "server/engine.h"
#include "server/fair_executor.h"
#include "server/names.h"
#include "server/ordering.h"
#include "server/raw_call.h"
#include "server/reads.h"
#include "server/services.h"
#include "server/webhooks.h"

#include "core/calib/fingerprint.h"
#include "core/calib/rssi_calibration.h"
#include "core/common/text.h"

namespace locd::server {
namespace {

void FillTenant(const TenantInfo& t, v1::Tenant* out) {
  out->set_name(TenantResource(t.id));
  out->set_display_name(t.display_name);
  convert::SetTimestampNanos(t.create_ns, out->mutable_create_time());
  QuotaToProto(t.quota, out->mutable_quota());
}

void FillSite(const SiteInfo& s, v1::Site* out) {
  out->set_name(SiteResource(s.tenant, s.id));
  out->set_display_name(s.display_name);
  convert::SetTimestampNanos(s.create_ns, out->mutable_create_time());
  out->set_map_revision(s.map_revision);
  out->set_device_count(s.device_count);
}

void FillKey(const ApiKeyInfo& k, v1::ApiKey* out) {
  out->set_name(ApiKeyResource(k.tenant, k.id));
  out->set_display_name(k.display_name);
  out->set_role(RoleToProto(k.role));
  convert::SetTimestampNanos(k.create_unix_ns, out->mutable_create_time());
}

void SetDeleteTime(v1::DeleteResponse* r) {
  convert::SetTimestampNanos(std::chrono::duration_cast<std::chrono::nanoseconds>(
                   std::chrono::system_clock::now().time_since_epoch())
                   .count(),
               r->mutable_delete_time());
}

Status CheckFinite(double v, const char* field) {
  if (!std::isfinite(v)) return Status::InvalidArgument(std::string(field) + ": not finite");
  return Status::Ok();
}

}  // namespace

namespace reads {

Status GetTenant(const ServiceEnv& env, const Caller& caller, const v1::GetTenantRequest& req, v1::Tenant* resp) {
  LOCD_ASSIGN_OR_RETURN(std::string t, ParseTenantName(req.name(), "name"));
  LOCD_RETURN_IF_ERROR(Authorize(caller, t, Access::kRead));
  LOCD_ASSIGN_OR_RETURN(TenantInfo info, env.catalog->GetTenant(t));
  FillTenant(info, resp);
  return Status::Ok();
}

Status ListTenants(const ServiceEnv& env, const Caller& caller, const v1::ListTenantsRequest& req,
                     v1::ListTenantsResponse* resp) {
  LOCD_ASSIGN_OR_RETURN(Principal p, caller.principal);
  std::vector<TenantInfo> all = env.catalog->ListTenants();
  if (!p.global) {
    LOCD_RETURN_IF_ERROR(CheckAccess(p, p.tenant, Access::kRead));
    std::erase_if(all, [&](const TenantInfo& t) { return t.id != p.tenant; });
  }
  std::string next;
  LOCD_RETURN_IF_ERROR(Paginate(&all, req.page_size(), req.page_token(),
                                [](const TenantInfo& t) { return t.id; }, &next));
  for (const auto& t : all) FillTenant(t, resp->add_tenants());
  resp->set_next_page_token(next);
  return Status::Ok();
}

Status GetSite(const ServiceEnv& env, const Caller& caller, const v1::GetSiteRequest& req, v1::Site* resp) {
  LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteName(req.name(), "name"));
  LOCD_RETURN_IF_ERROR(Authorize(caller, n.tenant, Access::kRead));
  LOCD_ASSIGN_OR_RETURN(auto site, env.catalog->FindSite(n.tenant, n.site));
  FillSite(site->info(), resp);
  return Status::Ok();
}

Status ListSites(const ServiceEnv& env, const Caller& caller, const v1::ListSitesRequest& req, v1::ListSitesResponse* resp) {
  LOCD_ASSIGN_OR_RETURN(std::string t, ParseTenantName(req.parent(), "parent"));
  LOCD_RETURN_IF_ERROR(Authorize(caller, t, Access::kRead));
  LOCD_ASSIGN_OR_RETURN(std::vector<SiteInfo> sites, env.catalog->ListSites(t));
  std::string next;
  LOCD_RETURN_IF_ERROR(Paginate(&sites, req.page_size(), req.page_token(),
                                [](const SiteInfo& s) { return s.id; }, &next));
  for (const auto& s : sites) FillSite(s, resp->add_sites());
  resp->set_next_page_token(next);
  return Status::Ok();
}

Status GetSiteMap(const ServiceEnv& env, const Caller& caller, const v1::GetSiteMapRequest& req, v1::SiteMap* resp) {
  LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteMapName(req.name(), "name"));
  LOCD_RETURN_IF_ERROR(Authorize(caller, n.tenant, Access::kRead));
  LOCD_ASSIGN_OR_RETURN(auto site, env.catalog->FindSite(n.tenant, n.site));
  SiteMapToProto(n.tenant, n.site, site->map(), resp);
  return Status::Ok();
}

Status GetDevice(const ServiceEnv& env, const Caller& caller, const v1::GetDeviceRequest& req, v1::Device* resp) {
  LOCD_ASSIGN_OR_RETURN(auto dev, FindDevice(env, caller, req.name(), "name", Access::kRead));
  DeviceToProto(*dev, dev->spec(), dev->update_ns(), resp);
  return Status::Ok();
}

Status ListDevices(const ServiceEnv& env, const Caller& caller, const v1::ListDevicesRequest& req,
                     v1::ListDevicesResponse* resp) {
  LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteName(req.parent(), "parent"));
  LOCD_RETURN_IF_ERROR(Authorize(caller, n.tenant, Access::kRead));
  LOCD_ASSIGN_OR_RETURN(auto site, env.catalog->FindSite(n.tenant, n.site));
  auto devices = site->Devices();
  if (req.kind() != v1::DEVICE_KIND_UNSPECIFIED)
    std::erase_if(devices, [&](const std::shared_ptr<Device>& d) { return convert::DeviceKindToProto(d->spec().kind) != req.kind(); });
  std::string next;
  LOCD_RETURN_IF_ERROR(Paginate(&devices, req.page_size(), req.page_token(),
                                [](const std::shared_ptr<Device>& d) { return d->id; }, &next));
  for (const auto& d : devices) DeviceToProto(*d, d->spec(), d->update_ns(), resp->add_devices());
  resp->set_next_page_token(next);
  return Status::Ok();
}

}  // namespace reads

namespace {

class AdminService final : public RawService<v1::Admin::CallbackService> {
 public:
  explicit AdminService(const ServiceEnv& env) : env_(env) {
    // Registered raw (server/raw_call.h): undecodable requests are INVALID_ARGUMENT.
    // Admin calls run on the admin executor (never on gRPC's callback threads: a map of millions
    // of tags takes seconds, a commit waits for an fsync), one at a time per calling tenant, the
    // tenants served round robin.
#define LOCD_SYNC_UNARY(Method, Req, Resp)                                                               \
  RegisterRawUnary<Req, Resp>(this, "locd.v1.Admin", #Method, [this](UnaryCall<Req, Resp>* c) {          \
    auto p = Authenticate(c->ctx(), env_);                                                               \
    if (!p.ok()) return c->Done(p.status());                                                             \
    RunAdmin(*p, [this, c] { c->Done(Do##Method(c->ctx(), c->req, &c->resp)); });                       \
  });
    // The reads are shared with the HTTP API (server/reads.h).
#define LOCD_READ_UNARY(Method, Req, Resp)                                                               \
  RegisterRawUnary<Req, Resp>(this, "locd.v1.Admin", #Method, [this](UnaryCall<Req, Resp>* c) {          \
    Caller caller = CallerOf(c->ctx(), env_);                                                            \
    if (!caller.principal.ok()) return c->Done(caller.principal.status());                               \
    const Principal p = *caller.principal;                                                               \
    RunAdmin(p, [this, c, caller = std::move(caller)] { c->Done(reads::Method(env_, caller, c->req, &c->resp)); }); \
  });
    LOCD_SYNC_UNARY(CreateTenant, v1::CreateTenantRequest, v1::Tenant)
    LOCD_READ_UNARY(GetTenant, v1::GetTenantRequest, v1::Tenant)
    LOCD_READ_UNARY(ListTenants, v1::ListTenantsRequest, v1::ListTenantsResponse)
    LOCD_SYNC_UNARY(DeleteTenant, v1::DeleteTenantRequest, v1::DeleteResponse)
    LOCD_SYNC_UNARY(SetTenantQuota, v1::SetTenantQuotaRequest, v1::Tenant)
    LOCD_SYNC_UNARY(CreateSite, v1::CreateSiteRequest, v1::Site)
    LOCD_READ_UNARY(GetSite, v1::GetSiteRequest, v1::Site)
    LOCD_READ_UNARY(ListSites, v1::ListSitesRequest, v1::ListSitesResponse)
    LOCD_SYNC_UNARY(DeleteSite, v1::DeleteSiteRequest, v1::DeleteResponse)
    LOCD_READ_UNARY(GetSiteMap, v1::GetSiteMapRequest, v1::SiteMap)
    LOCD_SYNC_UNARY(ReplaceSiteMap, v1::ReplaceSiteMapRequest, v1::SiteMap)
    LOCD_SYNC_UNARY(CreateDevice, v1::CreateDeviceRequest, v1::Device)
    LOCD_READ_UNARY(GetDevice, v1::GetDeviceRequest, v1::Device)
    LOCD_READ_UNARY(ListDevices, v1::ListDevicesRequest, v1::ListDevicesResponse)
    LOCD_SYNC_UNARY(UpdateDevice, v1::UpdateDeviceRequest, v1::Device)
    LOCD_SYNC_UNARY(DeleteDevice, v1::DeleteDeviceRequest, v1::DeleteResponse)
    LOCD_SYNC_UNARY(CalibrateRssi, v1::CalibrateRssiRequest, v1::CalibrateRssiResponse)
    LOCD_SYNC_UNARY(CreateApiKey, v1::CreateApiKeyRequest, v1::CreateApiKeyResponse)
    LOCD_SYNC_UNARY(ListApiKeys, v1::ListApiKeysRequest, v1::ListApiKeysResponse)
    LOCD_SYNC_UNARY(DeleteApiKey, v1::DeleteApiKeyRequest, v1::DeleteResponse)
    LOCD_SYNC_UNARY(Backup, v1::BackupRequest, v1::BackupResponse)
    LOCD_SYNC_UNARY(CreateWebhook, v1::CreateWebhookRequest, v1::Webhook)
    LOCD_SYNC_UNARY(GetWebhook, v1::GetWebhookRequest, v1::Webhook)
    LOCD_SYNC_UNARY(ListWebhooks, v1::ListWebhooksRequest, v1::ListWebhooksResponse)
    LOCD_SYNC_UNARY(DeleteWebhook, v1::DeleteWebhookRequest, v1::DeleteResponse)
#undef LOCD_SYNC_UNARY
#undef LOCD_READ_UNARY
    RegisterRawUnary<v1::SetPoseRequest, v1::Pose>(this, "locd.v1.Admin", "SetPose",
                                                   [this](auto* c) { HandleSetPose(c); });
    RegisterRawUnary<v1::ResetDeviceRequest, v1::Pose>(this, "locd.v1.Admin", "ResetDevice",
                                                       [this](auto* c) { HandleResetDevice(c); });
  }

 private:
  void HandleSetPose(UnaryCall<v1::SetPoseRequest, v1::Pose>* c) {
    grpc::CallbackServerContext* ctx = c->ctx();
    const v1::SetPoseRequest* req = &c->req;
    std::shared_ptr<Device> dev;
    std::optional<int64_t> t_ns;
    Vec3 pose;
    Mat3 cov;
    Status st = PrepareSetPose(ctx, *req, &dev, &t_ns, &pose, &cov);
    if (!st.ok()) {
      c->Done(st);
      return;
    }
    env_.engine->SetPose(dev, t_ns, pose, cov, [c](StatusOr<std::shared_ptr<const PoseSnapshot>> p) {
      if (!p.ok()) {
        c->Done(p.status());
        return;
      }
      PoseToProto(**p, &c->resp);
      c->Done(Status::Ok());
    });
  }

  void HandleResetDevice(UnaryCall<v1::ResetDeviceRequest, v1::Pose>* c) {
    grpc::CallbackServerContext* ctx = c->ctx();
    const v1::ResetDeviceRequest* req = &c->req;
    auto dev = FindDevice(ctx, req->name(), "name", Access::kAdmin);
    if (!dev.ok()) {
      c->Done(dev.status());
      return;
    }
    ResetOptions opts;
    opts.reset_sequence = req->reset_sequence();
    opts.keep_pose = req->keep_pose();
    opts.pose_t_ns = WallNowNs();
    if (req->has_pose_time()) {
      auto t = convert::NanosFromTimestamp(req->pose_time(), "pose_time");
      if (!t.ok()) {
        c->Done(t.status());
        return;
      }
      if (*t > WallNowNs() + env_.max_clock_skew_ns) {
        c->Done(Status::InvalidArgument("pose_time: " + FormatUtc(*t) + " is more than " +
                                        FormatEventTime(env_.max_clock_skew_ns) +
                                        " (--max-clock-skew) ahead of the server clock"));
        return;
      }
      opts.pose_t_ns = *t;
    }
    env_.engine->ResetDevice(*dev, opts, [c](StatusOr<std::shared_ptr<const PoseSnapshot>> p) {
      if (!p.ok()) {
        c->Done(p.status());
        return;
      }
      PoseToProto(**p, &c->resp);
      c->Done(Status::Ok());
    });
  }

  void RunAdmin(const Principal& p, std::function<void()> job) {
    if (env_.admin_executor == nullptr) return job();
    env_.admin_executor->Submit(p.global ? std::string() : p.tenant, std::move(job));
  }

  StatusOr<std::shared_ptr<Device>> FindDevice(grpc::CallbackServerContext* ctx, const std::string& name,
                                               const char* field, Access access) {
    return reads::FindDevice(env_, CallerOf(ctx, env_), name, field, access);
  }

  Status PrepareSetPose(grpc::CallbackServerContext* ctx, const v1::SetPoseRequest& req,
                        std::shared_ptr<Device>* dev, std::optional<int64_t>* t_ns, Vec3* pose, Mat3* cov) {
    LOCD_ASSIGN_OR_RETURN(DeviceName n, ParseDeviceName(req.device(), "device"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kAdmin));
    LOCD_RETURN_IF_ERROR(CheckFinite(req.x(), "x"));
    LOCD_RETURN_IF_ERROR(CheckFinite(req.y(), "y"));
    LOCD_RETURN_IF_ERROR(CheckFinite(req.theta(), "theta"));
    if (req.covariance_size() != 9)
      return Status::InvalidArgument("covariance: expected 9 values (3x3 row-major), got " +
                                     std::to_string(req.covariance_size()));
    if (std::fabs(req.x()) > SiteMap::kMaxCoordinate || std::fabs(req.y()) > SiteMap::kMaxCoordinate)
      return Status::InvalidArgument("x, y: must be within +-1e6 m");
    for (int i = 0; i < 9; ++i) {
      if (!std::isfinite(req.covariance(i)))
        return Status::InvalidArgument("covariance[" + std::to_string(i) + "]: not finite");
      if (std::fabs(req.covariance(i)) > kMaxVariance)
        return Status::InvalidArgument("covariance[" + std::to_string(i) + "]: must be within +-1e6 (a standard "
                                       "deviation of 1 km is already unknown: use ResetDevice to re-localize)");
      (*cov)(i / 3, i % 3) = req.covariance(i);
    }
    *pose = Vec3(req.x(), req.y(), req.theta());
    if (req.has_time()) {
      LOCD_ASSIGN_OR_RETURN(int64_t t, convert::NanosFromTimestamp(req.time(), "time"));
      if (t > WallNowNs() + env_.max_clock_skew_ns)
        return Status::InvalidArgument("time: " + FormatUtc(t) + " is more than " +
                                       FormatEventTime(env_.max_clock_skew_ns) +
                                       " (--max-clock-skew) ahead of the server clock");
      *t_ns = t;
    }
    LOCD_ASSIGN_OR_RETURN(*dev, env_.catalog->FindDevice(n.tenant, n.site, n.device));
    return Status::Ok();
  }

  // --- tenants ---
  Status DoCreateTenant(grpc::CallbackServerContext* ctx, const v1::CreateTenantRequest& req, v1::Tenant* resp) {
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, req.tenant_id(), Access::kGlobalAdmin));
    TenantQuota quota;
    LOCD_RETURN_IF_ERROR(MergeQuota(req.tenant().quota(), &quota).WithPrefix("tenant"));
    LOCD_ASSIGN_OR_RETURN(TenantInfo t,
                          env_.catalog->CreateTenant(req.tenant_id(), req.tenant().display_name(), quota));
    FillTenant(t, resp);
    return Status::Ok();
  }
  Status DoSetTenantQuota(grpc::CallbackServerContext* ctx, const v1::SetTenantQuotaRequest& req, v1::Tenant* resp) {
    LOCD_ASSIGN_OR_RETURN(std::string t, ParseTenantName(req.name(), "name"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, t, Access::kGlobalAdmin));
    LOCD_ASSIGN_OR_RETURN(TenantInfo info, env_.catalog->GetTenant(t));
    LOCD_RETURN_IF_ERROR(MergeQuota(req.quota(), &info.quota));
    LOCD_ASSIGN_OR_RETURN(TenantInfo out, env_.catalog->SetTenantQuota(t, info.quota));
    FillTenant(out, resp);
    return Status::Ok();
  }
  Status DoDeleteTenant(grpc::CallbackServerContext* ctx, const v1::DeleteTenantRequest& req,
                        v1::DeleteResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(std::string t, ParseTenantName(req.name(), "name"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, t, Access::kGlobalAdmin));
    LOCD_RETURN_IF_ERROR(env_.catalog->DeleteTenant(t));
    SetDeleteTime(resp);
    return Status::Ok();
  }

  // --- sites ---
  Status DoCreateSite(grpc::CallbackServerContext* ctx, const v1::CreateSiteRequest& req, v1::Site* resp) {
    LOCD_ASSIGN_OR_RETURN(std::string t, ParseTenantName(req.parent(), "parent"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, t, Access::kAdmin));
    std::optional<SiteMapSpec> spec;
    if (req.has_map()) {
      LOCD_ASSIGN_OR_RETURN(SiteMapSpec s, convert::SiteMapFromProto(req.map()));
      spec = std::move(s);
    }
    LOCD_ASSIGN_OR_RETURN(SiteInfo info, env_.catalog->CreateSite(t, req.site_id(), req.site().display_name(),
                                                                  spec ? &*spec : nullptr));
    FillSite(info, resp);
    return Status::Ok();
  }
  Status DoDeleteSite(grpc::CallbackServerContext* ctx, const v1::DeleteSiteRequest& req, v1::DeleteResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteName(req.name(), "name"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kAdmin));
    LOCD_RETURN_IF_ERROR(env_.catalog->DeleteSite(n.tenant, n.site));
    SetDeleteTime(resp);
    return Status::Ok();
  }

  // --- maps ---
  Status DoReplaceSiteMap(grpc::CallbackServerContext* ctx, const v1::ReplaceSiteMapRequest& req,
                          v1::SiteMap* resp) {
    LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteMapName(req.map().name(), "map.name"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kAdmin));
    LOCD_ASSIGN_OR_RETURN(SiteMapSpec spec, convert::SiteMapFromProto(req.map()));
    LOCD_ASSIGN_OR_RETURN(MapInfo info, env_.catalog->ReplaceMap(n.tenant, n.site, std::move(spec), req.validate_only()));
    SiteMapToProto(n.tenant, n.site, info, resp);
    return Status::Ok();
  }

  // --- devices ---
  Status DoCreateDevice(grpc::CallbackServerContext* ctx, const v1::CreateDeviceRequest& req, v1::Device* resp) {
    LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteName(req.parent(), "parent"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kAdmin));
    LOCD_ASSIGN_OR_RETURN(DeviceSpec spec, convert::DeviceSpecFromProto(req.device()));
    LOCD_ASSIGN_OR_RETURN(DeviceInfo info, env_.catalog->CreateDevice(n.tenant, n.site, req.device_id(), spec));
    DeviceToProto(*info.device, info.spec, info.update_ns, resp);
    return Status::Ok();
  }
  Status DoUpdateDevice(grpc::CallbackServerContext* ctx, const v1::UpdateDeviceRequest& req, v1::Device* resp) {
    LOCD_ASSIGN_OR_RETURN(auto dev, FindDevice(ctx, req.device().name(), "device.name", Access::kAdmin));
    v1::Device merged;
    if (req.update_mask().paths_size() == 0) {
      merged = req.device();
    } else {
      DeviceToProto(*dev, dev->spec(), dev->update_ns(), &merged);
      for (int i = 0; i < req.update_mask().paths_size(); ++i) {
        const std::string& p = req.update_mask().paths(i);
        if (p == "display_name") merged.set_display_name(req.device().display_name());
        else if (p == "kind") merged.set_kind(req.device().kind());
        else if (p == "rfid_reader") *merged.mutable_rfid_reader() = req.device().rfid_reader();
        else if (p == "odometry_noise") *merged.mutable_odometry_noise() = req.device().odometry_noise();
        else if (p == "imu_noise") *merged.mutable_imu_noise() = req.device().imu_noise();
        else if (p == "filter") *merged.mutable_filter() = req.device().filter();
        else
          return Status::InvalidArgument("update_mask.paths[" + std::to_string(i) + "]: unknown or read-only field '" + p + "'");
      }
    }
    LOCD_ASSIGN_OR_RETURN(DeviceSpec spec, convert::DeviceSpecFromProto(merged));
    LOCD_ASSIGN_OR_RETURN(DeviceInfo info, env_.catalog->UpdateDevice(dev->tenant, dev->site, dev->id, spec));
    DeviceToProto(*info.device, info.spec, info.update_ns, resp);
    return Status::Ok();
  }
  Status DoDeleteDevice(grpc::CallbackServerContext* ctx, const v1::DeleteDeviceRequest& req, v1::DeleteResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(DeviceName n, ParseDeviceName(req.name(), "name"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kAdmin));
    LOCD_RETURN_IF_ERROR(env_.catalog->DeleteDevice(n.tenant, n.site, n.device));
    SetDeleteTime(resp);
    return Status::Ok();
  }

  // --- calibration ---
  Status DoCalibrateRssi(grpc::CallbackServerContext* ctx, const v1::CalibrateRssiRequest& req,
                         v1::CalibrateRssiResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteName(req.site(), "site"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kAdmin));
    const double pitch = req.radio_map_pitch();
    if (pitch != 0 && (!(pitch > 0) || !std::isfinite(pitch) || pitch > 1000))
      return Status::InvalidArgument("radio_map_pitch: must be in (0, 1000] m (0: no radio map), got " + FormatNumber(pitch));
    LOCD_ASSIGN_OR_RETURN(auto site, env_.catalog->FindSite(n.tenant, n.site));
    std::vector<RssiSample> samples;
    samples.reserve(static_cast<size_t>(req.samples_size()));
    for (const auto& s : req.samples()) samples.push_back({Vec2(s.x(), s.y()), s.ap_id(), s.rssi_dbm()});
    const MapInfo map = site->map();
    auto result = locd::CalibrateRssi(*map.map, samples);
    if (!result.ok()) return result.status().WithPrefix("samples");
    std::vector<locd::ApCalibration> aps = result->aps;
    std::sort(aps.begin(), aps.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
    for (const auto& a : aps) {
      auto* c = resp->add_calibrations();
      c->set_ap_id(a.id);
      c->set_a_dbm(a.a_dbm);
      c->set_n(a.n);
      c->set_r_db2(a.r_db2);
      c->set_sample_count(static_cast<int32_t>(a.samples));
      // RMS residual of this AP from its dof-corrected variance: sqrt(R_i * dof / m_i).
      c->set_rms_residual_db(a.samples > 0 ? std::sqrt(a.r_db2 * a.dof / static_cast<double>(a.samples)) : 0.0);
    }
    if (!req.apply() && pitch == 0) return Status::Ok();
    SiteMapSpec spec = map.map->spec();
    LOCD_RETURN_IF_ERROR(ApplyCalibration(*result, /*use_pooled_r=*/false, &spec));
    if (pitch > 0) {  // over the calibrated access points
      size_t skipped = 0;
      LOCD_RETURN_IF_ERROR(AddRadioMap(samples, pitch, &spec, &skipped).WithPrefix("samples"));
      auto* sum = resp->mutable_radio_map();
      sum->set_pitch(pitch);
      sum->set_node_count(static_cast<int32_t>(spec.radio_map->nodes.size()));
      sum->set_reading_count(static_cast<int64_t>(spec.radio_map->ReadingCount()));
      sum->set_skipped_samples(static_cast<int64_t>(skipped));
    }
    // Without apply: validated as ReplaceSiteMap's validate_only (the map, and every device over it).
    auto info = env_.catalog->ReplaceMap(n.tenant, n.site, std::move(spec), /*validate_only=*/!req.apply());
    if (!info.ok()) return info.status().WithPrefix("samples");
    if (req.apply()) SiteMapToProto(n.tenant, n.site, *info, resp->mutable_map());
    return Status::Ok();
  }

  // --- API keys ---
  Status DoCreateApiKey(grpc::CallbackServerContext* ctx, const v1::CreateApiKeyRequest& req,
                        v1::CreateApiKeyResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(std::string t, ParseTenantName(req.parent(), "parent"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, t, Access::kAdmin));
    LOCD_ASSIGN_OR_RETURN(Role role, RoleFromProto(req.api_key().role(), "api_key.role"));
    LOCD_ASSIGN_OR_RETURN(auto usage, env_.catalog->Usage(t));
    const int64_t max_keys = usage->quota().max_api_keys;
    if (static_cast<int64_t>(env_.keys->List(t).size()) >= max_keys) return QuotaExceeded(t, "max_api_keys", max_keys);
    std::string secret;
    LOCD_ASSIGN_OR_RETURN(ApiKeyInfo k, env_.keys->Create(t, role, req.api_key().display_name(), &secret));
    FillKey(k, resp->mutable_api_key());
    resp->set_secret(secret);
    return Status::Ok();
  }
  Status DoListApiKeys(grpc::CallbackServerContext* ctx, const v1::ListApiKeysRequest& req,
                       v1::ListApiKeysResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(std::string t, ParseTenantName(req.parent(), "parent"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, t, Access::kAdmin));
    LOCD_RETURN_IF_ERROR(env_.catalog->GetTenant(t).status());
    auto keys = env_.keys->List(t);
    std::string next;
    LOCD_RETURN_IF_ERROR(Paginate(&keys, req.page_size(), req.page_token(),
                                  [](const ApiKeyInfo& k) { return k.id; }, &next));
    for (const auto& k : keys) FillKey(k, resp->add_api_keys());
    resp->set_next_page_token(next);
    return Status::Ok();
  }
  Status DoDeleteApiKey(grpc::CallbackServerContext* ctx, const v1::DeleteApiKeyRequest& req,
                        v1::DeleteResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(ApiKeyName n, ParseApiKeyName(req.name(), "name"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kAdmin));
    LOCD_RETURN_IF_ERROR(env_.keys->Delete(n.tenant, n.key));
    SetDeleteTime(resp);
    return Status::Ok();
  }

  // --- webhooks ---
  Status DoCreateWebhook(grpc::CallbackServerContext* ctx, const v1::CreateWebhookRequest& req, v1::Webhook* resp) {
    LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteName(req.parent(), "parent"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kAdmin));
    LOCD_ASSIGN_OR_RETURN(WebhookSpec spec, WebhookSpecFromProto(req.webhook()));
    spec.tenant = n.tenant;
    spec.site = n.site;
    spec.id = req.webhook_id();
    LOCD_ASSIGN_OR_RETURN(WebhookSpec out, env_.catalog->CreateWebhook(std::move(spec)));
    WebhookSpecToProto(out, /*with_secret=*/true, resp);  // the only time the secret is shown
    WebhookStatsToProto(WebhookStats{}, resp->mutable_status());
    return Status::Ok();
  }
  Status DoGetWebhook(grpc::CallbackServerContext* ctx, const v1::GetWebhookRequest& req, v1::Webhook* resp) {
    LOCD_ASSIGN_OR_RETURN(WebhookName n, ParseWebhookName(req.name(), "name"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kRead));
    WebhookStats st;
    LOCD_ASSIGN_OR_RETURN(WebhookSpec spec, env_.catalog->GetWebhook(n.tenant, n.site, n.webhook, &st));
    WebhookSpecToProto(spec, /*with_secret=*/false, resp);
    WebhookStatsToProto(st, resp->mutable_status());
    return Status::Ok();
  }
  Status DoListWebhooks(grpc::CallbackServerContext* ctx, const v1::ListWebhooksRequest& req,
                        v1::ListWebhooksResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(SiteName n, ParseSiteName(req.parent(), "parent"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kRead));
    std::vector<WebhookStats> stats;
    LOCD_ASSIGN_OR_RETURN(std::vector<WebhookSpec> specs, env_.catalog->ListWebhooks(n.tenant, n.site, &stats));
    std::vector<std::pair<WebhookSpec, WebhookStats>> all;
    for (size_t i = 0; i < specs.size(); ++i) all.emplace_back(std::move(specs[i]), std::move(stats[i]));
    std::string next;
    LOCD_RETURN_IF_ERROR(Paginate(&all, req.page_size(), req.page_token(),
                                  [](const auto& w) { return w.first.id; }, &next));
    for (const auto& [spec, st] : all) {
      v1::Webhook* w = resp->add_webhooks();
      WebhookSpecToProto(spec, /*with_secret=*/false, w);
      WebhookStatsToProto(st, w->mutable_status());
    }
    resp->set_next_page_token(next);
    return Status::Ok();
  }
  Status DoDeleteWebhook(grpc::CallbackServerContext* ctx, const v1::DeleteWebhookRequest& req,
                         v1::DeleteResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(WebhookName n, ParseWebhookName(req.name(), "name"));
    LOCD_RETURN_IF_ERROR(Authorize(ctx, env_, n.tenant, Access::kAdmin));
    LOCD_RETURN_IF_ERROR(env_.catalog->DeleteWebhook(n.tenant, n.site, n.webhook));
    SetDeleteTime(resp);
    return Status::Ok();
  }

  Status DoBackup(grpc::CallbackServerContext* ctx, const v1::BackupRequest& req, v1::BackupResponse* resp) {
    LOCD_ASSIGN_OR_RETURN(Principal p, Authenticate(ctx, env_));
    LOCD_RETURN_IF_ERROR(CheckAccess(p, "", Access::kGlobalAdmin));
    if (!env_.backup) return Status::Unimplemented("backup: not available in this server");
    LOCD_ASSIGN_OR_RETURN(auto info, env_.backup(req.directory()));
    resp->set_directory(req.directory());
    resp->set_last_lsn(info.first);
    resp->set_bytes(info.second);
    convert::SetTimestampNanos(std::chrono::duration_cast<std::chrono::nanoseconds>(
                     std::chrono::system_clock::now().time_since_epoch())
                     .count(),
                 resp->mutable_backup_time());
    return Status::Ok();
  }

  const ServiceEnv env_;
};

}  // namespace

std::unique_ptr<grpc::Service> MakeAdminService(const ServiceEnv& env) {
  return std::make_unique<AdminService>(env);
}

}  // namespace locd::server
