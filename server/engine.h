// Engine: the fixed pool of shard workers that run the filters, fed in log order.
//
// Every device is pinned to one shard (hash of its resource name); the shard owns the device's
// DevicePipeline, so its events are applied in order on one thread without a per-event lock.
// Everything that changes a device's state — an ingest batch, SetPose, ResetDevice, install,
// rebind (map replacement, configuration change), removal, the idle flush — is first a record
// of the CommitLog (server/commit_log.h): Submit* calls never block, they queue the record;
// once it is written (fsynced with --sync always) the commit thread dispatches it to the
// shards, in LSN order. Recovery (server/recovery.h) feeds records read back from the log to
// the same Dispatch* functions, so a restart gives the state of an uninterrupted run.
//
// Admission control bounds the events queued between submission and application
// (RESOURCE_EXHAUSTED beyond --max-queued-events): a refused batch is never logged.
//
// Snapshots: every snapshot_interval each shard serializes its pipelines (in small chunks, so
// ingest waits at most one chunk) with the LSN it has applied; after a round the log is
// truncated behind the oldest snapshot.
//
// Thread safety: all public methods are thread-safe. Callbacks (IngestDone, PoseDone) run on
// a worker or the commit thread and must not block.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <future>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/common/status.h"
#include "core/filters/estimator.h"
#include "core/map/site_map.h"
#include "server/commit_log.h"
#include "server/device.h"
#include "server/device_pipeline.h"
#include "server/ingest.h"
#include "server/thread_annotations.h"

namespace locd::store::v1 {
class DeviceSnapshot;
}

namespace locd::server {

class WatchHub;

struct EngineOptions {
  int workers = 2;
  PipelineOptions pipeline;
  std::chrono::milliseconds idle_flush{200};  // wall-clock idle time before buffered events are applied
  int64_t max_queued_events = 1'000'000;
  std::chrono::milliseconds snapshot_interval{60'000};  // 0 = only at shutdown
  // A worker running one task longer than this is reported stalled (log, health of
  // locd.v1.Ingest NOT_SERVING, counter); at shutdown it is abandoned after this long.
  std::chrono::milliseconds stall_budget{5000};
  // A worker stalled this long (0 = never) ends the process through set_on_stall_exit's
  // callback, once its event is marked in the store: a thread stuck in a task cannot be
  // preempted, so the shard's other devices (and the core it spins on) come back only with a
  // restart, where recovery skips the marked event and quarantines its device.
  std::chrono::milliseconds stall_exit{60000};
  size_t snapshot_chunk = 64;                          // at most this many devices per shard task
  uint64_t snapshot_chunk_bytes = 256 * 1024;          // ... or this many serialized bytes
};

using PoseDone = std::function<void(StatusOr<std::shared_ptr<const PoseSnapshot>>)>;
// Adds catalog changes to the write of a command, given the command's LSN.
using CatalogWrites = std::function<void(uint64_t lsn, WriteSet* w)>;

// A logged ingest batch read back from the store (recovery).
struct RawBatch {
  int64_t server_ns = 0;
  bool flush = false;
  std::vector<std::shared_ptr<Device>> devices;
  struct Ev {
    uint32_t device;
    uint64_t seq;
    int64_t t_ns;
    Event ev;
  };
  std::vector<Ev> events;
};

class Engine {
 public:
  // `log` sequences every state change; `store` (null = ephemeral) receives snapshots.
  Engine(EngineOptions options, WatchHub* hub, CommitLog* log, Store* store);
  ~Engine();  // Stop()
  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  const EngineOptions& options() const { return options_; }
  int ShardFor(const std::string& device_name) const;

  // Logs a validated batch, then hands it to the shards of its devices. RESOURCE_EXHAUSTED
  // (nothing logged) if the queues are full; otherwise `done` runs once: with the outcome after
  // every part was processed, or with the log's error (nothing applied).
  Status SubmitBatch(std::shared_ptr<ValidatedBatch> batch, IngestDone done);

  // Device lifecycle, logged (with `catalog` in the same atomic write) and applied on the
  // device's shard in order with its events. They wait for the write, not for the shard:
  // the returned status is the write's (the admin call's answer).
  Status InstallDevice(std::shared_ptr<Device> device, DeviceSpec spec, std::unique_ptr<Estimator> estimator,
                       std::shared_ptr<const SiteMap> map, int64_t map_revision, CatalogWrites catalog);
  // Several devices at once (map replacement): one record, one write.
  struct Rebind {
    std::shared_ptr<Device> device;
    DeviceSpec spec;
    std::unique_ptr<Estimator> estimator;
  };
  Status RebindDevices(std::vector<Rebind> rebinds, std::shared_ptr<const SiteMap> map, int64_t map_revision,
                       bool keep_pose, CatalogWrites catalog);
  Status RemoveDevices(std::vector<std::shared_ptr<Device>> devices, CatalogWrites catalog);
  // A catalog-only change (tenants, keys, sites): written atomically, waited for.
  Status WriteCatalog(CatalogWrites catalog);

  void SetPose(std::shared_ptr<Device> device, std::optional<int64_t> t_ns, const Vec3& pose, const Mat3& cov,
               PoseDone done);
  void ResetDevice(std::shared_ptr<Device> device, const ResetOptions& opts, PoseDone done);
  // Runs `done` on the device's shard after everything dispatched before it (tests, flush).
  void Barrier(std::shared_ptr<Device> device, std::function<void()> done);
  // Waits until every shard processed everything dispatched so far.
  void BarrierAll();

  // --- recovery (server/recovery.cc): the same dispatch as the commit thread's ---------------
  // Restores a pipeline from a snapshot on its shard, asynchronously (the shards load in
  // parallel while recovery parses the next snapshot): the future is INTERNAL naming the device
  // on failure, UNAVAILABLE if the engine is stopping.
  std::future<Status> RestoreDevice(std::shared_ptr<Device> device, DeviceSpec spec,
                                    std::unique_ptr<Estimator> estimator, std::shared_ptr<const SiteMap> map,
                                    std::shared_ptr<const store::v1::DeviceSnapshot> snapshot);
  void DispatchRawBatch(uint64_t lsn, std::shared_ptr<RawBatch> batch);
  void DispatchInstall(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device, DeviceSpec spec,
                       std::shared_ptr<std::unique_ptr<Estimator>> estimator, std::shared_ptr<const SiteMap> map,
                       int64_t map_revision);
  void DispatchRebind(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device, DeviceSpec spec,
                      std::shared_ptr<std::unique_ptr<Estimator>> estimator, std::shared_ptr<const SiteMap> map,
                      int64_t map_revision, bool keep_pose);
  void DispatchRemove(uint64_t lsn, std::shared_ptr<Device> device);
  void DispatchSetPose(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device, std::optional<int64_t> t_ns,
                       Vec3 pose, Mat3 cov, std::shared_ptr<PoseDone> done);
  void DispatchReset(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device, const ResetOptions& opts,
                     std::shared_ptr<PoseDone> done);
  void DispatchFlush(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device);
  // Quarantines the device (recovery: its event at `lsn` stalled a worker before the restart).
  void DispatchQuarantine(uint64_t lsn, std::shared_ptr<Device> device, std::string why);
  // Flushes every device that has buffered events (and passes `include`, if given).
  void DispatchFlushAll(uint64_t lsn, int64_t now_ns, std::function<bool(const Device*)> include = nullptr);
  // The LSN below which the log may be truncated once every device had a snapshot.
  // Recovery finished (Recover calls it last). With a store, until then the engine writes
  // nothing on its own — no idle flushes, and Stop() neither logs the final flush nor takes the
  // shutdown snapshot: after a failed start the state in memory is partial, and a snapshot of
  // it would overwrite the stored state and truncate the log behind it.
  void MarkRecovered() { recovered_.store(true); }

  // Starts the periodic snapshots (after recovery).
  void StartSnapshots();
  // One snapshot round of every device now, then truncation of the log. Returns its status.
  Status SnapshotNow();

  // Logs a flush of every device, applies it, takes a last snapshot, then stops the workers.
  // Idempotent. Work submitted afterwards is refused (UNAVAILABLE).
  void Stop();

  int64_t queued_events() const { return queued_events_.load(std::memory_order_relaxed); }
  int64_t buffered_events() const { return buffered_events_.load(std::memory_order_relaxed); }
  // Watchdog: workers currently stalled, stalls seen, workers abandoned at shutdown.
  int stalled_shards() const { return stalled_shards_.load(); }
  uint64_t stalls_total() const { return stalls_total_.load(); }
  int abandoned_shards() const { return abandoned_shards_.load(); }
  // Called (from the watchdog thread) when the first worker stalls (true) / the last recovers.
  // Set before serving.
  void set_on_stall(std::function<void(bool)> f) {
    MutexLock l(&stats_mu_);
    on_stall_ = std::move(f);
  }

  // Called once (from the watchdog thread) when a worker has been stalled for stall_exit and
  // its event is durably marked; gets a message naming the device and the record. The daemon
  // exits (code 70) so that its supervisor restarts it. Without it, or without a store (nothing
  // to skip at the next start), the stall is only reported. Set before serving.
  void set_on_stall_exit(std::function<void(const std::string&)> f) {
    MutexLock l(&stats_mu_);
    on_stall_exit_ = std::move(f);
  }

  struct SnapshotStats {
    uint64_t rounds = 0;
    uint64_t devices = 0;
    uint64_t bytes = 0;
    uint64_t truncated_to = 0;
    double last_round_ms = 0;
    double max_chunk_ms = 0;      // longest time a shard was busy serializing (ingest waited), wall clock
    double max_chunk_cpu_ms = 0;  // the CPU time of the chunks (the work itself, without preemption)
  };
  SnapshotStats snapshot_stats() const;

 private:
  class Shard;
  struct BatchState;
  // Queues a shard task tagged with `lsn` (0 = not a record). Returns false if stopped.
  bool Post(int shard, uint64_t lsn, std::function<void(Shard&)> task);
  void RequestFlush(std::shared_ptr<Device> device);
  void DispatchBatch(uint64_t lsn, int64_t now_ns, std::shared_ptr<BatchState> state);
  void SnapshotLoop();

  const EngineOptions options_;
  WatchHub* const hub_;
  CommitLog* const log_;
  Store* const store_;
  std::vector<std::unique_ptr<Shard>> shards_;
  std::atomic<int64_t> queued_events_{0};
  std::atomic<int64_t> buffered_events_{0};  // in reorder buffers (DeviceSink keeps it)
  void WatchdogLoop();
  void Dequeued(const BatchState& state, int64_t events);  // the queue accounting, engine and tenant
  void StopShards();  // joins the workers (abandoning stuck ones) and the watchdog
  std::thread watchdog_;
  std::condition_variable watchdog_cv_;
  bool watchdog_stop_ LOCD_GUARDED_BY(stats_mu_) = false;
  std::atomic<int> stalled_shards_{0};
  std::atomic<uint64_t> stalls_total_{0};
  std::atomic<int> abandoned_shards_{0};
  std::function<void(bool)> on_stall_ LOCD_GUARDED_BY(stats_mu_);
  std::function<void(const std::string&)> on_stall_exit_ LOCD_GUARDED_BY(stats_mu_);
  std::atomic<bool> stopped_{false};
  std::atomic<bool> recovered_{false};
  bool OwnWritesAllowed() const { return store_ == nullptr || recovered_.load(); }

  Mutex stop_mu_;
  Mutex snap_mu_ LOCD_ACQUIRED_BEFORE(stats_mu_);  // one snapshot round at a time
  mutable Mutex stats_mu_;
  SnapshotStats snap_stats_ LOCD_GUARDED_BY(stats_mu_);
  std::condition_variable snap_cv_;
  bool snap_stop_ LOCD_GUARDED_BY(stats_mu_) = false;
  std::thread snap_thread_;
};

}  // namespace locd::server
