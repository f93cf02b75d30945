#include "server/engine.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <ctime>
#include <deque>
#include <functional>
#include <future>
#include <unordered_map>
#include <unordered_set>

#include "locd/store/v1/store.pb.h"
#include "proto/convert/convert.h"
#include "server/watch_hub.h"
#include "server/ordering.h"
#include "server/quota.h"

namespace locd::server {
namespace {

int64_t SteadyNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

std::string SerializeRecord(store::v1::LogRecord& r, int64_t now_ns) {
  r.set_server_ns(now_ns);
  return r.SerializeAsString();
}


}  // namespace

// ---------------------------------------------------------------------------------------------

class Engine::Shard {
 public:
  using Task = std::function<void(Shard&)>;

  Shard(Engine* engine, int index) : engine_(engine), index_(index) {}

  void Start() { thread_ = std::thread([this] { Run(); }); }

  bool Post(uint64_t lsn, Task t) {
    {
      MutexLock l(&mu_);
      if (exited_) return false;
      q_.push_back({lsn, std::move(t)});
    }
    cv_.notify_one();
    return true;
  }

  void RequestStop() {
    {
      MutexLock l(&mu_);
      stop_ = true;
    }
    cv_.notify_one();
  }

  void Join() {
    if (thread_.joinable()) thread_.join();
  }
  // Joins within `timeout`, else detaches the thread (stuck in a task) and returns false.
  bool JoinFor(std::chrono::milliseconds timeout) {
    if (!thread_.joinable()) return true;
    {
      UniqueLock l(&mu_);
      if (!l.WaitFor(exit_cv_, timeout, [&]() LOCD_REQUIRES(mu_) { return exited_; })) {
        thread_.detach();
        return false;
      }
    }
    thread_.join();
    return true;
  }
  // The device the running task is working on (set by the tasks before each device's update)
  // and the task's LSN: what the watchdog names, and marks in the store, when the task stalls.
  void SetCurrent(std::shared_ptr<Device> d) {
    MutexLock l(&cur_mu_);
    current_ = std::move(d);
  }
  std::pair<std::shared_ptr<Device>, uint64_t> Current() {
    MutexLock l(&cur_mu_);
    return {current_, busy_lsn_.load(std::memory_order_relaxed)};
  }
  // How long the current task has run (0 when idle), steady ns.
  int64_t BusyForNs(int64_t now_ns) const {
    const int64_t since = busy_since_ns_.load(std::memory_order_relaxed);
    return since == 0 ? 0 : now_ns - since;
  }

  // --- worker thread only ---------------------------------------------------------------------
  struct Slot {
    std::shared_ptr<Device> device;
    std::unique_ptr<DeviceSink> sink;
    std::unique_ptr<DevicePipeline> pipeline;
    uint64_t install_lsn = 0;
    uint64_t history_persisted = 0;  // history entries [0, this) are in the store
    bool flush_requested = false;
    std::chrono::steady_clock::time_point last_activity;
  };

  DevicePipeline* Find(const Device* d) {
    auto it = slots_.find(d);
    return it == slots_.end() ? nullptr : it->second.pipeline.get();
  }
  Slot* FindSlot(const Device* d) {
    auto it = slots_.find(d);
    return it == slots_.end() ? nullptr : &it->second;
  }
  Slot& Install(std::shared_ptr<Device> device, DeviceSpec spec, std::unique_ptr<Estimator> est,
                std::shared_ptr<const SiteMap> map, int64_t map_revision, uint64_t install_lsn) {
    const Device* key = device.get();
    slots_.erase(key);
    Slot& s = slots_[key];
    s.device = device;
    s.sink = std::make_unique<DeviceSink>(device.get(), engine_->hub_, engine_->options_.pipeline.history_capacity,
                                          &engine_->buffered_events_);
    s.pipeline = std::make_unique<DevicePipeline>(DeviceIdentity{device->name, device->id, device->site_name},
                                                  std::move(spec), std::move(est), std::move(map), map_revision,
                                                  engine_->options_.pipeline, s.sink.get());
    s.install_lsn = install_lsn;
    s.last_activity = std::chrono::steady_clock::now();
    return s;
  }
  void Remove(const Device* d) {
    slots_.erase(d);
    buffered_.erase(d);
  }
  // After a device's state changed: remember it for the idle flush.
  void Touched(const Device* d) {
    Slot* s = FindSlot(d);
    if (s == nullptr) return;
    s->last_activity = std::chrono::steady_clock::now();
    if (s->pipeline->has_buffered())
      buffered_.insert(d);
    else
      buffered_.erase(d);
  }
  void FlushDone(const Device* d) {
    if (Slot* s = FindSlot(d)) s->flush_requested = false;
    Touched(d);
  }
  std::vector<const Device*> AllDevices() const {
    std::vector<const Device*> out;
    out.reserve(slots_.size());
    for (const auto& [k, s] : slots_) out.push_back(k);
    return out;
  }
  size_t size() const { return slots_.size(); }
  uint64_t applied_lsn() const { return applied_lsn_; }

  // Serializes devices todo[*next...] (those still installed) into `w`, advancing *next, until
  // `max_devices` were taken or `max_bytes` written (at least one device); returns the count.
  // `undo` gets each device's previous history watermark, for UndoHistory() if the write fails.
  using HistoryUndo = std::vector<std::pair<const Device*, uint64_t>>;
  size_t SnapshotInto(const std::vector<const Device*>& todo, size_t* next, size_t max_devices, uint64_t max_bytes,
                      WriteSet* w, uint64_t* bytes, HistoryUndo* undo) {
    size_t n = 0;
    const uint64_t bytes0 = *bytes;
    while (*next < todo.size() && n < max_devices && (n == 0 || *bytes - bytes0 < max_bytes)) {
      const Device* d = todo[(*next)++];
      Slot* s = FindSlot(d);
      if (s == nullptr) continue;
      store::v1::DeviceSnapshot snap;
      snap.set_format_version(Store::kFormatVersion);
      s->pipeline->Save(&snap);
      snap.set_lsn(applied_lsn_);
      snap.set_install_lsn(s->install_lsn);
      // History entries made since the last snapshot, in the same atomic write.
      uint64_t end = 0;
      std::vector<HistoryEntry> fresh = s->device->HistorySince(s->history_persisted, &end);
      uint64_t index = end - fresh.size();
      for (const auto& h : fresh) {
        store::v1::HistoryRecord r;
        r.set_t_ns(h.t_ns);
        for (int i = 0; i < 3; ++i) r.add_pose(h.pose(i));
        for (double c : h.cov) r.add_cov(c);
        r.set_has_velocity(h.has_velocity);
        r.add_velocity(h.velocity.x());
        r.add_velocity(h.velocity.y());
        for (double c : h.vcov) r.add_vcov(c);
        r.set_seq(h.seq);
        r.set_update_ns(h.update_ns);
        r.set_status(static_cast<int32_t>(h.status));
        if (h.reason) r.set_reason(*h.reason);
        std::string v = r.SerializeAsString();
        *bytes += v.size();
        w->Put(WriteSet::kHistory, Store::HistoryKey(d->name, index++), std::move(v));
      }
      const uint64_t cap = engine_->options_.pipeline.history_capacity;
      const uint64_t keep_from = std::max<uint64_t>(snap.history_begin(), end > cap ? end - cap : 0);
      snap.set_history_end(end);
      if (keep_from > 0) w->DeleteRange(WriteSet::kHistory, Store::HistoryKey(d->name, 0), Store::HistoryKey(d->name, keep_from));
      undo->emplace_back(d, s->history_persisted);
      s->history_persisted = end;
      std::string v = snap.SerializeAsString();
      *bytes += v.size();
      w->Put(WriteSet::kSnapshot, d->name, std::move(v));
      ++n;
    }
    return n;
  }
  // A snapshot write failed: its history entries are written again by the next round.
  void UndoHistory(const HistoryUndo& undo) {
    for (const auto& [d, persisted] : undo)
      if (Slot* s = FindSlot(d)) s->history_persisted = std::min(s->history_persisted, persisted);
  }

 private:
  struct Item {
    uint64_t lsn;
    Task task;
  };

  void RequestIdleFlushes() {
    if (!engine_->OwnWritesAllowed()) return;  // recovering: a flush logged now would be out of LSN order
    const auto now = std::chrono::steady_clock::now();
    for (auto it = buffered_.begin(); it != buffered_.end();) {
      Slot* s = FindSlot(*it);
      if (s == nullptr || !s->pipeline->has_buffered()) {
        it = buffered_.erase(it);
        continue;
      }
      if (!s->flush_requested && now - s->last_activity >= engine_->options_.idle_flush) {
        s->flush_requested = true;
        engine_->RequestFlush(s->device);
      }
      ++it;
    }
  }

  void Run() {
    std::deque<Item> batch;
    const auto idle = engine_->options_.idle_flush;
    while (true) {
      {
        UniqueLock l(&mu_);
        if (q_.empty()) {
          if (stop_) {
            exited_ = true;
            exit_cv_.notify_all();
            break;
          }
          if (buffered_.empty())
            l.Wait(cv_, [&]() LOCD_REQUIRES(mu_) { return !q_.empty() || stop_; });
          else
            l.WaitFor(cv_, idle / 2 + std::chrono::milliseconds(1), [&]() LOCD_REQUIRES(mu_) { return !q_.empty() || stop_; });
        }
        batch.swap(q_);
      }
      for (auto& it : batch) {
        busy_lsn_.store(it.lsn, std::memory_order_relaxed);
        busy_since_ns_.store(SteadyNs(), std::memory_order_relaxed);
        it.task(*this);
        busy_since_ns_.store(0, std::memory_order_relaxed);
        SetCurrent(nullptr);
        if (it.lsn > applied_lsn_) applied_lsn_ = it.lsn;
      }
      batch.clear();
      if (!buffered_.empty()) RequestIdleFlushes();
    }
  }

  Engine* const engine_;
  const int index_;
  std::thread thread_;
  Mutex mu_;
  std::condition_variable cv_;
  std::condition_variable exit_cv_;
  std::atomic<int64_t> busy_since_ns_{0};  // steady ns when the running task started; 0 = idle
  std::atomic<uint64_t> busy_lsn_{0};       // LSN of the running (or last) task
  Mutex cur_mu_;
  std::shared_ptr<Device> current_ LOCD_GUARDED_BY(cur_mu_);
  std::deque<Item> q_ LOCD_GUARDED_BY(mu_);
  bool stop_ LOCD_GUARDED_BY(mu_) = false;
  bool exited_ LOCD_GUARDED_BY(mu_) = false;
  // Worker thread only.
  std::unordered_map<const Device*, Slot> slots_;
  std::unordered_set<const Device*> buffered_;
  uint64_t applied_lsn_ = 0;
};

// ---------------------------------------------------------------------------------------------

struct Engine::BatchState {
  struct Part {
    DeviceBatchOutcome outcome;
    std::vector<DeviceAckRecord> acks;
  };
  std::shared_ptr<ValidatedBatch> batch;  // live
  std::shared_ptr<RawBatch> raw;          // recovery
  IngestDone done;
  std::vector<Part> parts;  // one per shard; each written by its own shard only
  std::atomic<int> remaining{0};
  int64_t events = 0;

  void Finish() {
    if (!done) return;
    IngestResult r;
    r.batch_id = batch ? batch->batch_id : 0;
    for (auto& p : parts) {
      r.accepted += p.outcome.accepted;
      r.duplicates += p.outcome.duplicates;
      r.rejected += p.outcome.rejected;
      for (auto& rej : p.outcome.rejected_list)
        if (r.rejected_list.size() < IngestResult::kMaxRejectedListed) r.rejected_list.push_back(std::move(rej));
      for (auto& a : p.acks) r.devices.push_back(std::move(a));
    }
    std::sort(r.devices.begin(), r.devices.end(),
              [](const DeviceAckRecord& a, const DeviceAckRecord& b) { return a.device < b.device; });
    done(std::move(r));
  }
};

Engine::Engine(EngineOptions options, WatchHub* hub, CommitLog* log, Store* store)
    : options_(options), hub_(hub), log_(log), store_(store) {
  const int n = std::max(1, options_.workers);
  for (int i = 0; i < n; ++i) shards_.push_back(std::make_unique<Shard>(this, i));
  for (auto& s : shards_) s->Start();
  watchdog_ = std::thread([this] { WatchdogLoop(); });
}

Engine::~Engine() { Stop(); }

// --- watchdog -------------------------------------------------------------------------------

void Engine::WatchdogLoop() {
  const int64_t budget = std::chrono::duration_cast<std::chrono::nanoseconds>(options_.stall_budget).count();
  std::vector<bool> was(shards_.size(), false);
  std::vector<std::string> marked(shards_.size());  // the store key marking a shard's stalled event
  const int64_t exit_budget = std::chrono::duration_cast<std::chrono::nanoseconds>(options_.stall_exit).count();
  std::vector<bool> exit_considered(shards_.size(), false);
  std::vector<std::string> marked_what(shards_.size());  // "device '...' (log record N)" of the mark
  auto unmark = [&](size_t k) {  // the marked task returned: the event was applied after all
    if (marked[k].empty()) return;
    WriteSet w;
    w.Delete(WriteSet::kMeta, marked[k]);
    const Status st = store_->Write(w, /*sync=*/true);
    if (!st.ok()) spdlog::error("watchdog: cannot remove the stall mark: {}", st.ToString());
    marked[k].clear();
  };
  while (true) {
    {
      UniqueLock l(&stats_mu_);
      if (l.WaitFor(watchdog_cv_, std::chrono::milliseconds(100), [&]() LOCD_REQUIRES(stats_mu_) { return watchdog_stop_; })) {
        // Stopping: marks of workers that are idle again go (a stuck worker's mark stays).
        const int64_t now = SteadyNs();
        for (size_t k = 0; k < shards_.size(); ++k)
          if (shards_[k]->BusyForNs(now) == 0) unmark(k);
        return;
      }
    }
    const int64_t now = SteadyNs();
    int stalled = 0;
    for (size_t k = 0; k < shards_.size(); ++k) {
      const int64_t busy = shards_[k]->BusyForNs(now);
      const bool is = busy > budget;
      stalled += is ? 1 : 0;
      if (is) {
        auto [device, lsn] = shards_[k]->Current();
        if (!was[k])
          spdlog::error("watchdog: worker {} has been running one task for {:.1f} s (budget {} ms){}; the devices on "
                        "it wait",
                        k, static_cast<double>(busy) / 1e9, options_.stall_budget.count(),
                        device ? " on device '" + device->name + "' (log record " + std::to_string(lsn) + ")" : "");
        if (store_ != nullptr && device && lsn > 0) {
          // Marked durably: if the process ends before the task returns, recovery skips this
          // device's part of the record and quarantines the device instead of stalling again.
          // A task of several devices that moves on to another one while still stalled moves
          // the mark with it (one atomic write): only the device it is stuck on is skipped.
          const std::string key = Store::StuckKey(device->name, lsn);
          if (key != marked[k]) {
            WriteSet w;
            if (!marked[k].empty()) w.Delete(WriteSet::kMeta, marked[k]);
            w.Put(WriteSet::kMeta, key,
                  "stalled a worker for more than " + std::to_string(options_.stall_budget.count()) + " ms");
            const Status st = store_->Write(w, /*sync=*/true);
            if (st.ok()) {
              marked[k] = key;
              marked_what[k] = "device '" + device->name + "' (log record " + std::to_string(lsn) + ")";
            } else {
              spdlog::error("watchdog: cannot mark the stalled event in the store: {}", st.ToString());
            }
          }
        }
        if (!was[k]) stalls_total_.fetch_add(1, std::memory_order_relaxed);  // after the mark: a reader sees it
      } else if (was[k]) {
        spdlog::warn("watchdog: worker {} is running again", k);
        unmark(k);
      }
      if (is && exit_budget > 0 && busy > exit_budget && !exit_considered[k]) {
        exit_considered[k] = true;
        std::function<void(const std::string&)> f;
        {
          MutexLock l(&stats_mu_);
          f = on_stall_exit_;
        }
        if (!marked[k].empty() && f) {
          f("worker " + std::to_string(k) + " has been stuck for " + std::to_string(busy / 1'000'000) +
            " ms (--stall-exit-ms " + std::to_string(options_.stall_exit.count()) + ") on " + marked_what[k] +
            "; the next start skips that event and quarantines the device");
        } else if (marked[k].empty()) {
          spdlog::error("watchdog: worker {} has been stuck for {} ms but its task is not marked in the store{}; "
                        "not ending the process (a restart could stall again)",
                        k, busy / 1'000'000, store_ == nullptr ? " (no --data-dir)" : "");
        }
      }
      if (!is) exit_considered[k] = false;
      was[k] = is;
    }
    const int before = stalled_shards_.exchange(stalled);
    if ((before > 0) != (stalled > 0)) {
      std::function<void(bool)> f;
      {
        MutexLock l(&stats_mu_);
        f = on_stall_;
      }
      if (f) f(stalled > 0);
    }
  }
}

int Engine::ShardFor(const std::string& device_name) const {
  return static_cast<int>(std::hash<std::string>{}(device_name) % shards_.size());
}

bool Engine::Post(int shard, uint64_t lsn, std::function<void(Shard&)> task) {
  return shards_[static_cast<size_t>(shard)]->Post(lsn, std::move(task));
}

// --- ingest ---------------------------------------------------------------------------------

Status Engine::SubmitBatch(std::shared_ptr<ValidatedBatch> batch, IngestDone done) {
  if (stopped_.load()) return Status::Unavailable("server is shutting down");
  const int64_t n = static_cast<int64_t>(batch->events.size());
  const int64_t queued = queued_events_.load(std::memory_order_relaxed);
  const int64_t buffered = buffered_events_.load(std::memory_order_relaxed);
  if (n > 0 && queued + buffered + n > options_.max_queued_events)
    return Status::ResourceExhausted("ingest queues are full (" + std::to_string(queued) + " events queued, " +
                                     std::to_string(buffered) + " held for reordering, limit " +
                                     std::to_string(options_.max_queued_events) +
                                     " (--max-queued-events)); retry later");
  TenantUsage* usage = batch->usage.get();
  if (usage != nullptr && n > 0) {
    const int64_t max = usage->quota().max_queued_events;
    const int64_t mine = usage->queued_events.load(std::memory_order_relaxed);
    if (mine + n > max)
      return QuotaExceeded(usage->tenant(), "max_queued_events", max,
                           std::to_string(mine) + " events of the tenant queued or held for reordering; retry later");
  }
  auto state = std::make_shared<BatchState>();
  state->batch = batch;
  state->done = std::move(done);
  state->events = n;
  queued_events_.fetch_add(n, std::memory_order_relaxed);
  if (usage != nullptr) usage->queued_events.fetch_add(n, std::memory_order_relaxed);
  if (batch->events.empty() && !batch->flush) {
    // Nothing changes state (every event was a duplicate): no record, just the acks.
    DispatchBatch(0, 0, state);
    return Status::Ok();
  }
  const int64_t now = WallNowNs();
  store::v1::LogRecord rec;
  ToRecord(*batch, rec.mutable_batch());
  CommitLog::Entry e;
  e.record = SerializeRecord(rec, now);
  e.done = [this, state, now](Status st, uint64_t lsn) {
    if (!st.ok()) {
      Dequeued(*state, state->events);
      IngestResult r;
      r.batch_id = state->batch->batch_id;
      r.status = Status(st.code() == StatusCode::kResourceExhausted ? StatusCode::kResourceExhausted
                                                                     : StatusCode::kUnavailable,
                        "the event log cannot be written (" + st.message() +
                            "); nothing of this batch was applied, resend it");
      state->done(std::move(r));
      return;
    }
    DispatchBatch(lsn, now, state);
  };
  log_->Append(std::move(e));
  return Status::Ok();
}

void Engine::Dequeued(const BatchState& state, int64_t events) {
  if (state.batch == nullptr) return;  // a batch replayed from the log was never counted
  queued_events_.fetch_sub(events, std::memory_order_relaxed);
  if (state.batch->usage != nullptr) state.batch->usage->queued_events.fetch_sub(events, std::memory_order_relaxed);
}

void Engine::DispatchBatch(uint64_t lsn, int64_t now_ns, std::shared_ptr<BatchState> state) {
  const bool live = state->batch != nullptr;
  const auto& devices = live ? state->batch->devices : state->raw->devices;
  const size_t nev = live ? state->batch->events.size() : state->raw->events.size();
  const bool flush = live ? state->batch->flush : state->raw->flush;
  if (!live) now_ns = state->raw->server_ns;
  // Split by shard, preserving client order within each shard.
  const size_t nshards = shards_.size();
  std::vector<std::vector<uint32_t>> events_of(nshards);
  std::vector<std::vector<uint32_t>> devices_of(nshards);
  for (uint32_t d = 0; d < devices.size(); ++d) devices_of[static_cast<size_t>(devices[d]->shard)].push_back(d);
  for (uint32_t i = 0; i < nev; ++i) {
    const uint32_t d = live ? state->batch->events[i].device : state->raw->events[i].device;
    events_of[static_cast<size_t>(devices[d]->shard)].push_back(i);
  }
  state->parts.resize(nshards);
  int involved = 0;
  for (size_t k = 0; k < nshards; ++k)
    if (!devices_of[k].empty()) ++involved;
  if (involved == 0) {
    Dequeued(*state, state->events);
    state->Finish();
    return;
  }
  state->remaining.store(involved);
  for (size_t k = 0; k < nshards; ++k) {
    if (devices_of[k].empty()) continue;
    const int64_t shard_events = static_cast<int64_t>(events_of[k].size());
    auto task = [this, state, k, now_ns, flush, evs = std::move(events_of[k]),
                 devs = std::move(devices_of[k])](Shard& shard) {
      BatchState::Part& part = state->parts[k];
      const bool live = state->batch != nullptr;
      const auto& devices = live ? state->batch->devices : state->raw->devices;
      const Device* current = nullptr;
      auto at = [&](const std::shared_ptr<Device>& d) {
        if (d.get() != current) shard.SetCurrent(d);
        current = d.get();
      };
      for (uint32_t i : evs) {
        if (live) {
          const ValidatedEvent& e = state->batch->events[i];
          at(devices[e.device]);
          Device* dev = devices[e.device].get();
          DevicePipeline* p = shard.Find(dev);
          if (p == nullptr) {
            part.outcome.Reject(dev->id, e.seq, Status::NotFound("device '" + dev->id + "' was deleted"));
            continue;
          }
          p->Offer(e.seq, e.t_ns, e.ev, *state->batch->map, state->batch->map_revision, now_ns, &part.outcome);
        } else {
          const RawBatch::Ev& e = state->raw->events[i];
          at(devices[e.device]);
          DevicePipeline* p = shard.Find(devices[e.device].get());
          if (p == nullptr) continue;
          p->OfferRaw(e.seq, e.t_ns, e.ev, now_ns, &part.outcome);
        }
      }
      for (uint32_t d : devs) {
        const Device* dev = devices[d].get();
        DevicePipeline* p = shard.Find(dev);
        if (p == nullptr) continue;
        at(devices[d]);
        if (flush) p->FlushAll(now_ns, &part.outcome);
        p->Publish();
        part.acks.push_back(p->Ack());
        shard.Touched(dev);
      }
      Dequeued(*state, static_cast<int64_t>(evs.size()));
      if (state->remaining.fetch_sub(1, std::memory_order_acq_rel) == 1) state->Finish();
    };
    if (!Post(static_cast<int>(k), lsn, std::move(task))) {
      // Stopped meanwhile: account for the part so that `done` still runs exactly once.
      Dequeued(*state, shard_events);
      if (state->remaining.fetch_sub(1, std::memory_order_acq_rel) == 1) state->Finish();
    }
  }
}

void Engine::DispatchRawBatch(uint64_t lsn, std::shared_ptr<RawBatch> batch) {
  auto state = std::make_shared<BatchState>();
  state->raw = std::move(batch);
  DispatchBatch(lsn, 0, state);
}

// --- commands -------------------------------------------------------------------------------

void Engine::DispatchInstall(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device, DeviceSpec spec,
                             std::shared_ptr<std::unique_ptr<Estimator>> est, std::shared_ptr<const SiteMap> map,
                             int64_t map_revision) {
  Post(device->shard, lsn, [lsn, now_ns, device, spec = std::move(spec), est, map, map_revision](Shard& s) mutable {
    s.SetCurrent(device);
    Shard::Slot& slot = s.Install(device, std::move(spec), std::move(*est), map, map_revision, lsn);
    // The first output carries the install's time.
    slot.pipeline->FlushAll(now_ns, nullptr);
    slot.pipeline->Publish();
  });
}

void Engine::DispatchRebind(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device, DeviceSpec spec,
                            std::shared_ptr<std::unique_ptr<Estimator>> est, std::shared_ptr<const SiteMap> map,
                            int64_t map_revision, bool keep_pose) {
  Post(device->shard, lsn, [now_ns, device, spec = std::move(spec), est, map, map_revision, keep_pose](Shard& s) mutable {
    s.SetCurrent(device);
    DevicePipeline* p = s.Find(device.get());
    if (p == nullptr) return;
    p->Rebind(std::move(spec), std::move(*est), map, map_revision, keep_pose, now_ns);
    p->Publish();
    s.Touched(device.get());
  });
}

void Engine::DispatchRemove(uint64_t lsn, std::shared_ptr<Device> device) {
  Post(device->shard, lsn, [device](Shard& s) { s.Remove(device.get()); });
}

void Engine::DispatchSetPose(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device,
                             std::optional<int64_t> t_ns, Vec3 pose, Mat3 cov, std::shared_ptr<PoseDone> done) {
  const bool posted = Post(device->shard, lsn, [now_ns, device, t_ns, pose, cov, done](Shard& s) {
    s.SetCurrent(device);
    DevicePipeline* p = s.Find(device.get());
    if (p == nullptr) {
      if (done) (*done)(Status::NotFound("device '" + device->id + "' was deleted"));
      return;
    }
    Status st = p->SetPose(t_ns, pose, cov, now_ns);
    p->Publish();
    s.Touched(device.get());
    if (!done) return;
    if (!st.ok())
      (*done)(st);
    else
      (*done)(device->latest());
  });
  if (!posted && done) (*done)(Status::Unavailable("server is shutting down"));
}

void Engine::DispatchReset(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device, const ResetOptions& opts,
                           std::shared_ptr<PoseDone> done) {
  const bool posted = Post(device->shard, lsn, [now_ns, device, opts, done](Shard& s) {
    s.SetCurrent(device);
    DevicePipeline* p = s.Find(device.get());
    if (p == nullptr) {
      if (done) (*done)(Status::NotFound("device '" + device->id + "' was deleted"));
      return;
    }
    p->Reset(now_ns, opts);
    p->Publish();
    s.Touched(device.get());
    if (done) (*done)(device->latest());
  });
  if (!posted && done) (*done)(Status::Unavailable("server is shutting down"));
}

void Engine::DispatchFlush(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device) {
  Post(device->shard, lsn, [now_ns, device](Shard& s) {
    s.SetCurrent(device);
    DevicePipeline* p = s.Find(device.get());
    if (p == nullptr) return;
    p->FlushAll(now_ns, nullptr);
    p->Publish();
    s.FlushDone(device.get());
  });
}

void Engine::DispatchQuarantine(uint64_t lsn, std::shared_ptr<Device> device, std::string why) {
  Post(device->shard, lsn, [device, why = std::move(why)](Shard& s) {
    DevicePipeline* p = s.Find(device.get());
    if (p == nullptr) return;
    p->Quarantine(why);
    p->Publish();
    s.Touched(device.get());
  });
}

void Engine::DispatchFlushAll(uint64_t lsn, int64_t now_ns, std::function<bool(const Device*)> include) {
  auto inc = std::make_shared<std::function<bool(const Device*)>>(std::move(include));
  for (size_t k = 0; k < shards_.size(); ++k)
    Post(static_cast<int>(k), lsn, [now_ns, inc](Shard& s) {
      for (const Device* d : s.AllDevices()) {
        DevicePipeline* p = s.Find(d);
        if (!p->has_buffered() || (*inc && !(*inc)(d))) continue;
        s.SetCurrent(s.FindSlot(d)->device);
        p->FlushAll(now_ns, nullptr);
        p->Publish();
        s.FlushDone(d);
      }
    });
}

namespace {

store::v1::DeviceCommand* NewCommand(store::v1::LogRecord* r, const std::string& device) {
  auto* c = r->add_commands();
  c->set_device(device);
  return c;
}

}  // namespace

Status Engine::InstallDevice(std::shared_ptr<Device> device, DeviceSpec spec, std::unique_ptr<Estimator> estimator,
                             std::shared_ptr<const SiteMap> map, int64_t map_revision, CatalogWrites catalog) {
  if (stopped_.load()) return Status::Unavailable("server is shutting down");
  const int64_t now = WallNowNs();
  store::v1::LogRecord rec;
  auto* c = NewCommand(&rec, device->name);
  convert::DeviceSpecToProto(spec, c->mutable_install()->mutable_spec());
  c->mutable_install()->set_map_revision(map_revision);
  CommitLog::Entry e;
  e.record = SerializeRecord(rec, now);
  auto est = std::make_shared<std::unique_ptr<Estimator>>(std::move(estimator));
  e.done = [this, device, spec, est, map, map_revision, now](Status st, uint64_t lsn) {
    if (st.ok()) DispatchInstall(lsn, now, device, spec, est, map, map_revision);
  };
  // The catalog's device record holds the install's LSN, known only on the commit thread.
  if (catalog) e.prepare = [catalog](uint64_t lsn, WriteSet* w) { catalog(lsn, w); };
  return log_->AppendAndWait(std::move(e));
}

Status Engine::RebindDevices(std::vector<Rebind> rebinds, std::shared_ptr<const SiteMap> map, int64_t map_revision,
                             bool keep_pose, CatalogWrites catalog) {
  if (stopped_.load()) return Status::Unavailable("server is shutting down");
  const int64_t now = WallNowNs();
  store::v1::LogRecord rec;
  for (const auto& r : rebinds) {
    auto* c = NewCommand(&rec, r.device->name);
    convert::DeviceSpecToProto(r.spec, c->mutable_rebind()->mutable_spec());
    c->mutable_rebind()->set_map_revision(map_revision);
    c->mutable_rebind()->set_keep_pose(keep_pose);
  }
  CommitLog::Entry e;
  if (!rebinds.empty()) e.record = SerializeRecord(rec, now);
  auto shared = std::make_shared<std::vector<Rebind>>(std::move(rebinds));
  e.done = [this, shared, map, map_revision, keep_pose, now](Status st, uint64_t lsn) {
    if (!st.ok()) return;
    for (auto& r : *shared)
      DispatchRebind(lsn, now, r.device, r.spec, std::make_shared<std::unique_ptr<Estimator>>(std::move(r.estimator)),
                     map, map_revision, keep_pose);
  };
  if (catalog) e.prepare = [catalog](uint64_t lsn, WriteSet* w) { catalog(lsn, w); };
  return log_->AppendAndWait(std::move(e));
}

Status Engine::RemoveDevices(std::vector<std::shared_ptr<Device>> devices, CatalogWrites catalog) {
  const int64_t now = WallNowNs();
  store::v1::LogRecord rec;
  for (const auto& d : devices) NewCommand(&rec, d->name)->mutable_remove();
  CommitLog::Entry e;
  if (!devices.empty()) e.record = SerializeRecord(rec, now);
  e.done = [this, devices](Status st, uint64_t lsn) {
    if (!st.ok()) return;
    for (const auto& d : devices) DispatchRemove(lsn, d);
  };
  if (catalog) e.prepare = [catalog](uint64_t lsn, WriteSet* w) { catalog(lsn, w); };
  return log_->AppendAndWait(std::move(e));
}

Status Engine::WriteCatalog(CatalogWrites catalog) {
  CommitLog::Entry e;
  e.prepare = [catalog](uint64_t lsn, WriteSet* w) { catalog(lsn, w); };
  return log_->AppendAndWait(std::move(e));
}

void Engine::SetPose(std::shared_ptr<Device> device, std::optional<int64_t> t_ns, const Vec3& pose, const Mat3& cov,
                     PoseDone done) {
  auto d = std::make_shared<PoseDone>(std::move(done));
  if (stopped_.load()) {
    (*d)(Status::Unavailable("server is shutting down"));
    return;
  }
  const int64_t now = WallNowNs();
  store::v1::LogRecord rec;
  auto* c = NewCommand(&rec, device->name)->mutable_set_pose();
  c->set_has_time(t_ns.has_value());
  c->set_t_ns(t_ns.value_or(0));
  for (int i = 0; i < 3; ++i) c->add_pose(pose(i));
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) c->add_cov(cov(i, j));
  CommitLog::Entry e;
  e.record = SerializeRecord(rec, now);
  e.done = [this, device, t_ns, pose, cov, d, now](Status st, uint64_t lsn) {
    if (!st.ok()) {
      (*d)(Status::Unavailable("the event log cannot be written: " + st.message()));
      return;
    }
    DispatchSetPose(lsn, now, device, t_ns, pose, cov, d);
  };
  log_->Append(std::move(e));
}

void Engine::ResetDevice(std::shared_ptr<Device> device, const ResetOptions& opts, PoseDone done) {
  auto d = std::make_shared<PoseDone>(std::move(done));
  if (stopped_.load()) {
    (*d)(Status::Unavailable("server is shutting down"));
    return;
  }
  const int64_t now = WallNowNs();
  store::v1::LogRecord rec;
  auto* r = NewCommand(&rec, device->name)->mutable_reset();
  r->set_reset_sequence(opts.reset_sequence);
  r->set_keep_pose(opts.keep_pose);
  r->set_pose_t_ns(opts.pose_t_ns);
  CommitLog::Entry e;
  e.record = SerializeRecord(rec, now);
  e.done = [this, device, d, now, opts](Status st, uint64_t lsn) {
    if (!st.ok()) {
      (*d)(Status::Unavailable("the event log cannot be written: " + st.message()));
      return;
    }
    DispatchReset(lsn, now, device, opts, d);
  };
  log_->Append(std::move(e));
}

void Engine::RequestFlush(std::shared_ptr<Device> device) {
  const int64_t now = WallNowNs();
  store::v1::LogRecord rec;
  NewCommand(&rec, device->name)->mutable_flush();
  CommitLog::Entry e;
  e.record = SerializeRecord(rec, now);
  e.done = [this, device, now](Status st, uint64_t lsn) {
    if (st.ok()) {
      DispatchFlush(lsn, now, device);
    } else {
      // Not logged: try again at the next idle check.
      Post(device->shard, 0, [device](Shard& s) {
        if (Shard::Slot* slot = s.FindSlot(device.get())) slot->flush_requested = false;
      });
    }
  };
  log_->Append(std::move(e));
}

void Engine::Barrier(std::shared_ptr<Device> device, std::function<void()> done) {
  auto d = std::make_shared<std::function<void()>>(std::move(done));
  if (!Post(device->shard, 0, [d](Shard&) { (*d)(); })) (*d)();
}

void Engine::BarrierAll() {
  std::vector<std::promise<void>> done(shards_.size());
  std::vector<std::future<void>> f;
  for (size_t k = 0; k < shards_.size(); ++k) {
    f.push_back(done[k].get_future());
    auto* p = &done[k];
    if (!shards_[k]->Post(0, [p](Shard&) { p->set_value(); })) p->set_value();
  }
  for (auto& x : f) x.wait();
}

// --- recovery --------------------------------------------------------------------------------

std::future<Status> Engine::RestoreDevice(std::shared_ptr<Device> device, DeviceSpec spec,
                                          std::unique_ptr<Estimator> estimator, std::shared_ptr<const SiteMap> map,
                                          std::shared_ptr<const store::v1::DeviceSnapshot> snapshot) {
  auto p = std::make_shared<std::promise<Status>>();
  auto f = p->get_future();
  auto est = std::make_shared<std::unique_ptr<Estimator>>(std::move(estimator));
  auto sp = std::make_shared<DeviceSpec>(std::move(spec));
  const bool posted = Post(device->shard, 0, [p, device, sp, est, map, snapshot](Shard& s) {
    Shard::Slot& slot = s.Install(device, *sp, std::move(*est), map, snapshot->map_revision(), snapshot->install_lsn());
    Status st = slot.pipeline->Load(*snapshot);
    if (!st.ok()) {
      s.Remove(device.get());
      p->set_value(Status::Internal("snapshot of device '" + device->name + "': " + st.message()));
      return;
    }
    slot.history_persisted = snapshot->history_end();
    slot.pipeline->Publish();
    s.Touched(device.get());
    p->set_value(Status::Ok());
  });
  if (!posted) p->set_value(Status::Unavailable("server is shutting down"));
  return f;
}

// --- snapshots -------------------------------------------------------------------------------

namespace {
double ThreadCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}
}  // namespace

Status Engine::SnapshotNow() {
  if (store_ == nullptr) return Status::Ok();
  MutexLock round(&snap_mu_);
  const auto t0 = std::chrono::steady_clock::now();
  // Every shard serializes its devices one small chunk per task (ingest runs between tasks);
  // this thread writes the chunks, so no shard ever waits on the store.
  struct ShardRound {
    bool started = false, finished = false;
    uint64_t first_lsn = 0;
    std::vector<const Device*> todo;
    size_t next = 0;
  };
  struct Chunk {
    WriteSet writes;
    Shard::HistoryUndo undo;
    size_t devices = 0;
    uint64_t bytes = 0;
    double ms = 0, cpu_ms = 0;
  };
  std::vector<ShardRound> rounds(shards_.size());
  const size_t max_devices = std::max<size_t>(1, options_.snapshot_chunk);
  const uint64_t max_bytes = std::max<uint64_t>(1, options_.snapshot_chunk_bytes);
  SnapshotStats add;
  Status st;
  while (st.ok()) {
    std::vector<std::pair<size_t, std::future<std::unique_ptr<Chunk>>>> pending;
    for (size_t k = 0; k < shards_.size(); ++k) {
      ShardRound* r = &rounds[k];
      if (r->finished) continue;
      auto p = std::make_shared<std::promise<std::unique_ptr<Chunk>>>();
      pending.emplace_back(k, p->get_future());
      if (!Post(static_cast<int>(k), 0, [r, p, max_devices, max_bytes](Shard& s) {
            const auto c0 = std::chrono::steady_clock::now();
            const double cpu0 = ThreadCpuMs();
            if (!r->started) {
              r->started = true;
              r->todo = s.AllDevices();
              r->first_lsn = s.applied_lsn();
            }
            auto c = std::make_unique<Chunk>();
            c->devices = s.SnapshotInto(r->todo, &r->next, max_devices, max_bytes, &c->writes, &c->bytes, &c->undo);
            r->finished = r->next >= r->todo.size();
            c->ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - c0).count();
            c->cpu_ms = ThreadCpuMs() - cpu0;
            p->set_value(std::move(c));
          }))
        p->set_value(nullptr);
    }
    if (pending.empty()) break;
    for (auto& [k, f] : pending) {
      std::unique_ptr<Chunk> c = f.get();
      if (c == nullptr) {
        if (st.ok()) st = Status::Unavailable("snapshot: server is shutting down");
        continue;
      }
      add.devices += c->devices;
      add.bytes += c->bytes;
      add.max_chunk_ms = std::max(add.max_chunk_ms, c->ms);
      add.max_chunk_cpu_ms = std::max(add.max_chunk_cpu_ms, c->cpu_ms);
      if (c->writes.empty()) continue;
      Status w = st.ok() ? store_->Write(c->writes, false) : st;
      if (!w.ok()) {
        if (st.ok()) st = w;
        auto undo = std::make_shared<Shard::HistoryUndo>(std::move(c->undo));
        (void)Post(static_cast<int>(k), 0, [undo](Shard& s) { s.UndoHistory(*undo); });
      }
    }
  }
  uint64_t truncate_to = UINT64_MAX;
  for (auto& r : rounds) truncate_to = std::min(truncate_to, r.first_lsn);
  if (st.ok()) st = store_->SyncWal();
  // Every device now has a snapshot at or after truncate_to: the log up to it is not needed.
  if (st.ok() && truncate_to != UINT64_MAX && truncate_to > 0) {
    WriteSet w;
    Store::AddTruncateLog(truncate_to, &w);
    st = store_->Write(w, true);
  }
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  MutexLock l(&stats_mu_);
  ++snap_stats_.rounds;
  snap_stats_.devices = add.devices;
  snap_stats_.bytes = add.bytes;
  if (st.ok() && truncate_to != UINT64_MAX) snap_stats_.truncated_to = truncate_to;
  snap_stats_.last_round_ms = ms;
  snap_stats_.max_chunk_ms = std::max(snap_stats_.max_chunk_ms, add.max_chunk_ms);
  snap_stats_.max_chunk_cpu_ms = std::max(snap_stats_.max_chunk_cpu_ms, add.max_chunk_cpu_ms);
  if (!st.ok()) spdlog::error("snapshot: round failed: {}", st.ToString());
  return st;
}

Engine::SnapshotStats Engine::snapshot_stats() const {
  MutexLock l(&stats_mu_);
  return snap_stats_;
}

void Engine::StartSnapshots() {
  if (store_ == nullptr || options_.snapshot_interval.count() <= 0 || snap_thread_.joinable()) return;
  snap_thread_ = std::thread([this] { SnapshotLoop(); });
}

void Engine::SnapshotLoop() {
  while (true) {
    {
      UniqueLock l(&stats_mu_);
      if (l.WaitFor(snap_cv_, options_.snapshot_interval, [&]() LOCD_REQUIRES(stats_mu_) { return snap_stop_; })) return;
    }
    (void)SnapshotNow();
  }
}

void Engine::StopShards() {
  for (auto& s : shards_) s->RequestStop();
  for (size_t k = 0; k < shards_.size(); ++k) {
    if (shards_[k]->JoinFor(std::chrono::duration_cast<std::chrono::milliseconds>(options_.stall_budget))) continue;
    abandoned_shards_.fetch_add(1);
    spdlog::error("shutdown: worker {} is stuck in a task and was abandoned", k);
  }
  {
    MutexLock s(&stats_mu_);
    watchdog_stop_ = true;
  }
  watchdog_cv_.notify_all();
  if (watchdog_.joinable()) watchdog_.join();
}

void Engine::Stop() {
  MutexLock l(&stop_mu_);
  if (stopped_.exchange(true)) return;
  if (snap_thread_.joinable()) {
    {
      MutexLock s(&stats_mu_);
      snap_stop_ = true;
    }
    snap_cv_.notify_all();
    snap_thread_.join();
  }
  if (!OwnWritesAllowed()) {
    // A start that failed before recovery finished: leave the store exactly as it was.
    spdlog::warn("shutdown: the stored state was not (fully) recovered; no final flush or snapshot written");
    StopShards();
    return;
  }
  if (stalled_shards_.load() > 0) {
    // A worker is stuck: nothing that waits for every shard can finish. The log holds every
    // acknowledged change; the next start replays it.
    spdlog::error("shutdown: a worker is stuck; no final flush or snapshot written (the log is replayed at start)");
    StopShards();
    return;
  }
  // Apply whatever is buffered — as a logged command, so a replay does the same.
  const int64_t now = WallNowNs();
  store::v1::LogRecord rec;
  rec.mutable_flush_all();
  CommitLog::Entry e;
  e.record = SerializeRecord(rec, now);
  e.done = [this, now](Status st, uint64_t lsn) {
    if (st.ok()) DispatchFlushAll(lsn, now);
  };
  (void)log_->AppendAndWait(std::move(e));
  BarrierAll();
  if (store_ != nullptr) {
    Status st = SnapshotNow();
    if (st.ok())
      spdlog::info("shutdown: snapshot of {} devices written", snapshot_stats().devices);
  }
  StopShards();
}

}  // namespace locd::server
