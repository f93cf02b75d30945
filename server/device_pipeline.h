// DevicePipeline: the worker-side state of one device — dedupe and ordering (OrderingPolicy,
// server/ordering.h), the reorder buffer, the estimator, zone membership and the history
// sampler. It is owned by the device's shard (server/engine.cc) and publishes what it
// produces through a PipelineSink; it never touches the read side directly.
//
// Determinism: its outputs depend only on the sequence of calls and their arguments — the
// server time of each call (`now_ns`) comes from the log record that caused it — so replaying
// the event log through a pipeline restored from a snapshot gives the same state bit for bit.
//
// Thread safety: not thread-safe; owned and used only by the device's shard worker.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/filters/estimator.h"
#include "core/map/site_map.h"
#include "server/device.h"
#include "server/ingest.h"
#include "server/ordering.h"

namespace locd::store::v1 {
class DeviceSnapshot;
}

namespace locd::server {

class FilterTiming;

struct PipelineOptions {
  int64_t reorder_window_ns = 50'000'000;   // W
  int64_t history_interval_ns = 100'000'000;
  size_t history_capacity = 1000;
  // Events held in one device's reorder buffer at most; past it the oldest is applied at once
  // and the watermark moves to its time (events of one timestamp would otherwise wait forever).
  size_t max_buffered = 1024;
  // Metrics (server/metrics.h): one estimator update in FilterTiming::kSampleEvery per device
  // is timed into its filter kind's histogram. Null: not timed.
  FilterTiming* filter_timing = nullptr;
};

// Per-batch, per-device outcome filled by Offer/Flush.
struct DeviceBatchOutcome {
  uint32_t accepted = 0;
  uint32_t duplicates = 0;
  uint32_t rejected = 0;
  std::vector<RejectedRecord> rejected_list;
  void Reject(const std::string& device, uint64_t seq, Status st);
};

// What one Publish() hands to the read side.
struct PipelineOutput {
  std::shared_ptr<const PoseSnapshot> latest;  // null: unchanged since the last output
  std::vector<HistoryEntry> new_history;       // appended, oldest first
  bool history_cleared = false;                // ResetDevice: drop the retained history first
  uint64_t history_end = 0;                    // index one past the last history entry ever made
  std::vector<ZoneEventRecord> zone_events;
  DeviceStatsSnapshot stats;
  OrderingState ordering;
  uint32_t buffered = 0;  // events in the reorder buffer
  std::shared_ptr<const std::string> quarantine;  // why the device is quarantined; null = it is not
};

// Receives a pipeline's outputs (the Device read side and the watch hub in the daemon).
class PipelineSink {
 public:
  virtual ~PipelineSink() = default;
  virtual void Publish(PipelineOutput&& out) = 0;
};

class WatchHub;

// The daemon's sink: the Device read side (queries) and the watch hub (live subscribers).
class DeviceSink final : public PipelineSink {
 public:
  // `hub` and `buffered_total` may be null. `buffered_total` is kept equal to the sum of the
  // buffered counts last published by every live sink (the engine's admission control).
  DeviceSink(Device* device, WatchHub* hub, size_t history_capacity, std::atomic<int64_t>* buffered_total = nullptr)
      : device_(device), hub_(hub), capacity_(history_capacity), buffered_total_(buffered_total) {}
  ~DeviceSink() override;
  void Publish(PipelineOutput&& out) override;

 private:
  Device* const device_;
  WatchHub* const hub_;
  const size_t capacity_;
  std::atomic<int64_t>* const buffered_total_;
  int64_t buffered_ = 0;  // last published
};

// Identity of the device a pipeline serves. Constant.
struct DeviceIdentity {
  std::string name;       // tenants/t/sites/s/devices/d
  std::string id;         // d
  std::string site_name;  // tenants/t/sites/s
};

// What a ResetDevice keeps (admin.proto ResetDeviceRequest).
struct ResetOptions {
  bool reset_sequence = false;  // the seq numbering starts again
  bool keep_pose = false;       // the tracking estimate is kept, dated pose_t_ns
  int64_t pose_t_ns = 0;
};

class DevicePipeline {
 public:
  static constexpr int64_t kNever = OrderingState::kNever;

  DevicePipeline(DeviceIdentity identity, DeviceSpec spec, std::unique_ptr<Estimator> estimator,
                 std::shared_ptr<const SiteMap> map, int64_t map_revision, const PipelineOptions& options,
                 PipelineSink* sink);
  DevicePipeline(const DevicePipeline&) = delete;
  DevicePipeline& operator=(const DevicePipeline&) = delete;

  // Accepts one validated event (resolved against `batch_map` of `batch_revision`) and applies
  // whatever the watermark releases.
  void Offer(uint64_t seq, int64_t t_ns, const ResolvedEvent& ev, const SiteMap& batch_map,
             int64_t batch_revision, int64_t now_ns, DeviceBatchOutcome* out);
  // The same for an event read back from the log: resolved here against the pipeline's map.
  void OfferRaw(uint64_t seq, int64_t t_ns, const Event& ev, int64_t now_ns, DeviceBatchOutcome* out);
  // Applies every buffered event and raises the watermark to the latest event time.
  void FlushAll(int64_t now_ns, DeviceBatchOutcome* out);

  // Manual pose at t_ns (nullopt = the latest applied event time). Flushes first.
  // FAILED_PRECONDITION if t is before the latest applied event; INVALID_ARGUMENT from the
  // estimator for a bad pose/covariance.
  Status SetPose(std::optional<int64_t> t_ns, const Vec3& pose, const Mat3& cov, int64_t now_ns);
  // Drops buffered events, resets the estimator, times, zone membership (exit events) and
  // history. Keeps the sequence unless opts.reset_sequence; with opts.keep_pose the estimate
  // of a tracking filter is put back, dated opts.pose_t_ns.
  void Reset(int64_t now_ns, const ResetOptions& opts = {});
  // Replaces the estimator (map replacement or configuration change). Flushes first. If
  // keep_pose and the old estimator was tracking, the new one is seeded with its pose and
  // covariance at the old time.
  // The device kind shown in poses becomes spec.kind.
  void Rebind(DeviceSpec spec, std::unique_ptr<Estimator> estimator, std::shared_ptr<const SiteMap> map,
              int64_t map_revision, bool keep_pose, int64_t now_ns);

  // Hands the outputs produced since the last call to the sink (stats always; pose and zone
  // events if anything changed).
  void Publish();

  // Refuses every later event and SetPose (FAILED_PRECONDITION naming `why`) until Reset: the
  // work budget's abort, and recovery's skip of an event that had stalled a worker.
  void Quarantine(const std::string& why);

  bool has_buffered() const { return !buffer_.empty(); }
  DeviceAckRecord Ack() const;
  uint64_t applied_seq() const;
  const OrderingState& ordering() const { return order_.state(); }
  const DeviceIdentity& identity() const { return id_; }
  const DeviceSpec& spec() const { return spec_; }
  int64_t map_revision() const { return map_revision_; }

  // Snapshots (store records, server/store.h). Save fills every field that determines future
  // outputs; Load restores them into a pipeline constructed with the snapshot's spec and map
  // (INVALID_ARGUMENT naming the field for an inconsistent snapshot; nothing changes then).
  void Save(store::v1::DeviceSnapshot* out) const;
  Status Load(const store::v1::DeviceSnapshot& in);
  uint64_t history_end() const { return history_end_; }

 private:
  struct Buffered {
    uint64_t seq;
    int64_t t_ns;
    ResolvedEvent ev;
  };
  void Admit(uint64_t seq, int64_t t_ns, ResolvedEvent ev, DeviceBatchOutcome* out);
  void ReleaseUpTo(int64_t t_ns, DeviceBatchOutcome* out);
  void ApplyOne(Buffered&& b, DeviceBatchOutcome* out);
  void AfterStateChange(int64_t t_ns, bool force_history);
  void AddHistory(int64_t t_ns, const Estimate& e);
  void UpdateZones(int64_t t_ns, const Estimate& e);
  void ExitAllZones(int64_t t_ns);
  Status QuarantineError(const std::string& what) const;
  std::shared_ptr<const std::string> InternReason(const std::string& r);
  DeviceStatsSnapshot MakeStats() const;
  std::string EventName(uint64_t seq) const;

  // Constant after construction.
  const DeviceIdentity id_;
  const PipelineOptions options_;
  PipelineSink* const sink_;

  DeviceSpec spec_;
  std::unique_ptr<Estimator> est_;
  std::shared_ptr<const SiteMap> map_;
  int64_t map_revision_ = 0;

  OrderingPolicy order_;
  uint64_t last_applied_seq_ = 0;  // seq of the last event applied to the filter
  int64_t last_applied_ns_ = kNever;
  std::vector<Buffered> buffer_;  // sorted by (t_ns, seq)
  int64_t now_ns_ = 0;            // server time of the call being processed

  std::vector<size_t> zones_in_;  // indices into map_->zones(), sorted
  std::vector<size_t> zones_scratch_;
  int64_t last_history_ns_ = kNever;
  TrackStatus last_history_status_ = TrackStatus::kInitializing;
  uint64_t history_end_ = 0;
  uint64_t history_begin_ = 0;  // first history index after the last Reset
  std::shared_ptr<const std::string> reason_;
  int64_t last_update_ns_ = 0;

  PipelineOutput pending_;
  bool dirty_ = true;

  // Counters.
  uint64_t events_applied_ = 0;
  uint64_t duplicates_ = 0;
  uint64_t rejected_late_ = 0;
  uint64_t buffer_overflows_ = 0;
  // Set when an update exceeded the work budget: every later event is refused until a
  // ResetDevice or a new filter (Rebind) releases the device.
  std::shared_ptr<const std::string> quarantine_;
  uint64_t rejected_invalid_ = 0;
  uint64_t rejected_by_filter_ = 0;
  uint64_t wifi_ignored_ = 0;  // readings of APs not in the map, of the events admitted
  uint64_t wifi_gated_ = 0;    // the advance of the estimator's gated_readings() over Apply
};

// Re-resolves an event resolved against `from` so that it refers to `to` (by id).
StatusOr<ResolvedEvent> ReResolve(const ResolvedEvent& e, const SiteMap& from, const SiteMap& to);
// The raw (id) form of an event resolved against `map`.
Event Unresolve(const ResolvedEvent& e, const SiteMap& map);

}  // namespace locd::server
