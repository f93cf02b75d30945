// Fan-out of pose updates and zone events to Watch subscribers, with per-subscriber
// backpressure that never reaches the producers.
//
// Poses are pulled, not pushed. A producer (shard worker) records a device's latest pose in the
// site's SiteFeed — one slot per device, a version and a bounded log of changes — in O(1),
// whatever the number of subscribers, and wakes only the subscribers that are idle (waiting for
// a change). A subscriber with a write in flight (a slow or stalled client) is not touched at
// all: when its write completes it collects what changed since its cursor, newest pose per
// device only (conflation before any serializing), counting the updates it skipped. Each
// published pose is serialized at most once for all subscribers (PoseUpdate::Wire).
//
// Zone events are never conflated: each subscriber keeps a bounded FIFO (oldest dropped and
// counted when full); producers append in O(1). Exactly one write is in flight per subscriber.
// A per-device rate limit defers a pose until it is due; the WatchTimer thread wakes the
// subscriber then, and it also performs the wake-ups the producers ask for, so no producer ever
// starts a network write.
//
// Thread safety: all classes are thread-safe. Lock order: WatchSubscriber::mu_ before
// SiteFeed::mu_; WatchHub::mu_ is never held while calling into a subscriber or a feed;
// WatchSubscriber::mu_ is never held while calling the writer.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <queue>
#include <string>
#include <thread>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "core/common/status.h"
#include "server/device.h"
#include "server/quota.h"

namespace locd::server {

using SteadyTime = std::chrono::steady_clock::time_point;

struct WatchFilter {
  std::unordered_set<std::string> devices;  // device ids; empty = all
  std::unordered_set<std::string> zones;    // zone ids; empty = all
  double max_rate_hz = 0;                   // 0 = unlimited
  bool zone_events_only = false;
};

// One published pose, shared by every subscriber of the site.
struct PoseUpdate {
  explicit PoseUpdate(std::shared_ptr<const PoseSnapshot> p) : pose(std::move(p)) {}
  std::shared_ptr<const PoseSnapshot> pose;
  // The writer's encoding of `pose`, computed once by the first writer that needs it.
  template <class Encode>
  const std::string& Wire(Encode&& encode) const {
    std::call_once(wire_once_, [&] { wire_ = encode(*pose); });
    return wire_;
  }
  // The same for the HTTP API's JSON encoding (SSE, server/http_api.cc).
  template <class Encode>
  const std::string& Json(Encode&& encode) const {
    std::call_once(json_once_, [&] { json_ = encode(*pose); });
    return json_;
  }

 private:
  mutable std::once_flag wire_once_;
  mutable std::string wire_;
  mutable std::once_flag json_once_;
  mutable std::string json_;
};

// One item to write.
struct WatchItem {
  std::shared_ptr<const PoseUpdate> update;  // set for a pose update
  std::shared_ptr<const PoseSnapshot> pose;  // == update->pose
  std::optional<ZoneEventRecord> zone_event;  // set for a zone event
  bool conflated = false;
  uint64_t conflated_total = 0;
  uint64_t zone_events_dropped_total = 0;
};

// Implemented by the gRPC reactor (server/watch_service.cc) and the SSE stream (server/http_api.cc).
class WatchWriter {
 public:
  virtual ~WatchWriter() = default;
  // Starts writing `item` (exactly one in flight); the reactor calls
  // WatchSubscriber::OnWriteDone when it completes.
  virtual void Write(WatchItem item) = 0;
  // Finishes the RPC. Called at most once, with no write in flight.
  virtual void Finish(Status status) = 0;
};

class WatchTimer;
class WatchSubscriber;

// The latest pose of every device of one site that published while it had subscribers, and a
// bounded log of changes. Thread-safe.
class SiteFeed {
 public:
  SiteFeed() = default;
  SiteFeed(const SiteFeed&) = delete;
  SiteFeed& operator=(const SiteFeed&) = delete;

  // Producer: `pose` becomes the latest of its device. Appends the subscribers that were
  // waiting for a change to *wake (and forgets them).
  void Publish(std::shared_ptr<const PoseSnapshot> pose, std::vector<std::weak_ptr<WatchSubscriber>>* wake);

  struct Change {
    uint32_t slot;
    std::shared_ptr<const PoseUpdate> update;
    uint64_t changes;  // publications of this slot so far
  };
  // Consumer: appends to *out the latest update of every slot changed after *cursor and moves
  // *cursor to now. If nothing changed and `waiter` is set, registers it to be woken by the
  // next Publish (atomically with the check, so no wake-up is lost).
  void Collect(uint64_t* cursor, std::vector<Change>* out, const std::weak_ptr<WatchSubscriber>* waiter);
  // The current position (a new subscriber's cursor).
  uint64_t seq() const;
  // The slot of a device (created empty if it never published) and its publications so far.
  uint32_t SlotOf(const std::string& device_name, uint64_t* changes);

 private:
  static constexpr size_t kLog = 4096;  // changes kept; a cursor further behind rescans the slots
  struct Slot {
    std::shared_ptr<const PoseUpdate> latest;
    uint64_t version = 0;  // seq of its last change
    uint64_t changes = 0;
  };
  mutable std::mutex mu_;
  // Protected by mu_.
  std::unordered_map<std::string, uint32_t> slot_of_;  // device name -> slot
  std::vector<Slot> slots_;
  std::vector<std::pair<uint64_t, uint32_t>> log_ = std::vector<std::pair<uint64_t, uint32_t>>(kLog);
  uint64_t seq_ = 0;
  std::vector<std::weak_ptr<WatchSubscriber>> waiters_;
};

struct WatchQueueStats {
  size_t pending_poses = 0;
  size_t pending_zone_events = 0;
  uint64_t written = 0;
  uint64_t conflated_total = 0;
  uint64_t zone_events_dropped_total = 0;
};

class WatchSubscriber : public std::enable_shared_from_this<WatchSubscriber> {
 public:
  // `usage` (may be null): its max_watch_updates_per_s budget paces pose writes.
  WatchSubscriber(std::string site_name, WatchFilter filter, size_t max_zone_events,
                  std::shared_ptr<SiteFeed> feed, WatchTimer* timer, std::shared_ptr<TenantUsage> usage);
  WatchSubscriber(const WatchSubscriber&) = delete;
  WatchSubscriber& operator=(const WatchSubscriber&) = delete;

  const std::string& site_name() const { return site_name_; }

  // Before Attach: queues `pose` as an initial update (send_initial).
  void Seed(const std::shared_ptr<const PoseSnapshot>& pose);
  // Producer: filter and enqueue a zone event; wakes the subscriber if it is idle.
  void OfferZoneEvent(const ZoneEventRecord& ev);
  // Producer side: schedules a Pump on the timer thread.
  void Wake();
  // The feed forgot this subscriber as a waiter (it is being woken).
  void ClearWaiting() { waiting_.store(false, std::memory_order_relaxed); }

  // Reactor side.
  void Attach(WatchWriter* writer);
  void Detach();                 // from OnDone: no more calls into the writer
  void OnWriteDone(bool ok);     // the in-flight write completed
  // Ends the stream with `status` as soon as no write is in flight. Idempotent.
  void Close(Status status);
  // Starts the next write if none is in flight and something is due.
  void Pump();
  // Called by the timer when a scheduled wake-up is due.
  void OnTimer();

  // Collects from the feed first, so pending poses and totals are current.
  WatchQueueStats stats();

 private:
  // Per feed slot (device): what is pending and what was seen and sent.
  struct SlotState {
    std::shared_ptr<const PoseUpdate> pending;  // latest pose not yet written (null = none)
    SteadyTime due{};
    bool conflated = false;
    uint64_t changes = 0;  // feed publications of the slot taken so far
    SteadyTime last_sent{};
    bool sent = false;
  };
  SlotState& StateLocked(uint32_t slot);
  bool PassesDevice(const std::string& device_id) const;
  bool PassesPose(const PoseSnapshot& pose) const;
  // Moves what changed in the feed into pending_. With register_waiter, an empty collect leaves
  // the subscriber registered for the next change.
  void CollectLocked(SteadyTime now, bool register_waiter);
  void AddPendingLocked(uint32_t slot, std::shared_ptr<const PoseUpdate> update, uint64_t skipped, SteadyTime now);
  // Takes the next due item; sets *next_due if something is pending but not yet due.
  std::optional<WatchItem> TakeLocked(SteadyTime now, std::optional<SteadyTime>* next_due);

  // Constant after construction.
  const std::string site_name_;
  const WatchFilter filter_;
  const size_t max_zone_events_;
  const std::chrono::nanoseconds min_interval_;
  const std::shared_ptr<SiteFeed> feed_;
  WatchTimer* const timer_;
  const std::shared_ptr<TenantUsage> usage_;

  mutable std::mutex mu_;
  // Protected by mu_.
  WatchWriter* writer_ = nullptr;
  bool writing_ = false;
  bool closing_ = false;
  bool finished_ = false;
  // Registered in the feed for the next change (idle); set under mu_, cleared by the waker.
  std::atomic<bool> waiting_{false};
  Status close_status_;
  uint64_t cursor_ = 0;                          // feed position collected so far
  std::vector<SiteFeed::Change> scratch_;        // one collect's changes
  std::vector<SlotState> slots_;                 // by feed slot (dense, small integers)
  std::deque<uint32_t> order_;                   // slots with a pending pose, in arrival order
  size_t pending_count_ = 0;
  std::deque<ZoneEventRecord> zone_events_;
  uint64_t written_ = 0;
  uint64_t conflated_total_ = 0;
  uint64_t zone_dropped_total_ = 0;
  std::optional<SteadyTime> timer_due_;  // a wake-up is scheduled for this time
};

// A single thread that wakes subscribers whose rate-limited poses become due.
class WatchTimer {
 public:
  WatchTimer();
  ~WatchTimer();  // stops the thread
  WatchTimer(const WatchTimer&) = delete;
  WatchTimer& operator=(const WatchTimer&) = delete;
  void Schedule(SteadyTime when, std::weak_ptr<WatchSubscriber> sub);
  // Pumps every subscriber in `subs` as soon as possible (one lock, one notify).
  void WakeAll(const std::vector<std::weak_ptr<WatchSubscriber>>& subs);

 private:
  void Run();
  struct Item {
    SteadyTime when;
    std::weak_ptr<WatchSubscriber> sub;
    bool operator>(const Item& o) const { return when > o.when; }
  };
  std::mutex mu_;
  std::condition_variable cv_;
  // Protected by mu_.
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> q_;
  bool stop_ = false;
  std::thread thread_;
};

// Receives every zone event of every site, with or without Watch subscribers (the webhooks,
// server/webhooks.h). Called on a shard worker: it must only enqueue, never block or do I/O.
class ZoneEventListener {
 public:
  virtual ~ZoneEventListener() = default;
  virtual void OnZoneEvent(const std::string& site_name, const ZoneEventRecord& ev) = 0;
};

class WatchHub {
 public:
  struct Options {
    size_t max_zone_events = 1024;  // per subscriber
  };
  explicit WatchHub(Options options);
  WatchHub(const WatchHub&) = delete;
  WatchHub& operator=(const WatchHub&) = delete;

  // Creates and registers a subscriber of `site_name`; pose writes are paced by the tenant's
  // max_watch_updates_per_s if `usage` is set.
  std::shared_ptr<WatchSubscriber> Subscribe(const std::string& site_name, WatchFilter filter,
                                             std::shared_ptr<TenantUsage> usage = nullptr);
  void Unsubscribe(const std::shared_ptr<WatchSubscriber>& sub);

  // Returns true iff the site has subscribers (cheap; lets producers skip work).
  bool HasSubscribers(const std::string& site_name) const;
  void PublishPose(const std::string& site_name, const std::shared_ptr<const PoseSnapshot>& pose);
  // To the zone listener (if set) and the site's subscribers.
  void PublishZoneEvent(const std::string& site_name, const ZoneEventRecord& ev);
  // Set once, before events flow (null = none).
  void set_zone_listener(ZoneEventListener* l) { zone_listener_.store(l, std::memory_order_release); }

  // Ends every stream of the site / every stream (shutdown).
  void CloseSite(const std::string& site_name, const Status& status);
  void CloseAll(const Status& status);

  size_t subscriber_count() const;
  // Stats of every subscriber (tests, metrics).
  std::vector<WatchQueueStats> AllStats() const;

 private:
  using List = std::vector<std::shared_ptr<WatchSubscriber>>;
  struct SiteEntry {
    std::shared_ptr<const List> subscribers;  // copy-on-write
    std::shared_ptr<SiteFeed> feed;           // lives while the site has subscribers
  };
  SiteEntry Find(const std::string& site_name) const;

  const Options options_;
  std::atomic<ZoneEventListener*> zone_listener_{nullptr};
  WatchTimer timer_;
  mutable std::mutex mu_;
  // Protected by mu_.
  std::unordered_map<std::string, SiteEntry> by_site_;
};

}  // namespace locd::server
