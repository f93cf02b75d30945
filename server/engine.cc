#include "server/engine.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <deque>
#include <functional>
#include <future>
#include <unordered_map>
#include <unordered_set>

#include "locd/store/v1/store.pb.h"
#include "proto/convert/convert.h"
#include "server/watch_hub.h"

namespace locd::server {
namespace {

int64_t NowUnixNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string SerializeRecord(store::v1::LogRecord& r, int64_t now_ns) {
  r.set_server_ns(now_ns);
  return r.SerializeAsString();
}

std::string HistoryKey(const std::string& device, uint64_t index) { return device + '\0' + Store::LsnKey(index); }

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
    s.sink = std::make_unique<DeviceSink>(device.get(), engine_->hub_, engine_->options_.pipeline.history_capacity);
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

  // Serializes the devices in `devices` (those still installed) into `w`; returns the count.
  size_t SnapshotInto(const std::vector<const Device*>& devices, WriteSet* w, uint64_t* bytes) {
    size_t n = 0;
    for (const Device* d : devices) {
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
        w->Put(WriteSet::kHistory, HistoryKey(d->name, index++), std::move(v));
      }
      const uint64_t cap = engine_->options_.pipeline.history_capacity;
      const uint64_t keep_from = std::max<uint64_t>(snap.history_begin(), end > cap ? end - cap : 0);
      snap.set_history_end(end);
      if (keep_from > 0) w->DeleteRange(WriteSet::kHistory, HistoryKey(d->name, 0), HistoryKey(d->name, keep_from));
      s->history_persisted = end;
      std::string v = snap.SerializeAsString();
      *bytes += v.size();
      w->Put(WriteSet::kSnapshot, d->name, std::move(v));
      ++n;
    }
    return n;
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
        it.task(*this);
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
}

Engine::~Engine() { Stop(); }

int Engine::ShardFor(const std::string& device_name) const {
  return static_cast<int>(std::hash<std::string>{}(device_name) % shards_.size());
}

bool Engine::Post(int shard, uint64_t lsn, std::function<void(Shard&)> task) {
  return shards_[static_cast<size_t>(shard)]->Post(lsn, std::move(task));
}

size_t Engine::device_count() const {
  std::atomic<size_t> n{0};
  std::vector<std::promise<void>> done(shards_.size());
  std::vector<std::future<void>> f;
  for (size_t k = 0; k < shards_.size(); ++k) {
    f.push_back(done[k].get_future());
    auto* p = &done[k];
    if (!shards_[k]->Post(0, [&n, p](Shard& s) {
          n += s.size();
          p->set_value();
        }))
      p->set_value();
  }
  for (auto& x : f) x.wait();
  return n.load();
}

// --- ingest ---------------------------------------------------------------------------------

Status Engine::SubmitBatch(std::shared_ptr<ValidatedBatch> batch, IngestDone done) {
  if (stopped_.load()) return Status::Unavailable("server is shutting down");
  const int64_t n = static_cast<int64_t>(batch->events.size());
  const int64_t queued = queued_events_.load(std::memory_order_relaxed);
  if (n > 0 && queued + n > options_.max_queued_events)
    return Status::ResourceExhausted("ingest queues are full (" + std::to_string(queued) + " events queued, limit " +
                                     std::to_string(options_.max_queued_events) + "); retry later");
  auto state = std::make_shared<BatchState>();
  state->batch = batch;
  state->done = std::move(done);
  state->events = n;
  queued_events_.fetch_add(n, std::memory_order_relaxed);
  if (batch->events.empty() && !batch->flush) {
    // Nothing changes state (every event was a duplicate): no record, just the acks.
    DispatchBatch(0, 0, state);
    return Status::Ok();
  }
  const int64_t now = NowUnixNs();
  store::v1::LogRecord rec;
  ToRecord(*batch, rec.mutable_batch());
  CommitLog::Entry e;
  e.record = SerializeRecord(rec, now);
  e.done = [this, state, now](Status st, uint64_t lsn) {
    if (!st.ok()) {
      queued_events_.fetch_sub(state->events, std::memory_order_relaxed);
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
    queued_events_.fetch_sub(state->events, std::memory_order_relaxed);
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
      for (uint32_t i : evs) {
        if (live) {
          const ValidatedEvent& e = state->batch->events[i];
          Device* dev = devices[e.device].get();
          DevicePipeline* p = shard.Find(dev);
          if (p == nullptr) {
            part.outcome.Reject(dev->id, e.seq, Status::NotFound("device '" + dev->id + "' was deleted"));
            continue;
          }
          p->Offer(e.seq, e.t_ns, e.ev, *state->batch->map, state->batch->map_revision, now_ns, &part.outcome);
        } else {
          const RawBatch::Ev& e = state->raw->events[i];
          DevicePipeline* p = shard.Find(devices[e.device].get());
          if (p == nullptr) continue;
          p->OfferRaw(e.seq, e.t_ns, e.ev, now_ns, &part.outcome);
        }
      }
      for (uint32_t d : devs) {
        const Device* dev = devices[d].get();
        DevicePipeline* p = shard.Find(dev);
        if (p == nullptr) continue;
        if (flush) p->FlushAll(now_ns, &part.outcome);
        p->Publish();
        part.acks.push_back(p->Ack());
        shard.Touched(dev);
      }
      queued_events_.fetch_sub(static_cast<int64_t>(evs.size()), std::memory_order_relaxed);
      if (state->remaining.fetch_sub(1, std::memory_order_acq_rel) == 1) state->Finish();
    };
    if (!Post(static_cast<int>(k), lsn, std::move(task))) {
      // Stopped meanwhile: account for the part so that `done` still runs exactly once.
      queued_events_.fetch_sub(shard_events, std::memory_order_relaxed);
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

void Engine::DispatchReset(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device,
                           std::shared_ptr<PoseDone> done) {
  const bool posted = Post(device->shard, lsn, [now_ns, device, done](Shard& s) {
    DevicePipeline* p = s.Find(device.get());
    if (p == nullptr) {
      if (done) (*done)(Status::NotFound("device '" + device->id + "' was deleted"));
      return;
    }
    p->Reset(now_ns);
    p->Publish();
    s.Touched(device.get());
    if (done) (*done)(device->latest());
  });
  if (!posted && done) (*done)(Status::Unavailable("server is shutting down"));
}

void Engine::DispatchFlush(uint64_t lsn, int64_t now_ns, std::shared_ptr<Device> device) {
  Post(device->shard, lsn, [now_ns, device](Shard& s) {
    DevicePipeline* p = s.Find(device.get());
    if (p == nullptr) return;
    p->FlushAll(now_ns, nullptr);
    p->Publish();
    s.FlushDone(device.get());
  });
}

void Engine::DispatchFlushAll(uint64_t lsn, int64_t now_ns, std::function<bool(const Device*)> include) {
  auto inc = std::make_shared<std::function<bool(const Device*)>>(std::move(include));
  for (size_t k = 0; k < shards_.size(); ++k)
    Post(static_cast<int>(k), lsn, [now_ns, inc](Shard& s) {
      for (const Device* d : s.AllDevices()) {
        DevicePipeline* p = s.Find(d);
        if (!p->has_buffered() || (*inc && !(*inc)(d))) continue;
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
  const int64_t now = NowUnixNs();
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
  const int64_t now = NowUnixNs();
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
  const int64_t now = NowUnixNs();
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
  const int64_t now = NowUnixNs();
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

void Engine::ResetDevice(std::shared_ptr<Device> device, PoseDone done) {
  auto d = std::make_shared<PoseDone>(std::move(done));
  if (stopped_.load()) {
    (*d)(Status::Unavailable("server is shutting down"));
    return;
  }
  const int64_t now = NowUnixNs();
  store::v1::LogRecord rec;
  NewCommand(&rec, device->name)->mutable_reset();
  CommitLog::Entry e;
  e.record = SerializeRecord(rec, now);
  e.done = [this, device, d, now](Status st, uint64_t lsn) {
    if (!st.ok()) {
      (*d)(Status::Unavailable("the event log cannot be written: " + st.message()));
      return;
    }
    DispatchReset(lsn, now, device, d);
  };
  log_->Append(std::move(e));
}

void Engine::RequestFlush(std::shared_ptr<Device> device) {
  const int64_t now = NowUnixNs();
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

Status Engine::RestoreDevice(std::shared_ptr<Device> device, DeviceSpec spec, std::unique_ptr<Estimator> estimator,
                             std::shared_ptr<const SiteMap> map, const store::v1::DeviceSnapshot& snapshot) {
  std::promise<Status> p;
  auto f = p.get_future();
  auto est = std::make_shared<std::unique_ptr<Estimator>>(std::move(estimator));
  const bool posted = Post(device->shard, 0, [&, est](Shard& s) {
    Shard::Slot& slot = s.Install(device, spec, std::move(*est), map, snapshot.map_revision(), snapshot.install_lsn());
    Status st = slot.pipeline->Load(snapshot);
    if (!st.ok()) {
      s.Remove(device.get());
      p.set_value(Status::Internal("snapshot of device '" + device->name + "': " + st.message()));
      return;
    }
    slot.history_persisted = snapshot.history_end();
    slot.pipeline->Publish();
    s.Touched(device.get());
    p.set_value(Status::Ok());
  });
  if (!posted) return Status::Unavailable("server is shutting down");
  return f.get();
}

// --- snapshots -------------------------------------------------------------------------------

Status Engine::SnapshotNow() {
  if (store_ == nullptr) return Status::Ok();
  MutexLock round(&snap_mu_);
  const auto t0 = std::chrono::steady_clock::now();
  struct ShardRound {
    std::promise<void> done;
    Status status;
    uint64_t first_lsn = 0;
    uint64_t devices = 0, bytes = 0;
    double max_chunk_ms = 0;
    std::vector<const Device*> todo;
    size_t next = 0;
  };
  std::vector<ShardRound> rounds(shards_.size());
  std::vector<std::future<void>> futures;
  const size_t chunk = std::max<size_t>(1, options_.snapshot_chunk);
  for (size_t k = 0; k < shards_.size(); ++k) {
    futures.push_back(rounds[k].done.get_future());
    ShardRound* r = &rounds[k];
    // One task per chunk, re-posted behind the shard's queue so ingest runs in between.
    auto step = std::make_shared<std::function<void(Shard&)>>();
    *step = [this, r, chunk, step, k](Shard& s) {
      const auto c0 = std::chrono::steady_clock::now();
      if (r->next == 0 && r->todo.empty()) {
        r->todo = s.AllDevices();
        r->first_lsn = s.applied_lsn();
      }
      const size_t end = std::min(r->todo.size(), r->next + chunk);
      std::vector<const Device*> part(r->todo.begin() + static_cast<std::ptrdiff_t>(r->next),
                                      r->todo.begin() + static_cast<std::ptrdiff_t>(end));
      r->next = end;
      WriteSet w;
      r->devices += s.SnapshotInto(part, &w, &r->bytes);
      if (!w.empty()) {
        Status st = store_->Write(w, false);
        if (!st.ok() && r->status.ok()) r->status = st;
      }
      r->max_chunk_ms = std::max(
          r->max_chunk_ms, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - c0).count());
      if (r->next >= r->todo.size() || !r->status.ok()) {
        r->done.set_value();
        return;
      }
      if (!Post(static_cast<int>(k), 0, *step)) r->done.set_value();
    };
    if (!Post(static_cast<int>(k), 0, *step)) r->done.set_value();
  }
  for (auto& f : futures) f.wait();
  SnapshotStats add;
  Status st;
  uint64_t truncate_to = UINT64_MAX;
  for (auto& r : rounds) {
    if (!r.status.ok() && st.ok()) st = r.status;
    truncate_to = std::min(truncate_to, r.first_lsn);
    add.devices += r.devices;
    add.bytes += r.bytes;
    add.max_chunk_ms = std::max(add.max_chunk_ms, r.max_chunk_ms);
  }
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
    BarrierAll();
    for (auto& s : shards_) s->RequestStop();
    for (auto& s : shards_) s->Join();
    return;
  }
  // Apply whatever is buffered — as a logged command, so a replay does the same.
  const int64_t now = NowUnixNs();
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
  for (auto& s : shards_) s->RequestStop();
  for (auto& s : shards_) s->Join();
}

}  // namespace locd::server
