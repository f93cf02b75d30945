// A device as the server sees it: constant identity, configuration (mutable by admins), and
// the read side — the latest estimate, the bounded history and the stats that its shard's
// DevicePipeline publishes (server/device_pipeline.h). The pipeline itself belongs to the shard.
//
// Thread safety:
// - Identity fields are constant after construction.
// - Configuration, latest pose, history, stats and the published ordering state are protected
//   by mu_; the shard worker writes them once per processed batch (Apply), query and ingest
//   reactions copy them out.
// - The refusal counters are atomics counted by ingest reactions.
#pragma once

#include <atomic>
#include <cstdint>
#include <deque>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "core/filters/device_config.h"
#include "core/filters/device_spec.h"
#include "core/filters/estimator.h"
#include "server/ordering.h"
#include "server/thread_annotations.h"

namespace locd::server {

class TenantUsage;

struct PipelineOutput;

using locd::DeviceKind;
using locd::DeviceSpec;
const char* DeviceKindName(DeviceKind k);  // "vehicle", "handheld"

// Default filter kind of a device kind: "cekf_mh" for vehicles (the most accurate consistent RFID
// Kalman filter, docs/accuracy.md), "ekf_wifi" for handhelds.
const char* DefaultFilterKind(DeviceKind k);

// An immutable estimate of one device, shared between queries and watchers.
struct PoseSnapshot {
  std::string device_name;  // tenants/t/sites/s/devices/d
  std::string device_id;
  std::string site_name;  // tenants/t/sites/s
  DeviceKind kind = DeviceKind::kVehicle;
  std::string filter;
  int64_t t_ns = 0;  // event time of the last applied event (0 = none yet)
  Estimate est;
  uint64_t seq = 0;        // highest seq applied when this estimate was made
  int64_t update_ns = 0;   // server wall clock, unix ns
  std::vector<std::string> zones;  // zones containing the position (only while tracking)
};

// A device entered (enter = true) or left a zone, at device time t_ns and position (x, y).
struct ZoneEventRecord {
  std::string device_name;
  std::string device_id;
  std::string zone;
  bool enter = true;
  int64_t t_ns = 0;
  double x = 0, y = 0;
};

// One entry of the bounded history (compact: no zones, shared reason string).
struct HistoryEntry {
  int64_t t_ns = 0;
  Vec3 pose = Vec3::Zero();
  double cov[6] = {0, 0, 0, 0, 0, 0};  // upper triangle: xx xy xt yy yt tt
  Vec2 velocity = Vec2::Zero();
  double vcov[3] = {0, 0, 0};  // xx xy yy
  uint64_t seq = 0;
  int64_t update_ns = 0;
  TrackStatus status = TrackStatus::kInitializing;
  bool has_velocity = false;
  std::shared_ptr<const std::string> reason;
};
HistoryEntry MakeHistoryEntry(int64_t t_ns, const Estimate& e, uint64_t seq, int64_t update_ns,
                              std::shared_ptr<const std::string> reason);
Estimate EstimateFromHistory(const HistoryEntry& h);

// Counters of a device's event pipeline.
struct DeviceStatsSnapshot {
  uint64_t accepted_seq = 0;
  uint64_t applied_seq = 0;
  uint64_t events_applied = 0;
  uint64_t duplicates_dropped = 0;
  uint64_t rejected_late = 0;
  uint64_t rejected_invalid = 0;
  uint64_t rejected_by_filter = 0;
  uint32_t buffered = 0;
  uint64_t buffer_overflows = 0;
  uint64_t wifi_readings_ignored = 0;  // of APs not in the map
  uint64_t wifi_readings_gated = 0;    // the filter's outliers
  int64_t latest_event_ns = std::numeric_limits<int64_t>::min();
  int64_t watermark_ns = std::numeric_limits<int64_t>::min();
  uint64_t estimator_bytes = 0;
};

class Device {
 public:
  Device(std::string tenant, std::string site, std::string id, int shard, DeviceSpec spec,
         int64_t create_ns);
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;
  ~Device();

  // Constant after construction.
  const std::string tenant;
  const std::string site;
  const std::string id;
  const std::string name;       // tenants/t/sites/s/devices/d
  const std::string site_name;  // tenants/t/sites/s
  const int shard;
  const int64_t create_ns;

  std::atomic<bool> deleted{false};
  // LSN of the device's Install record (its catalog record keeps it). Set once by the catalog
  // under the site's lock before the device is visible.
  std::atomic<uint64_t> install_lsn{0};
  // Counted by ingest reactions: events dropped or refused before reaching the worker.
  std::atomic<uint64_t> pre_duplicates{0};
  std::atomic<uint64_t> refused_late{0};
  // The tenant's quotas and usage (set once by the catalog before the device is published).
  std::shared_ptr<TenantUsage> usage;
  std::atomic<uint64_t> refused_invalid{0};

  // Configuration.
  DeviceSpec spec() const;
  int64_t update_ns() const;
  void SetSpec(DeviceSpec spec, int64_t update_ns);

  // Latest estimate (never null after construction).
  std::shared_ptr<const PoseSnapshot> latest() const;
  // The worker's counters plus those counted by the reactions.
  DeviceStatsSnapshot stats() const;
  // Copies history entries with start_ns <= t_ns <= end_ns (oldest first) into *out, at most
  // max_points; returns true iff more matched. Also reports the retained range.
  bool History(int64_t start_ns, int64_t end_ns, size_t max_points, std::vector<HistoryEntry>* out,
               int64_t* oldest_ns, int64_t* newest_ns) const;
  // The entry at or just before t_ns: false if none (history empty or t_ns before the oldest).
  bool HistoryAt(int64_t t_ns, HistoryEntry* out, int64_t* oldest_ns) const;
  size_t history_size() const;

  // The ordering state the worker last published (the ingest pre-check runs on it).
  OrderingState published_ordering() const;
  // Why the device is quarantined (its filter exceeded the work budget); null if it is not.
  std::shared_ptr<const std::string> quarantine() const;

  // Worker side: takes one pipeline output — latest estimate, history entries (the oldest
  // beyond `capacity` are dropped), stats, ordering state — under one lock.
  void Apply(PipelineOutput& out, size_t capacity);

  // History after a restart: false until the retained history was loaded from the store
  // (queries of history answer UNAVAILABLE meanwhile, never a partial history).
  bool history_ready() const;
  // Puts `older` (oldest first, all before the retained entries) in front of the history and
  // marks it ready.
  void LoadHistory(std::vector<HistoryEntry> older, size_t capacity);
  void set_history_ready(bool ready);
  // Index one past the newest history entry ever made (store keys), and the retained entries
  // [end - size, end) — for snapshots.
  uint64_t history_end() const;
  std::vector<HistoryEntry> HistorySince(uint64_t begin_index, uint64_t* end_index) const;

 private:
  mutable Mutex mu_;
  DeviceSpec spec_ LOCD_GUARDED_BY(mu_);
  int64_t update_ns_ LOCD_GUARDED_BY(mu_);
  std::shared_ptr<const PoseSnapshot> latest_ LOCD_GUARDED_BY(mu_);
  std::deque<HistoryEntry> history_ LOCD_GUARDED_BY(mu_);  // time order
  uint64_t history_end_ LOCD_GUARDED_BY(mu_) = 0;
  bool history_ready_ LOCD_GUARDED_BY(mu_) = true;
  bool history_superseded_ LOCD_GUARDED_BY(mu_) = false;  // reset while loading: drop the load
  DeviceStatsSnapshot stats_ LOCD_GUARDED_BY(mu_);
  OrderingState ordering_ LOCD_GUARDED_BY(mu_);
  std::shared_ptr<const std::string> quarantine_ LOCD_GUARDED_BY(mu_);
};

}  // namespace locd::server
