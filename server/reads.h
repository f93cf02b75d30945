// The read side of the API, shared by the gRPC services (Query, Admin Get/List, Watch) and the
// HTTP/JSON API (server/http_api.h): one implementation per method, taking the Caller (who is
// calling, server/edge.h) instead of a gRPC context, filling the very response message the gRPC
// method returns. The gRPC services call them with CallerOf(ctx); the HTTP API with the
// caller of its headers.
//
// Thread safety: free functions over thread-safe objects (ServiceEnv); they read snapshots
// under short locks and never block an engine worker.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "core/common/status.h"
#include "locd/v1/admin.pb.h"
#include "locd/v1/query.pb.h"
#include "locd/v1/watch.pb.h"
#include "server/edge.h"

namespace locd::server {

class Device;
class TenantUsage;
class WatchHub;
class WatchSubscriber;

namespace reads {

// The device named `name` (request field `field`) after Authorize(caller, its tenant, access).
StatusOr<std::shared_ptr<Device>> FindDevice(const ServiceEnv& env, const Caller& caller, const std::string& name,
                                             std::string_view field, Access access);

// locd.v1.Query (server/query_service.cc).
Status GetPose(const ServiceEnv& env, const Caller& caller, const v1::GetPoseRequest& req, v1::Pose* resp);
Status ListPoses(const ServiceEnv& env, const Caller& caller, const v1::ListPosesRequest& req,
                 v1::ListPosesResponse* resp);
Status GetPoseAt(const ServiceEnv& env, const Caller& caller, const v1::GetPoseAtRequest& req, v1::Pose* resp);
Status GetTrajectory(const ServiceEnv& env, const Caller& caller, const v1::GetTrajectoryRequest& req,
                     v1::Trajectory* resp);
Status GetDeviceStats(const ServiceEnv& env, const Caller& caller, const v1::GetDeviceStatsRequest& req,
                      v1::DeviceStats* resp);

// locd.v1.Admin reads (server/admin_service.cc).
Status GetTenant(const ServiceEnv& env, const Caller& caller, const v1::GetTenantRequest& req, v1::Tenant* resp);
Status ListTenants(const ServiceEnv& env, const Caller& caller, const v1::ListTenantsRequest& req,
                   v1::ListTenantsResponse* resp);
Status GetSite(const ServiceEnv& env, const Caller& caller, const v1::GetSiteRequest& req, v1::Site* resp);
Status ListSites(const ServiceEnv& env, const Caller& caller, const v1::ListSitesRequest& req,
                 v1::ListSitesResponse* resp);
Status GetSiteMap(const ServiceEnv& env, const Caller& caller, const v1::GetSiteMapRequest& req, v1::SiteMap* resp);
Status GetDevice(const ServiceEnv& env, const Caller& caller, const v1::GetDeviceRequest& req, v1::Device* resp);
Status ListDevices(const ServiceEnv& env, const Caller& caller, const v1::ListDevicesRequest& req,
                   v1::ListDevicesResponse* resp);

// locd.v1.Watch (server/watch_service.cc): a started watch. The tenant's watcher slot
// (max_watchers) is taken and the subscriber registered in the hub (seeded with every device's
// latest pose if send_initial), not yet attached to a writer. The destructor detaches the
// subscriber, unsubscribes it and gives the slot back: destroy it after the writer's last call.
class WatchRegistration {
 public:
  WatchRegistration(WatchHub* hub, std::shared_ptr<TenantUsage> usage);
  ~WatchRegistration();
  WatchRegistration(const WatchRegistration&) = delete;
  WatchRegistration& operator=(const WatchRegistration&) = delete;
  WatchSubscriber* sub() const { return sub_.get(); }

 private:
  friend StatusOr<std::unique_ptr<WatchRegistration>> StartWatch(const ServiceEnv&, const Caller&,
                                                                  const v1::WatchRequest&);
  WatchHub* const hub_;
  std::shared_ptr<TenantUsage> usage_;
  std::shared_ptr<WatchSubscriber> sub_;
};

// Validates `req` (site, devices, zones, max_rate_hz), authorizes read access, refuses while
// shutting down and beyond the tenant's max_watchers (RESOURCE_EXHAUSTED naming it).
StatusOr<std::unique_ptr<WatchRegistration>> StartWatch(const ServiceEnv& env, const Caller& caller,
                                                        const v1::WatchRequest& req);

}  // namespace reads
}  // namespace locd::server
