#include "server/recovery.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <map>
#include <unordered_map>
#include <unordered_set>

#include "locd/store/v1/store.pb.h"
#include "proto/convert/convert.h"
#include "server/auth.h"
#include "server/catalog.h"
#include "server/engine.h"
#include "server/names.h"
#include "server/store.h"
#include "server/webhooks.h"

namespace locd::server {
namespace {

template <typename M>
Status ParseRecord(std::string_view key, std::string_view value, const char* what, M* out) {
  if (!out->ParseFromArray(value.data(), static_cast<int>(value.size())))
    return Status::Internal(std::string(what) + " '" + std::string(key) + "' cannot be parsed (corrupt)");
  return Status::Ok();
}

template <typename M>
Status CheckVersion(const M& r, std::string_view key, const char* what) {
  if (r.format_version() != Store::kFormatVersion)
    return Status::Internal(std::string(what) + " '" + std::string(key) + "' has format version " +
                            std::to_string(r.format_version()) + "; this locd reads version " +
                            std::to_string(Store::kFormatVersion));
  return Status::Ok();
}

struct RecDevice {
  std::shared_ptr<Device> device;
  uint64_t install_lsn = 0;
  uint64_t start_lsn = 0;  // records <= start_lsn are already in the device's state
  bool installed = false;  // has a pipeline (restored, or its Install replayed)
};

// Maps by (site name, revision), built once.
class MapCache {
 public:
  explicit MapCache(const Store& store) : store_(store) {}
  StatusOr<std::shared_ptr<const SiteMap>> Get(const std::string& tenant, const std::string& site, int64_t rev) {
    const std::string key = Catalog::MapKey(tenant, site, rev);
    auto it = cache_.find(key);
    if (it != cache_.end()) return it->second;
    std::shared_ptr<const SiteMap> map;
    if (rev == 0) {
      auto m = SiteMap::Create(SiteMapSpec{});
      if (!m.ok()) return m.status();
      map = m.value();
    } else {
      auto v = store_.Get(WriteSet::kCatalog, key);
      if (!v.ok()) return Status::Internal("catalog: map '" + key + "' is missing: " + v.status().message());
      store::v1::MapRecord r;
      LOCD_RETURN_IF_ERROR(ParseRecord(key, *v, "catalog map", &r));
      LOCD_RETURN_IF_ERROR(CheckVersion(r, key, "catalog map"));
      auto spec = convert::SiteMapFromProto(r.map());
      if (!spec.ok()) return Status::Internal("catalog map '" + key + "': " + spec.status().message());
      auto m = SiteMap::Create(std::move(spec).value());
      if (!m.ok()) return Status::Internal("catalog map '" + key + "': " + m.status().message());
      map = m.value();
    }
    cache_[key] = map;
    return map;
  }

 private:
  const Store& store_;
  std::unordered_map<std::string, std::shared_ptr<const SiteMap>> cache_;
};

}  // namespace

Status Recover(Store& store, Catalog& catalog, KeyStore& keys, Engine& engine, size_t history_capacity,
               RecoveryReport* report) {
  const auto t0 = std::chrono::steady_clock::now();
  MapCache maps(store);
  report->history_capacity = history_capacity;
  report->store_warnings = store.recovery_warnings();

  // 1. Catalog: tenants, keys, sites, devices (key order: d/ < k/ < m/ < s/ < t/).
  std::vector<std::pair<std::string, std::string>> tenants, sites, devices, keyrecs, webhooks;
  LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kCatalog, "", "", [&](std::string_view k, std::string_view v) {
    auto& dst = k.substr(0, 2) == "t/" ? tenants : k.substr(0, 2) == "s/" ? sites : k.substr(0, 2) == "d/" ? devices
                                                 : k.substr(0, 2) == "k/" ? keyrecs
                                                 : k.substr(0, 2) == "w/" ? webhooks : tenants;
    if (k.substr(0, 2) == "m/") return true;
    dst.emplace_back(std::string(k), std::string(v));
    return true;
  }));
  for (const auto& [k, v] : tenants) {
    store::v1::TenantRecord r;
    LOCD_RETURN_IF_ERROR(ParseRecord(k, v, "catalog tenant", &r));
    LOCD_RETURN_IF_ERROR(CheckVersion(r, k, "catalog tenant"));
    TenantInfo t{r.id(), r.display_name(), r.create_ns(), {}};
    if (r.has_quota()) {
      Status q = MergeQuota(r.quota(), &t.quota);
      if (!q.ok()) return Status::Internal("catalog tenant '" + std::string(k) + "': " + q.message());
    }
    catalog.RestoreTenant(t);
    ++report->tenants;
  }
  for (const auto& [k, v] : keyrecs) {
    store::v1::KeyRecord r;
    LOCD_RETURN_IF_ERROR(ParseRecord(k, v, "catalog key", &r));
    LOCD_RETURN_IF_ERROR(CheckVersion(r, k, "catalog key"));
    if (r.role() < 0 || r.role() > static_cast<int>(Role::kRead))
      return Status::Internal("catalog key '" + k + "': role out of range");
    ApiKeyInfo info{r.tenant(), r.id(), r.display_name(), static_cast<Role>(r.role()), r.create_ns()};
    keys.Restore(info, r.hash());
    ++report->keys;
  }
  for (const auto& [k, v] : sites) {
    store::v1::SiteRecord r;
    LOCD_RETURN_IF_ERROR(ParseRecord(k, v, "catalog site", &r));
    LOCD_RETURN_IF_ERROR(CheckVersion(r, k, "catalog site"));
    LOCD_ASSIGN_OR_RETURN(auto map, maps.Get(r.tenant(), r.id(), r.map_revision()));
    LOCD_RETURN_IF_ERROR(
        catalog.RestoreSite(r.tenant(), r.id(), r.display_name(), r.create_ns(),
                            MapInfo{map, r.map_revision(), r.map_update_ns()}));
    ++report->sites;
  }
  // Webhooks, before the log replay: the zone events it re-produces are delivered again.
  for (const auto& [k, v] : webhooks) {
    store::v1::WebhookRecord r;
    LOCD_RETURN_IF_ERROR(ParseRecord(k, v, "catalog webhook", &r));
    LOCD_RETURN_IF_ERROR(CheckVersion(r, k, "catalog webhook"));
    auto spec = WebhookSpecFromProto(r.spec());
    if (!spec.ok()) return Status::Internal("catalog webhook '" + k + "': " + spec.status().message());
    spec->tenant = r.tenant();
    spec->site = r.site();
    spec->id = r.id();
    spec->create_ns = r.create_ns();
    LOCD_RETURN_IF_ERROR(catalog.RestoreWebhook(*spec).WithPrefix("catalog webhook '" + k + "'"));
    ++report->webhooks;
  }
  std::unordered_map<std::string, RecDevice> by_name;
  for (const auto& [k, v] : devices) {
    store::v1::DeviceRecord r;
    LOCD_RETURN_IF_ERROR(ParseRecord(k, v, "catalog device", &r));
    LOCD_RETURN_IF_ERROR(CheckVersion(r, k, "catalog device"));
    auto spec = convert::DeviceSpecFromProto(r.spec());
    if (!spec.ok()) return Status::Internal("catalog device '" + k + "': " + spec.status().message());
    auto dev = catalog.RestoreDevice(r.tenant(), r.site(), r.id(), std::move(spec).value(), r.create_ns(),
                                     r.update_ns(), r.install_lsn());
    if (!dev.ok()) return Status::Internal("catalog device '" + k + "': " + dev.status().message());
    RecDevice rd;
    rd.device = *dev;
    rd.install_lsn = r.install_lsn();
    rd.start_lsn = r.install_lsn() - 1;
    by_name[(*dev)->name] = rd;
    ++report->devices;
  }

  const auto t_catalog = std::chrono::steady_clock::now();
  // 2. Snapshots. Each is parsed here and loaded on its shard while the next one is parsed.
  std::vector<std::string> stale;
  std::vector<std::future<Status>> loads;
  Status snap_status;
  LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kSnapshot, "", "", [&](std::string_view k, std::string_view v) {
    auto s = std::make_shared<store::v1::DeviceSnapshot>();
    snap_status = ParseRecord(k, v, "snapshot", s.get());
    if (snap_status.ok()) snap_status = CheckVersion(*s, k, "snapshot");
    if (!snap_status.ok()) return false;
    auto it = by_name.find(std::string(k));
    if (it == by_name.end() || it->second.install_lsn != s->install_lsn()) {
      stale.emplace_back(k);  // a deleted device, or its predecessor of the same name
      return true;
    }
    RecDevice& rd = it->second;
    auto spec = convert::DeviceSpecFromProto(s->spec());
    if (!spec.ok()) {
      snap_status = Status::Internal("snapshot '" + std::string(k) + "': " + spec.status().message());
      return false;
    }
    auto map = maps.Get(rd.device->tenant, rd.device->site, s->map_revision());
    if (!map.ok()) {
      snap_status = map.status();
      return false;
    }
    auto est = catalog.factory()(spec->config, *map);
    if (!est.ok()) {
      snap_status = Status::Internal("snapshot '" + std::string(k) + "': " + est.status().message());
      return false;
    }
    rd.device->set_history_ready(false);
    loads.push_back(engine.RestoreDevice(rd.device, *std::move(spec), std::move(est).value(), *map, s));
    rd.start_lsn = s->lsn();
    rd.installed = true;
    ++report->snapshots;
    const uint64_t cap = history_capacity;
    const uint64_t begin = std::max<uint64_t>(s->history_begin(), s->history_end() > cap ? s->history_end() - cap : 0);
    report->history.push_back({rd.device, begin, s->history_end()});
    return true;
  }));
  const auto t_scanned = std::chrono::steady_clock::now();
  for (auto& f : loads) {
    Status st = f.get();
    if (snap_status.ok() && !st.ok()) snap_status = st;
  }
  LOCD_RETURN_IF_ERROR(snap_status);
  const auto t_restored = std::chrono::steady_clock::now();
  auto secs = [](auto a, auto b) { return std::chrono::duration<double>(b - a).count(); };
  spdlog::debug("recovery: catalog {:.3f} s, snapshots scanned, parsed and estimators built {:.3f} s, "
                "shards done restoring {:.3f} s later",
                secs(t0, t_catalog), secs(t_catalog, t_scanned), secs(t_scanned, t_restored));
  if (!stale.empty()) {
    WriteSet w;
    for (const auto& k : stale) {
      w.Delete(WriteSet::kSnapshot, k);
      // A deleted device: its history rows too (a snapshot round may have raced the delete).
      if (by_name.count(k) == 0) Store::AddDeleteHistory(k, &w);
    }
    LOCD_RETURN_IF_ERROR(store.Write(w, false));
  }

  // 3. The log tail.
  uint64_t from = UINT64_MAX;
  for (const auto& [n, rd] : by_name) from = std::min(from, rd.start_lsn + 1);
  LOCD_ASSIGN_OR_RETURN(report->last_lsn, store.LastLsn());
  if (from == UINT64_MAX) from = report->last_lsn + 1;
  auto find = [&](const std::string& name, uint64_t lsn) -> RecDevice* {
    auto it = by_name.find(name);
    if (it == by_name.end() || lsn <= it->second.start_lsn) return nullptr;
    return &it->second;
  };
  // Events that kept a worker busy beyond the stall budget before the restart (the watchdog's
  // marks): that device's part of the record is skipped and the device quarantined, so a
  // poison event does not stall recovery again.
  std::unordered_map<std::string, std::unordered_set<uint64_t>> stuck;
  LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kMeta, Store::kStuckPrefix, "", [&](std::string_view k, std::string_view) {
    const std::string_view rest = k.substr(Store::kStuckPrefix.size());
    const size_t nul = rest.find('\0');
    if (nul == std::string_view::npos || rest.size() - nul - 1 != 8) return true;  // not ours
    stuck[std::string(rest.substr(0, nul))].insert(Store::LsnFromKey(rest.substr(nul + 1)));
    return true;
  }));
  auto is_stuck = [&](const std::string& name, uint64_t lsn) {
    auto it = stuck.find(name);
    return it != stuck.end() && it->second.count(lsn) > 0;
  };
  auto quarantine = [&](RecDevice* rd, uint64_t lsn) {
    spdlog::warn("recovery: skipped log record {} for device '{}': it kept a worker busy beyond --stall-budget-ms "
                 "before the restart; the device is quarantined",
                 lsn, rd->device->name);
    ++report->stuck_skipped;
    engine.DispatchQuarantine(lsn, rd->device,
                              "its event in log record " + std::to_string(lsn) +
                                  " kept a worker busy beyond --stall-budget-ms before a restart and was skipped");
  };
  Status log_status;
  LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kLog, "", Store::LsnKey(from), [&](std::string_view k, std::string_view v) {
    const uint64_t lsn = Store::LsnFromKey(k);
    store::v1::LogRecord rec;
    if (!rec.ParseFromArray(v.data(), static_cast<int>(v.size()))) {
      log_status = Status::Internal("log record " + std::to_string(lsn) + " cannot be parsed (corrupt)");
      return false;
    }
    ++report->records_replayed;
    const int64_t now = rec.server_ns();
    if (rec.has_batch()) {
      const auto& b = rec.batch();
      auto raw = std::make_shared<RawBatch>();
      raw->server_ns = now;
      raw->flush = b.flush();
      std::unordered_map<std::string, int64_t> idx;
      std::vector<RecDevice*> poisoned;
      auto add = [&](const std::string& id) -> int64_t {
        auto it = idx.find(id);
        if (it != idx.end()) return it->second;
        RecDevice* rd = find(b.site() + "/devices/" + id, lsn);
        if (rd == nullptr || !rd->installed) return -1;
        if (is_stuck(rd->device->name, lsn)) {
          poisoned.push_back(rd);
          return idx[id] = -1;
        }
        idx[id] = static_cast<int64_t>(raw->devices.size());
        raw->devices.push_back(rd->device);
        return idx[id];
      };
      for (const auto& id : b.devices()) add(id);
      for (const auto& pe : b.events()) {
        const int64_t d = add(pe.device());
        if (d < 0) continue;
        int64_t t_ns = 0;
        auto ev = convert::EventFromProto(pe, &t_ns);
        if (!ev.ok()) {
          log_status = Status::Internal("log record " + std::to_string(lsn) + ": " + ev.status().message());
          return false;
        }
        raw->events.push_back({static_cast<uint32_t>(d), pe.seq(), t_ns, std::move(ev).value()});
        ++report->events_replayed;
      }
      if (!raw->devices.empty()) engine.DispatchRawBatch(lsn, std::move(raw));
      for (RecDevice* rd : poisoned) quarantine(rd, lsn);
      return true;
    }
    if (rec.has_flush_all()) {
      // Only the listed devices if it lists some (a tenant import's copy of a shutdown flush).
      std::shared_ptr<const std::unordered_set<std::string>> only;
      if (rec.flush_all().devices_size() > 0)
        only = std::make_shared<const std::unordered_set<std::string>>(rec.flush_all().devices().begin(),
                                                                         rec.flush_all().devices().end());
      for (const auto& [name, lsns] : stuck) {
        RecDevice* rd = lsns.count(lsn) ? find(name, lsn) : nullptr;
        if (rd != nullptr && rd->installed) quarantine(rd, lsn);
      }
      // Runs later on the shards: `lsn` by value (this callback's local is gone by then).
      engine.DispatchFlushAll(lsn, now, [&find, &is_stuck, only, lsn](const Device* d) {
        if (only && only->count(d->name) == 0) return false;
        if (is_stuck(d->name, lsn)) return false;
        RecDevice* rd = find(d->name, lsn);
        return rd != nullptr;
      });
      return true;
    }
    for (const auto& c : rec.commands()) {
      RecDevice* rd = find(c.device(), lsn);
      if (rd == nullptr) continue;
      if (c.command_case() != store::v1::DeviceCommand::kInstall && is_stuck(c.device(), lsn)) {
        if (rd->installed) quarantine(rd, lsn);
        continue;
      }
      const auto& dev = rd->device;
      auto build = [&](const v1::Device& spec_proto, int64_t rev, DeviceSpec* spec, std::shared_ptr<const SiteMap>* map,
                       std::shared_ptr<std::unique_ptr<Estimator>>* est) -> Status {
        auto s = convert::DeviceSpecFromProto(spec_proto);
        if (!s.ok()) return Status::Internal("log record " + std::to_string(lsn) + ": " + s.status().message());
        *spec = std::move(s).value();
        LOCD_ASSIGN_OR_RETURN(*map, maps.Get(dev->tenant, dev->site, rev));
        auto e = catalog.factory()(spec->config, *map);
        if (!e.ok()) return Status::Internal("log record " + std::to_string(lsn) + ": " + e.status().message());
        *est = std::make_shared<std::unique_ptr<Estimator>>(std::move(e).value());
        return Status::Ok();
      };
      DeviceSpec spec;
      std::shared_ptr<const SiteMap> map;
      std::shared_ptr<std::unique_ptr<Estimator>> est;
      switch (c.command_case()) {
        case store::v1::DeviceCommand::kInstall:
          if (lsn != rd->install_lsn) break;  // a predecessor of the same name
          log_status = build(c.install().spec(), c.install().map_revision(), &spec, &map, &est);
          if (!log_status.ok()) return false;
          engine.DispatchInstall(lsn, now, dev, spec, est, map, c.install().map_revision());
          rd->installed = true;
          break;
        case store::v1::DeviceCommand::kRebind:
          if (!rd->installed) break;
          log_status = build(c.rebind().spec(), c.rebind().map_revision(), &spec, &map, &est);
          if (!log_status.ok()) return false;
          engine.DispatchRebind(lsn, now, dev, spec, est, map, c.rebind().map_revision(), c.rebind().keep_pose());
          break;
        case store::v1::DeviceCommand::kRemove:
          engine.DispatchRemove(lsn, dev);
          rd->installed = false;
          break;
        case store::v1::DeviceCommand::kSetPose: {
          if (!rd->installed) break;
          const auto& sp = c.set_pose();
          if (sp.pose_size() != 3 || sp.cov_size() != 9) {
            log_status = Status::Internal("log record " + std::to_string(lsn) + ": set_pose has the wrong size");
            return false;
          }
          Vec3 pose(sp.pose(0), sp.pose(1), sp.pose(2));
          Mat3 cov;
          for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) cov(i, j) = sp.cov(i * 3 + j);
          std::optional<int64_t> t;
          if (sp.has_time()) t = sp.t_ns();
          engine.DispatchSetPose(lsn, now, dev, t, pose, cov, nullptr);
          break;
        }
        case store::v1::DeviceCommand::kReset: {
          const auto& r = c.reset();
          if (rd->installed)
            engine.DispatchReset(lsn, now, dev, ResetOptions{r.reset_sequence(), r.keep_pose(), r.pose_t_ns()}, nullptr);
          break;
        }
        case store::v1::DeviceCommand::kFlush:
          if (rd->installed) engine.DispatchFlush(lsn, now, dev);
          break;
        default:
          log_status = Status::Internal("log record " + std::to_string(lsn) + ": unknown command");
          return false;
      }
    }
    return true;
  }));
  LOCD_RETURN_IF_ERROR(log_status);
  engine.BarrierAll();
  for (const auto& [n, rd] : by_name)
    if (!rd.installed)
      return Status::Internal("device '" + n + "' is in the catalog but neither its snapshot nor its install record (LSN " +
                              std::to_string(rd.install_lsn) + ") is in the store");
  report->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  engine.MarkRecovered();
  return Status::Ok();
}

Status LoadHistory(const Store& store, const RecoveryReport& report) {
  for (const auto& p : report.history) {
    std::vector<HistoryEntry> entries;
    const std::string prefix = Store::HistoryPrefix(p.device->name);
    std::shared_ptr<const std::string> reason;
    Status st = store.Scan(WriteSet::kHistory, prefix, prefix + Store::LsnKey(p.begin),
                           [&](std::string_view k, std::string_view v) {
                             if (Store::LsnFromKey(k.substr(prefix.size())) >= p.end) return false;
                             store::v1::HistoryRecord r;
                             if (!r.ParseFromArray(v.data(), static_cast<int>(v.size())) || r.pose_size() != 3 ||
                                 r.cov_size() != 6 || r.velocity_size() != 2 || r.vcov_size() != 3)
                               return true;  // a damaged entry is skipped, not fatal
                             HistoryEntry h;
                             h.t_ns = r.t_ns();
                             h.pose = Vec3(r.pose(0), r.pose(1), r.pose(2));
                             for (int i = 0; i < 6; ++i) h.cov[i] = r.cov(i);
                             h.has_velocity = r.has_velocity();
                             h.velocity = Vec2(r.velocity(0), r.velocity(1));
                             for (int i = 0; i < 3; ++i) h.vcov[i] = r.vcov(i);
                             h.seq = r.seq();
                             h.update_ns = r.update_ns();
                             h.status = static_cast<TrackStatus>(std::clamp(r.status(), 0, 2));
                             if (!reason || *reason != r.reason()) reason = std::make_shared<const std::string>(r.reason());
                             h.reason = reason;
                             entries.push_back(std::move(h));
                             return true;
                           });
    p.device->LoadHistory(std::move(entries), report.history_capacity);
    LOCD_RETURN_IF_ERROR(st);
  }
  return Status::Ok();
}

}  // namespace locd::server
