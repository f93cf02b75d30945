#include "server/catalog.h"

#include <chrono>
#include <cmath>

#include <Eigen/Cholesky>

#include "locd/store/v1/store.pb.h"
#include "core/common/text.h"
#include "core/filters/filter_spec.h"
#include "proto/convert/convert.h"
#include "server/auth.h"
#include "server/engine.h"
#include "server/names.h"
#include "server/watch_hub.h"
#include "server/webhooks.h"
#include "server/ordering.h"

namespace locd::server {
namespace {

std::shared_ptr<const SiteMap> EmptyMap() {
  static const std::shared_ptr<const SiteMap> empty = [] {
    auto m = SiteMap::Create(SiteMapSpec{});
    return m.ok() ? m.value() : nullptr;
  }();
  return empty;
}


bool SameConfig(const DeviceSpec& a, const DeviceSpec& b) {
  const DeviceConfig& x = a.config;
  const DeviceConfig& y = b.config;
  return a.kind == b.kind && x.reader.antenna.x == y.reader.antenna.x &&
         x.reader.antenna.y == y.reader.antenna.y && x.reader.antenna.theta == y.reader.antenna.theta &&
         x.reader.shape == y.reader.shape && x.reader.radius == y.reader.radius &&
         x.reader.width == y.reader.width && x.reader.height == y.reader.height && x.reader.R == y.reader.R &&
         x.odometry.alpha == y.odometry.alpha && x.imu.P_diag == y.imu.P_diag && x.imu.Q_diag == y.imu.Q_diag &&
         x.imu.sigma0_diag == y.imu.sigma0_diag && x.imu.nominal_dt == y.imu.nominal_dt &&
         x.filter.kind == y.filter.kind && x.filter.particles == y.filter.particles &&
         x.filter.speed_constraint == y.filter.speed_constraint && x.filter.seed == y.filter.seed &&
         x.filter.miss_reads == y.filter.miss_reads && x.filter.wifi_gate_chi2 == y.filter.wifi_gate_chi2 &&
         x.filter.wifi_bias_fraction == y.filter.wifi_bias_fraction &&
         x.filter.wifi_bias_corr_m == y.filter.wifi_bias_corr_m && x.filter.wifi_bias_tau_s == y.filter.wifi_bias_tau_s &&
         x.filter.wifi_use_radio_map == y.filter.wifi_use_radio_map;
}

std::string PrefixEnd(std::string p) {
  p.push_back('\xff');
  return p;
}

void PutSite(const Site& site, const std::string& display_name, const MapInfo& map, WriteSet* w) {
  store::v1::SiteRecord r;
  r.set_format_version(Store::kFormatVersion);
  r.set_tenant(site.tenant);
  r.set_id(site.id);
  r.set_display_name(display_name);
  r.set_create_ns(site.create_ns);
  r.set_map_revision(map.revision);
  r.set_map_update_ns(map.update_ns);
  w->Put(WriteSet::kCatalog, Catalog::SiteKey(site.tenant, site.id), r.SerializeAsString());
}

void PutMap(const std::string& tenant, const std::string& site, const MapInfo& map, WriteSet* w) {
  if (map.revision == 0) return;
  store::v1::MapRecord r;
  r.set_format_version(Store::kFormatVersion);
  r.set_revision(map.revision);
  r.set_update_ns(map.update_ns);
  convert::SiteMapSpecToProto(map.map->spec(), r.mutable_map());
  w->Put(WriteSet::kCatalog, Catalog::MapKey(tenant, site, map.revision), r.SerializeAsString());
}

void PutDevice(const Device& d, const DeviceSpec& spec, int64_t update_ns, uint64_t install_lsn, WriteSet* w) {
  store::v1::DeviceRecord r;
  r.set_format_version(Store::kFormatVersion);
  r.set_tenant(d.tenant);
  r.set_site(d.site);
  r.set_id(d.id);
  r.set_create_ns(d.create_ns);
  r.set_update_ns(update_ns);
  convert::DeviceSpecToProto(spec, r.mutable_spec());
  r.set_install_lsn(install_lsn);
  w->Put(WriteSet::kCatalog, Catalog::DeviceKey(d.tenant, d.site, d.id), r.SerializeAsString());
}

// Deletes every catalog key of a site (its record, maps, devices, webhooks).
void DeleteSiteKeys(const std::string& tenant, const std::string& site, WriteSet* w) {
  w->Delete(WriteSet::kCatalog, Catalog::SiteKey(tenant, site));
  for (const char* kind : {"m/", "d/", "w/"}) {
    const std::string prefix = kind + tenant + "/" + site + "/";
    w->DeleteRange(WriteSet::kCatalog, prefix, PrefixEnd(prefix));
  }
}

void PutWebhook(const WebhookSpec& spec, WriteSet* w) {
  store::v1::WebhookRecord r;
  r.set_format_version(Store::kFormatVersion);
  r.set_tenant(spec.tenant);
  r.set_site(spec.site);
  r.set_id(spec.id);
  r.set_create_ns(spec.create_ns);
  WebhookSpecToProto(spec, /*with_secret=*/true, r.mutable_spec());
  w->Put(WriteSet::kCatalog, Catalog::WebhookKey(spec.tenant, spec.site, spec.id), r.SerializeAsString());
}

}  // namespace

std::string Catalog::TenantKey(const std::string& t) { return "t/" + t; }
std::string Catalog::SiteKey(const std::string& t, const std::string& s) { return "s/" + t + "/" + s; }
std::string Catalog::MapKey(const std::string& t, const std::string& s, int64_t revision) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(revision));
  return "m/" + t + "/" + s + "/" + buf;
}
std::string Catalog::DeviceKey(const std::string& t, const std::string& s, const std::string& d) {
  return "d/" + t + "/" + s + "/" + d;
}
std::string Catalog::KeyKey(const std::string& hash) { return "k/" + hash; }
std::string Catalog::WebhookKey(const std::string& t, const std::string& s, const std::string& w) {
  return "w/" + t + "/" + s + "/" + w;
}

Status ValidateServerDeviceConfig(const DeviceConfig& cfg) {
  LOCD_RETURN_IF_ERROR(ValidateDeviceConfig(cfg));
  if (cfg.filter.particles > kMaxDeviceParticles)
    return Status::InvalidArgument("filter.particles: must be <= " + std::to_string(kMaxDeviceParticles));
  return Status::Ok();
}

Site::Site(std::string tenant_, std::string id_, std::string display_name, int64_t create_ns_, MapInfo map,
           std::shared_ptr<TenantUsage> usage_)
    : tenant(std::move(tenant_)),
      id(std::move(id_)),
      name(SiteResource(tenant, id)),
      create_ns(create_ns_),
      usage(std::move(usage_)),
      display_name_(std::move(display_name)),
      map_(std::move(map)) {}

SiteInfo Site::info() const {
  std::lock_guard<std::mutex> l(mu_);
  return SiteInfo{tenant, id, display_name_, create_ns, map_.revision, static_cast<int>(devices_.size())};
}

MapInfo Site::map() const {
  std::lock_guard<std::mutex> l(mu_);
  return map_;
}

std::shared_ptr<Device> Site::FindDevice(const std::string& device_id) const {
  std::lock_guard<std::mutex> l(mu_);
  auto it = devices_.find(device_id);
  return it == devices_.end() ? nullptr : it->second;
}

std::vector<std::shared_ptr<Device>> Site::Devices() const {
  std::lock_guard<std::mutex> l(mu_);
  std::vector<std::shared_ptr<Device>> out;
  out.reserve(devices_.size());
  for (const auto& [k, d] : devices_) out.push_back(d);
  return out;
}

MapInfo Site::Lookup(const std::vector<std::string>& ids, std::vector<std::shared_ptr<Device>>* out) const {
  std::lock_guard<std::mutex> l(mu_);
  out->clear();
  for (const auto& i : ids) {
    auto it = devices_.find(i);
    out->push_back(it == devices_.end() ? nullptr : it->second);
  }
  return map_;
}

// ---------------------------------------------------------------------------------------------

Catalog::Catalog(Engine* engine, WatchHub* hub, KeyStore* keys, EstimatorFactory factory)
    : engine_(engine), hub_(hub), keys_(keys), factory_(std::move(factory)) {}

void Catalog::PutTenant(const TenantInfo& t, WriteSet* w) {
  store::v1::TenantRecord r;
  r.set_format_version(Store::kFormatVersion);
  r.set_id(t.id);
  r.set_display_name(t.display_name);
  r.set_create_ns(t.create_ns);
  QuotaToProto(t.quota, r.mutable_quota());
  w->Put(WriteSet::kCatalog, TenantKey(t.id), r.SerializeAsString());
}

StatusOr<TenantInfo> Catalog::CreateTenant(const std::string& id, const std::string& display_name,
                                           const TenantQuota& quota) {
  LOCD_RETURN_IF_ERROR(ValidateId(id, "tenant_id"));
  std::lock_guard<std::mutex> w(write_mu_);
  {
    std::lock_guard<std::mutex> l(mu_);
    if (tenants_.count(id)) return Status::AlreadyExists("tenant '" + TenantResource(id) + "' already exists");
  }
  Tenant t;
  t.info = TenantInfo{id, display_name, WallNowNs(), quota};
  t.usage = std::make_shared<TenantUsage>(id, quota);
  LOCD_RETURN_IF_ERROR(engine_->WriteCatalog([&t](uint64_t, WriteSet* w) { PutTenant(t.info, w); }));
  std::lock_guard<std::mutex> l(mu_);
  tenants_.emplace(id, t);
  return t.info;
}

StatusOr<TenantInfo> Catalog::SetTenantQuota(const std::string& id, const TenantQuota& quota) {
  std::lock_guard<std::mutex> w(write_mu_);
  TenantInfo info;
  std::shared_ptr<TenantUsage> usage;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = tenants_.find(id);
    if (it == tenants_.end()) return Status::NotFound("tenant '" + TenantResource(id) + "' not found");
    info = it->second.info;
    usage = it->second.usage;
  }
  info.quota = quota;
  LOCD_RETURN_IF_ERROR(engine_->WriteCatalog([&info](uint64_t, WriteSet* w) { PutTenant(info, w); }));
  std::lock_guard<std::mutex> l(mu_);
  tenants_.at(id).info.quota = quota;
  usage->set_quota(quota);
  return info;
}

StatusOr<std::shared_ptr<TenantUsage>> Catalog::Usage(const std::string& tenant) const {
  std::lock_guard<std::mutex> l(mu_);
  auto it = tenants_.find(tenant);
  if (it == tenants_.end()) return Status::NotFound("tenant '" + TenantResource(tenant) + "' not found");
  return it->second.usage;
}

int64_t Catalog::CountDevices(const std::string& tenant) const {
  std::vector<std::shared_ptr<Site>> sites;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = tenants_.find(tenant);
    if (it == tenants_.end()) return 0;
    for (const auto& [sid, s] : it->second.sites) sites.push_back(s);
  }
  int64_t n = 0;
  for (const auto& s : sites) n += s->info().device_count;
  return n;
}

Status Catalog::CheckMapQuota(const TenantUsage& u, const SiteMapSpec& spec) {
  const TenantQuota q = u.quota();
  const int64_t tags = spec.DeclaredTagCount();
  if (tags > q.max_map_tags)
    return QuotaExceeded(u.tenant(), "max_map_tags", q.max_map_tags, "the map has " + std::to_string(tags) + " tags");
  const int64_t readings = spec.radio_map ? static_cast<int64_t>(spec.radio_map->ReadingCount()) : 0;
  if (readings > q.max_radio_map_readings)
    return QuotaExceeded(u.tenant(), "max_radio_map_readings", q.max_radio_map_readings,
                         "the radio map has " + std::to_string(readings) + " readings");
  return Status::Ok();
}

Status Catalog::CheckDeviceQuota(const TenantUsage& u, const DeviceSpec& spec) {
  const TenantQuota q = u.quota();
  if (UsesParticles(spec.config.filter.kind) && spec.config.filter.particles > q.max_particles)
    return QuotaExceeded(u.tenant(), "max_particles", q.max_particles,
                         "filter.particles = " + std::to_string(spec.config.filter.particles));
  return Status::Ok();
}

StatusOr<TenantInfo> Catalog::GetTenant(const std::string& id) const {
  std::lock_guard<std::mutex> l(mu_);
  auto it = tenants_.find(id);
  if (it == tenants_.end()) return Status::NotFound("tenant '" + TenantResource(id) + "' not found");
  return it->second.info;
}

std::vector<TenantInfo> Catalog::ListTenants() const {
  std::lock_guard<std::mutex> l(mu_);
  std::vector<TenantInfo> out;
  for (const auto& [id, t] : tenants_) out.push_back(t.info);
  return out;
}

void Catalog::RemoveSite(Site* site) {
  std::vector<std::shared_ptr<Device>> devices;
  {
    std::lock_guard<std::mutex> sl(site->mu_);
    site->deleted_ = true;
    for (auto& [id, d] : site->devices_) devices.push_back(d);
    site->devices_.clear();
  }
  for (auto& d : devices) d->deleted.store(true);
  if (webhooks_ != nullptr) webhooks_->RemoveSite(site->name);
  hub_->CloseSite(site->name, Status::NotFound("site '" + site->name + "' was deleted"));
}

namespace {
std::vector<std::shared_ptr<Device>> DevicesOfSites(const std::vector<std::shared_ptr<Site>>& sites) {
  std::vector<std::shared_ptr<Device>> out;
  for (const auto& s : sites)
    for (auto& d : s->Devices()) out.push_back(d);
  return out;
}
}  // namespace

Status Catalog::DeleteTenant(const std::string& id) {
  std::lock_guard<std::mutex> w(write_mu_);
  std::vector<std::shared_ptr<Site>> sites;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = tenants_.find(id);
    if (it == tenants_.end()) return Status::NotFound("tenant '" + TenantResource(id) + "' not found");
    for (auto& [sid, site] : it->second.sites) sites.push_back(site);
  }
  // Every site's write lock: no device is created or changed in them meanwhile.
  std::vector<std::unique_lock<std::mutex>> site_locks;
  for (auto& s : sites) site_locks.emplace_back(s->write_mu_);
  const std::vector<ApiKeyInfo> keys = keys_->List(id);
  LOCD_RETURN_IF_ERROR(engine_->RemoveDevices(DevicesOfSites(sites), [&](uint64_t, WriteSet* w) {
    w->Delete(WriteSet::kCatalog, TenantKey(id));
    for (const auto& s : sites) DeleteSiteKeys(id, s->id, w);
    for (const auto& k : keys) w->Delete(WriteSet::kCatalog, KeyKey(keys_->HashOf(k.tenant, k.id)));
  }));
  for (auto& s : sites) RemoveSite(s.get());
  {
    std::lock_guard<std::mutex> l(mu_);
    tenants_.erase(id);
  }
  keys_->DeleteTenant(id);
  return Status::Ok();
}

StatusOr<SiteInfo> Catalog::CreateSite(const std::string& tenant, const std::string& id,
                                       const std::string& display_name, const SiteMapSpec* spec) {
  LOCD_RETURN_IF_ERROR(ValidateId(id, "site_id"));
  LOCD_ASSIGN_OR_RETURN(auto usage, Usage(tenant));
  if (spec != nullptr) LOCD_RETURN_IF_ERROR(CheckMapQuota(*usage, *spec));
  MapInfo map{EmptyMap(), 0, WallNowNs()};
  if (spec != nullptr) {
    auto m = SiteMap::Create(*spec);
    if (!m.ok()) return m.status().WithPrefix("map");
    map = MapInfo{m.value(), 1, WallNowNs()};
  }
  std::lock_guard<std::mutex> w(write_mu_);
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = tenants_.find(tenant);
    if (it == tenants_.end()) return Status::NotFound("tenant '" + TenantResource(tenant) + "' not found");
    if (it->second.sites.count(id))
      return Status::AlreadyExists("site '" + SiteResource(tenant, id) + "' already exists");
    const int64_t max_sites = usage->quota().max_sites;
    if (static_cast<int64_t>(it->second.sites.size()) >= max_sites)
      return QuotaExceeded(tenant, "max_sites", max_sites);
  }
  auto site = std::make_shared<Site>(tenant, id, display_name, WallNowNs(), map, usage);
  LOCD_RETURN_IF_ERROR(engine_->WriteCatalog([&](uint64_t, WriteSet* w) {
    PutSite(*site, display_name, map, w);
    PutMap(tenant, id, map, w);
  }));
  std::lock_guard<std::mutex> l(mu_);
  tenants_.at(tenant).sites.emplace(id, site);  // the tenant cannot go while write_mu_ is held
  return site->info();
}

StatusOr<std::shared_ptr<Site>> Catalog::FindSite(const std::string& tenant, const std::string& id) const {
  std::lock_guard<std::mutex> l(mu_);
  auto it = tenants_.find(tenant);
  if (it == tenants_.end()) return Status::NotFound("tenant '" + TenantResource(tenant) + "' not found");
  auto s = it->second.sites.find(id);
  if (s == it->second.sites.end()) return Status::NotFound("site '" + SiteResource(tenant, id) + "' not found");
  return s->second;
}

StatusOr<std::vector<SiteInfo>> Catalog::ListSites(const std::string& tenant) const {
  std::vector<std::shared_ptr<Site>> sites;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = tenants_.find(tenant);
    if (it == tenants_.end()) return Status::NotFound("tenant '" + TenantResource(tenant) + "' not found");
    for (const auto& [id, s] : it->second.sites) sites.push_back(s);
  }
  std::vector<SiteInfo> out;
  for (const auto& s : sites) out.push_back(s->info());
  return out;
}

Status Catalog::DeleteSite(const std::string& tenant, const std::string& id) {
  std::lock_guard<std::mutex> w(write_mu_);
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, id));
  std::lock_guard<std::mutex> sw(site->write_mu_);
  LOCD_RETURN_IF_ERROR(engine_->RemoveDevices(DevicesOfSites({site}), [&](uint64_t, WriteSet* w) {
    DeleteSiteKeys(tenant, id, w);
  }));
  RemoveSite(site.get());
  std::lock_guard<std::mutex> l(mu_);
  tenants_.at(tenant).sites.erase(id);
  return Status::Ok();
}

StatusOr<std::unique_ptr<Estimator>> Catalog::Build(const std::string& device_id, const DeviceConfig& cfg,
                                                    std::shared_ptr<const SiteMap> map) const {
  auto est = factory_(cfg, std::move(map));
  if (!est.ok()) {
    Status st = est.status();
    return Status(st.code(), "device '" + device_id + "' (filter '" + cfg.filter.kind + "'): " + st.message());
  }
  return est;
}

StatusOr<MapInfo> Catalog::ReplaceMap(const std::string& tenant, const std::string& site_id, SiteMapSpec spec,
                                      bool validate_only) {
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  LOCD_RETURN_IF_ERROR(CheckMapQuota(*site->usage, spec));
  auto m = SiteMap::Create(std::move(spec));
  if (!m.ok()) return m.status().WithPrefix("map");
  std::shared_ptr<const SiteMap> map = m.value();
  std::lock_guard<std::mutex> w(site->write_mu_);
  std::vector<std::shared_ptr<Device>> devices;
  MapInfo current;
  std::string display_name;
  {
    std::lock_guard<std::mutex> l(site->mu_);
    if (site->deleted_) return Status::NotFound("site '" + site->name + "' not found");
    for (const auto& [id, d] : site->devices_) devices.push_back(d);
    current = site->map_;
    display_name = site->display_name_;
  }
  std::vector<Engine::Rebind> rebuilt;
  for (const auto& d : devices) {
    DeviceSpec spec = d->spec();
    auto est = Build(d->id, spec.config, map);
    if (!est.ok()) {
      const Status st = est.status();
      return Status::FailedPrecondition("map: not usable by " + st.message());
    }
    rebuilt.push_back({d, std::move(spec), std::move(est).value()});
  }
  if (validate_only) return MapInfo{map, current.revision, current.update_ns};
  const MapInfo next{map, current.revision + 1, WallNowNs()};
  LOCD_RETURN_IF_ERROR(engine_->RebindDevices(std::move(rebuilt), map, next.revision, /*keep_pose=*/true,
                                              [&](uint64_t, WriteSet* w) {
                                                PutSite(*site, display_name, next, w);
                                                PutMap(tenant, site_id, next, w);
                                              }));
  std::lock_guard<std::mutex> l(site->mu_);
  site->map_ = next;
  return next;
}

StatusOr<MapInfo> Catalog::UpdateAccessPoints(const std::string& tenant, const std::string& site_id,
                                              const std::vector<AccessPoint>& calibrated) {
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  SiteMapSpec spec = site->map().map->spec();
  for (const auto& c : calibrated)
    for (auto& ap : spec.access_points)
      if (ap.id == c.id) {
        ap.a_dbm = c.a_dbm;
        ap.n = c.n;
        ap.r_db2 = c.r_db2;
      }
  return ReplaceMap(tenant, site_id, std::move(spec), false);
}

Status Catalog::NormalizeSpec(DeviceSpec* spec) const {
  if (spec->config.filter.kind.empty()) spec->config.filter.kind = DefaultFilterKind(spec->kind);
  return ValidateServerDeviceConfig(spec->config);
}

StatusOr<DeviceInfo> Catalog::CreateDevice(const std::string& tenant, const std::string& site_id,
                                           const std::string& id, DeviceSpec spec) {
  LOCD_RETURN_IF_ERROR(ValidateId(id, "device_id"));
  LOCD_RETURN_IF_ERROR(NormalizeSpec(&spec).WithPrefix("device"));
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  LOCD_RETURN_IF_ERROR(CheckDeviceQuota(*site->usage, spec));
  std::lock_guard<std::mutex> w(site->write_mu_);
  // A place under max_devices until the device is counted (Publish below), or given back.
  LOCD_ASSIGN_OR_RETURN(auto place, site->usage->Reserve("max_devices", site->usage->quota().max_devices,
                                                         [&] { return CountDevices(tenant); }));
  MapInfo map;
  {
    std::lock_guard<std::mutex> l(site->mu_);
    if (site->deleted_) return Status::NotFound("site '" + site->name + "' not found");
    if (site->devices_.count(id))
      return Status::AlreadyExists("device '" + DeviceResource(tenant, site_id, id) + "' already exists");
    map = site->map_;
  }
  LOCD_ASSIGN_OR_RETURN(auto est, Build(id, spec.config, map.map));
  const std::string name = DeviceResource(tenant, site_id, id);
  const int64_t now = WallNowNs();
  auto dev = std::make_shared<Device>(tenant, site_id, id, engine_->ShardFor(name), spec, now);
  dev->usage = site->usage;
  // Install before publishing the device, so its first events queue behind the install.
  LOCD_RETURN_IF_ERROR(engine_->InstallDevice(dev, spec, std::move(est), map.map, map.revision,
                                              [&](uint64_t lsn, WriteSet* w) {
                                                dev->install_lsn.store(lsn);
                                                PutDevice(*dev, spec, now, lsn, w);
                                              }));
  place.Publish([&] {
    std::lock_guard<std::mutex> l(site->mu_);
    site->devices_.emplace(id, dev);
  });
  return DeviceInfo{dev, spec, now};
}

StatusOr<std::shared_ptr<Device>> Catalog::FindDevice(const std::string& tenant, const std::string& site_id,
                                                      const std::string& id) const {
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  auto d = site->FindDevice(id);
  if (!d) return Status::NotFound("device '" + DeviceResource(tenant, site_id, id) + "' not found");
  return d;
}

StatusOr<DeviceInfo> Catalog::UpdateDevice(const std::string& tenant, const std::string& site_id,
                                           const std::string& id, DeviceSpec spec) {
  LOCD_RETURN_IF_ERROR(NormalizeSpec(&spec).WithPrefix("device"));
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  LOCD_RETURN_IF_ERROR(CheckDeviceQuota(*site->usage, spec));
  std::lock_guard<std::mutex> w(site->write_mu_);
  std::shared_ptr<Device> dev;
  MapInfo map;
  {
    std::lock_guard<std::mutex> l(site->mu_);
    auto it = site->devices_.find(id);
    if (it == site->devices_.end())
      return Status::NotFound("device '" + DeviceResource(tenant, site_id, id) + "' not found");
    dev = it->second;
    map = site->map_;
  }
  const DeviceSpec old = dev->spec();
  const int64_t now = WallNowNs();
  auto write = [&](uint64_t, WriteSet* w) { PutDevice(*dev, spec, now, dev->install_lsn.load(), w); };
  if (!SameConfig(old, spec)) {
    LOCD_ASSIGN_OR_RETURN(auto est, Build(id, spec.config, map.map));
    std::vector<Engine::Rebind> one;
    one.push_back({dev, spec, std::move(est)});
    LOCD_RETURN_IF_ERROR(engine_->RebindDevices(std::move(one), map.map, map.revision, /*keep_pose=*/false, write));
  } else {
    LOCD_RETURN_IF_ERROR(engine_->WriteCatalog(write));
  }
  dev->SetSpec(spec, now);
  return DeviceInfo{dev, spec, now};
}

Status Catalog::DeleteDevice(const std::string& tenant, const std::string& site_id, const std::string& id) {
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  std::lock_guard<std::mutex> w(site->write_mu_);
  std::shared_ptr<Device> dev = site->FindDevice(id);
  if (dev == nullptr) return Status::NotFound("device '" + DeviceResource(tenant, site_id, id) + "' not found");
  LOCD_RETURN_IF_ERROR(engine_->RemoveDevices({dev}, [&](uint64_t, WriteSet* w) {
    w->Delete(WriteSet::kCatalog, DeviceKey(tenant, site_id, id));
    w->Delete(WriteSet::kSnapshot, dev->name);
    Store::AddDeleteHistory(dev->name, w);
  }));
  {
    std::lock_guard<std::mutex> l(site->mu_);
    site->devices_.erase(id);
  }
  dev->deleted.store(true);
  return Status::Ok();
}

// ---- webhooks ----------------------------------------------------------------------------------

StatusOr<WebhookSpec> Catalog::CreateWebhook(WebhookSpec spec) {
  if (webhooks_ == nullptr) return Status::FailedPrecondition("webhooks: not available in this server");
  LOCD_RETURN_IF_ERROR(webhooks_->Validate(&spec));
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(spec.tenant, spec.site));
  std::lock_guard<std::mutex> w(site->write_mu_);  // DeleteSite waits: no webhook of a deleted site
  {
    std::lock_guard<std::mutex> l(site->mu_);
    if (site->deleted_) return Status::NotFound("site '" + site->name + "' not found");
  }
  if (webhooks_->Get(spec.name(), nullptr, nullptr))
    return Status::AlreadyExists("webhook '" + spec.name() + "' already exists");
  // A place under max_webhooks until Add() counts the webhook, or given back.
  LOCD_ASSIGN_OR_RETURN(auto place, site->usage->Reserve("max_webhooks", site->usage->quota().max_webhooks,
                                                         [&] { return webhooks_->CountTenant(spec.tenant); }));
  spec.create_ns = WallNowNs();
  LOCD_RETURN_IF_ERROR(engine_->WriteCatalog([&](uint64_t, WriteSet* w) { PutWebhook(spec, w); }));
  place.Publish([&] { webhooks_->Add(spec, site->usage); });
  return spec;
}

StatusOr<WebhookSpec> Catalog::GetWebhook(const std::string& tenant, const std::string& site_id,
                                          const std::string& id, WebhookStats* stats) const {
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  const std::string name = site->name + "/webhooks/" + id;
  WebhookSpec spec;
  if (webhooks_ == nullptr || !webhooks_->Get(name, &spec, stats))
    return Status::NotFound("webhook '" + name + "' not found");
  return spec;
}

StatusOr<std::vector<WebhookSpec>> Catalog::ListWebhooks(const std::string& tenant, const std::string& site_id,
                                                         std::vector<WebhookStats>* stats) const {
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  std::vector<WebhookSpec> out;
  if (webhooks_ == nullptr) return out;
  for (const auto& id : webhooks_->List(site->name)) {
    WebhookSpec spec;
    WebhookStats st;
    if (!webhooks_->Get(site->name + "/webhooks/" + id, &spec, &st)) continue;  // deleted meanwhile
    out.push_back(std::move(spec));
    if (stats != nullptr) stats->push_back(std::move(st));
  }
  return out;
}

Status Catalog::DeleteWebhook(const std::string& tenant, const std::string& site_id, const std::string& id) {
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  std::lock_guard<std::mutex> w(site->write_mu_);
  const std::string name = site->name + "/webhooks/" + id;
  if (webhooks_ == nullptr || !webhooks_->Get(name, nullptr, nullptr))
    return Status::NotFound("webhook '" + name + "' not found");
  LOCD_RETURN_IF_ERROR(engine_->WriteCatalog(
      [&](uint64_t, WriteSet* w) { w->Delete(WriteSet::kCatalog, WebhookKey(tenant, site_id, id)); }));
  webhooks_->Remove(name);
  return Status::Ok();
}

Status Catalog::RestoreWebhook(const WebhookSpec& spec) {
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(spec.tenant, spec.site));
  if (webhooks_ != nullptr) webhooks_->Add(spec, site->usage);
  return Status::Ok();
}

void Catalog::RestoreTenant(const TenantInfo& t) {
  std::lock_guard<std::mutex> l(mu_);
  Tenant& r = tenants_[t.id];
  r.info = t;
  r.usage = std::make_shared<TenantUsage>(t.id, t.quota);
}

Status Catalog::RestoreSite(const std::string& tenant, const std::string& id, const std::string& display_name,
                            int64_t create_ns, MapInfo map) {
  std::lock_guard<std::mutex> l(mu_);
  auto it = tenants_.find(tenant);
  if (it == tenants_.end()) return Status::Internal("site '" + SiteResource(tenant, id) + "' of an unknown tenant");
  if (!map.map) map.map = EmptyMap();
  it->second.sites[id] = std::make_shared<Site>(tenant, id, display_name, create_ns, std::move(map), it->second.usage);
  return Status::Ok();
}

StatusOr<std::shared_ptr<Device>> Catalog::RestoreDevice(const std::string& tenant, const std::string& site_id,
                                                         const std::string& id, DeviceSpec spec, int64_t create_ns,
                                                         int64_t update_ns, uint64_t install_lsn) {
  LOCD_ASSIGN_OR_RETURN(auto site, FindSite(tenant, site_id));
  const std::string name = DeviceResource(tenant, site_id, id);
  auto dev = std::make_shared<Device>(tenant, site_id, id, engine_->ShardFor(name), spec, create_ns);
  dev->SetSpec(std::move(spec), update_ns);
  dev->install_lsn.store(install_lsn);
  dev->usage = site->usage;
  std::lock_guard<std::mutex> l(site->mu_);
  site->devices_[id] = dev;
  return dev;
}

}  // namespace locd::server
