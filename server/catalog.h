// Catalog: tenants, sites, site maps and devices, and the admin operations on them. Every
// operation returns a core Status; the gRPC edge converts it. Filter-state changes (install,
// rebind, remove) are handed to the Engine, in order with the device's events.
//
// Thread safety: thread-safe. Catalog::mu_ protects the tenant/site tree; Site::mu_ protects
// a site's map and device table. Both are held only to read or to publish, never while a
// change is committed to the store or an estimator is built: writers first take a write lock
// (Catalog::write_mu_ for tenants and sites, Site::write_mu_ for a site's map and devices),
// prepare and commit under it, then publish under mu_. So ingest and queries never wait on
// an fsync or on another tenant's admin call. Lock order: Catalog::write_mu_, Site::write_mu_,
// Catalog::mu_, Site::mu_.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "core/common/status.h"
#include "core/filters/device_config.h"
#include "core/filters/estimator.h"
#include "core/map/site_map.h"
#include "server/device.h"
#include "server/quota.h"

namespace locd::server {

class Engine;
class KeyStore;
class Store;
struct WriteSet;
class WatchHub;
class WebhookDispatcher;
struct WebhookSpec;
struct WebhookStats;

// Builds a device's estimator (core MakeEstimator in the product; tests may inject another).
using EstimatorFactory = std::function<StatusOr<std::unique_ptr<Estimator>>(
    const DeviceConfig&, std::shared_ptr<const SiteMap>)>;

struct TenantInfo {
  std::string id;
  std::string display_name;
  int64_t create_ns = 0;
  TenantQuota quota;
};

struct MapInfo {
  std::shared_ptr<const SiteMap> map;  // never null (empty map before the first upload)
  int64_t revision = 0;                // 0 = no map uploaded yet
  int64_t update_ns = 0;
};

struct SiteInfo {
  std::string tenant;
  std::string id;
  std::string display_name;
  int64_t create_ns = 0;
  int64_t map_revision = 0;
  int device_count = 0;
};

struct DeviceInfo {
  std::shared_ptr<Device> device;
  DeviceSpec spec;
  int64_t update_ns = 0;
};

class Site {
 public:
  Site(std::string tenant, std::string id, std::string display_name, int64_t create_ns,
       MapInfo map, std::shared_ptr<TenantUsage> usage);
  Site(const Site&) = delete;
  Site& operator=(const Site&) = delete;

  // Constant after construction.
  const std::string tenant;
  const std::string id;
  const std::string name;  // tenants/t/sites/s
  const int64_t create_ns;
  const std::shared_ptr<TenantUsage> usage;  // the tenant's quotas and usage; never null

  SiteInfo info() const;
  MapInfo map() const;
  std::shared_ptr<Device> FindDevice(const std::string& id) const;
  std::vector<std::shared_ptr<Device>> Devices() const;  // sorted by id
  // One lock for an ingest batch: the current map and the devices named in `ids` (nullptr
  // for unknown ones), in the same order.
  MapInfo Lookup(const std::vector<std::string>& ids, std::vector<std::shared_ptr<Device>>* out) const;

 private:
  friend class Catalog;
  std::mutex write_mu_;  // serializes changes of this site's map and devices
  mutable std::mutex mu_;
  // Protected by mu_.
  std::string display_name_;
  MapInfo map_;
  std::map<std::string, std::shared_ptr<Device>> devices_;
  bool deleted_ = false;
};

class Catalog {
 public:
  // Every change is committed through engine->WriteCatalog / the device commands before it
  // is visible (durable when the engine's log has a store).
  Catalog(Engine* engine, WatchHub* hub, KeyStore* keys, EstimatorFactory factory);
  Catalog(const Catalog&) = delete;
  Catalog& operator=(const Catalog&) = delete;

  StatusOr<TenantInfo> CreateTenant(const std::string& id, const std::string& display_name,
                                    const TenantQuota& quota = {});
  StatusOr<TenantInfo> SetTenantQuota(const std::string& id, const TenantQuota& quota);
  // The tenant's quotas and usage counters; NOT_FOUND for an unknown tenant.
  StatusOr<std::shared_ptr<TenantUsage>> Usage(const std::string& tenant) const;
  StatusOr<TenantInfo> GetTenant(const std::string& id) const;
  std::vector<TenantInfo> ListTenants() const;  // sorted by id
  Status DeleteTenant(const std::string& id);

  // `map` may be null (no map yet).
  StatusOr<SiteInfo> CreateSite(const std::string& tenant, const std::string& id,
                                const std::string& display_name, const SiteMapSpec* map);
  StatusOr<std::shared_ptr<Site>> FindSite(const std::string& tenant, const std::string& id) const;
  StatusOr<std::vector<SiteInfo>> ListSites(const std::string& tenant) const;
  Status DeleteSite(const std::string& tenant, const std::string& id);

  // Validates and (unless validate_only) atomically replaces the map; every device's filter is
  // rebuilt over it (keeping its pose). INVALID_ARGUMENT for a bad map, FAILED_PRECONDITION if
  // a device's filter cannot run on it (nothing changes then).
  StatusOr<MapInfo> ReplaceMap(const std::string& tenant, const std::string& site, SiteMapSpec spec,
                               bool validate_only);
  // Replaces only the access points' model parameters (RSSI calibration).
  StatusOr<MapInfo> UpdateAccessPoints(const std::string& tenant, const std::string& site,
                                       const std::vector<AccessPoint>& calibrated);

  StatusOr<DeviceInfo> CreateDevice(const std::string& tenant, const std::string& site,
                                    const std::string& id, DeviceSpec spec);
  StatusOr<std::shared_ptr<Device>> FindDevice(const std::string& tenant, const std::string& site,
                                               const std::string& id) const;
  // Replaces the spec; if anything but display_name changed, the filter is rebuilt.
  StatusOr<DeviceInfo> UpdateDevice(const std::string& tenant, const std::string& site,
                                    const std::string& id, DeviceSpec spec);
  Status DeleteDevice(const std::string& tenant, const std::string& site, const std::string& id);

  // Webhooks of a site (server/webhooks.h): the configuration is committed here, the delivery
  // runs in the dispatcher. FAILED_PRECONDITION without a dispatcher (set_webhooks).
  void set_webhooks(WebhookDispatcher* webhooks) { webhooks_ = webhooks; }
  WebhookDispatcher* webhooks() const { return webhooks_; }
  // Validates (URL, allow list, filters; a secret is generated if empty), checks max_webhooks,
  // commits and starts delivering. Returns the stored spec (with the secret).
  StatusOr<WebhookSpec> CreateWebhook(WebhookSpec spec);
  StatusOr<WebhookSpec> GetWebhook(const std::string& tenant, const std::string& site, const std::string& id,
                                   WebhookStats* stats) const;
  // Sorted by id.
  StatusOr<std::vector<WebhookSpec>> ListWebhooks(const std::string& tenant, const std::string& site,
                                                  std::vector<WebhookStats>* stats) const;
  Status DeleteWebhook(const std::string& tenant, const std::string& site, const std::string& id);

  // Validates a spec as CreateDevice would (defaults applied to spec->config.filter.kind).
  Status NormalizeSpec(DeviceSpec* spec) const;

  // Recovery (server/recovery.cc): puts back what the store holds, without logging it.
  void RestoreTenant(const TenantInfo& t);
  Status RestoreSite(const std::string& tenant, const std::string& id, const std::string& display_name,
                     int64_t create_ns, MapInfo map);
  StatusOr<std::shared_ptr<Device>> RestoreDevice(const std::string& tenant, const std::string& site,
                                                  const std::string& id, DeviceSpec spec, int64_t create_ns,
                                                  int64_t update_ns, uint64_t install_lsn);
  // A stored webhook (not re-checked against the allow list: every delivery is).
  Status RestoreWebhook(const WebhookSpec& spec);
  const EstimatorFactory& factory() const { return factory_; }

  // Catalog keys (store.proto).
  static std::string TenantKey(const std::string& t);
  static std::string SiteKey(const std::string& t, const std::string& s);
  static std::string MapKey(const std::string& t, const std::string& s, int64_t revision);
  static std::string DeviceKey(const std::string& t, const std::string& s, const std::string& d);
  static std::string KeyKey(const std::string& hash);
  static std::string WebhookKey(const std::string& t, const std::string& s, const std::string& w);

 private:
  struct Tenant {
    TenantInfo info;
    std::shared_ptr<TenantUsage> usage;
    std::map<std::string, std::shared_ptr<Site>> sites;
  };
  static void PutTenant(const TenantInfo& t, WriteSet* w);
  // Devices over all sites of `tenant` (Catalog::mu_ not held).
  int64_t CountDevices(const std::string& tenant) const;
  // max_map_tags, max_radio_map_readings and max_particles.
  static Status CheckMapQuota(const TenantUsage& u, const SiteMapSpec& spec);
  static Status CheckDeviceQuota(const TenantUsage& u, const DeviceSpec& spec);
  StatusOr<std::unique_ptr<Estimator>> Build(const std::string& device_id, const DeviceConfig& cfg,
                                             std::shared_ptr<const SiteMap> map) const;
  // Marks a site deleted and closes its watchers (site->write_mu_ held by the caller).
  void RemoveSite(Site* site);

  Engine* const engine_;
  WatchHub* const hub_;
  KeyStore* const keys_;
  const EstimatorFactory factory_;
  WebhookDispatcher* webhooks_ = nullptr;  // set before serving

  std::mutex write_mu_;  // serializes changes of the tenant/site tree
  mutable std::mutex mu_;
  // Protected by mu_.
  std::map<std::string, Tenant> tenants_;
};

// Server policy on top of core's limits (core/filters/device_config.h): a particle costs ~120
// bytes, so one device holds at most this many (a tenant's quota may be lower).
inline constexpr int kMaxDeviceParticles = 100'000;

// The daemon's check of a device configuration: core's ValidateDeviceConfig (the one set of
// rules every filter applies) plus the server's per-device particle cap.
Status ValidateServerDeviceConfig(const DeviceConfig& cfg);

}  // namespace locd::server
