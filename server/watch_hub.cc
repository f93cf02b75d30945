#include "server/watch_hub.h"

#include <algorithm>

namespace locd::server {

// --- SiteFeed ---------------------------------------------------------------------------------

void SiteFeed::Publish(std::shared_ptr<const PoseSnapshot> pose, std::vector<std::weak_ptr<WatchSubscriber>>* wake) {
  auto update = std::make_shared<const PoseUpdate>(std::move(pose));
  std::lock_guard<std::mutex> l(mu_);
  auto [it, inserted] = slot_of_.try_emplace(update->pose->device_name, static_cast<uint32_t>(slots_.size()));
  if (inserted) slots_.emplace_back();
  Slot& slot = slots_[it->second];
  slot.latest = std::move(update);
  slot.version = ++seq_;
  ++slot.changes;
  log_[seq_ % kLog] = {seq_, it->second};
  if (!waiters_.empty()) {
    wake->insert(wake->end(), waiters_.begin(), waiters_.end());
    waiters_.clear();
  }
}

void SiteFeed::Collect(uint64_t* cursor, std::vector<Change>* out, const std::weak_ptr<WatchSubscriber>* waiter) {
  std::lock_guard<std::mutex> l(mu_);
  if (*cursor >= seq_) {
    if (waiter != nullptr) waiters_.push_back(*waiter);
    return;
  }
  if (seq_ - *cursor <= kLog) {
    // Only the log entry that is a slot's latest change counts: one update per device.
    for (uint64_t s = *cursor + 1; s <= seq_; ++s) {
      const auto& [seq, index] = log_[s % kLog];
      const Slot& slot = slots_[index];
      if (slot.version == seq) out->push_back({index, slot.latest, slot.changes});
    }
  } else {
    for (uint32_t i = 0; i < slots_.size(); ++i)
      if (slots_[i].version > *cursor) out->push_back({i, slots_[i].latest, slots_[i].changes});
  }
  *cursor = seq_;
}

uint64_t SiteFeed::seq() const {
  std::lock_guard<std::mutex> l(mu_);
  return seq_;
}

uint32_t SiteFeed::SlotOf(const std::string& device_name, uint64_t* changes) {
  std::lock_guard<std::mutex> l(mu_);
  auto [it, inserted] = slot_of_.try_emplace(device_name, static_cast<uint32_t>(slots_.size()));
  if (inserted) slots_.emplace_back();
  *changes = slots_[it->second].changes;
  return it->second;
}

// --- WatchSubscriber --------------------------------------------------------------------------

WatchSubscriber::WatchSubscriber(std::string site_name, WatchFilter filter, size_t max_zone_events,
                                 std::shared_ptr<SiteFeed> feed, WatchTimer* timer,
                                 std::shared_ptr<TenantUsage> usage)
    : site_name_(std::move(site_name)),
      filter_(std::move(filter)),
      max_zone_events_(max_zone_events),
      min_interval_(filter_.max_rate_hz > 0
                        ? std::chrono::nanoseconds(static_cast<int64_t>(1e9 / filter_.max_rate_hz))
                        : std::chrono::nanoseconds(0)),
      feed_(std::move(feed)),
      timer_(timer),
      usage_(std::move(usage)),
      cursor_(feed_->seq()) {}

bool WatchSubscriber::PassesDevice(const std::string& device_id) const {
  return filter_.devices.empty() || filter_.devices.count(device_id) > 0;
}

bool WatchSubscriber::PassesPose(const PoseSnapshot& pose) const {
  if (filter_.zone_events_only || !PassesDevice(pose.device_id)) return false;
  if (filter_.zones.empty()) return true;
  for (const auto& z : pose.zones)
    if (filter_.zones.count(z)) return true;
  return false;
}

WatchSubscriber::SlotState& WatchSubscriber::StateLocked(uint32_t slot) {
  if (slot >= slots_.size()) slots_.resize(slot + 1);
  return slots_[slot];
}

void WatchSubscriber::AddPendingLocked(uint32_t slot, std::shared_ptr<const PoseUpdate> update, uint64_t skipped,
                                       SteadyTime now) {
  SlotState& st = StateLocked(slot);
  if (st.pending) {
    if (st.pending == update) return;
    // Replaced while it was already due: the subscriber was too slow (conflation). Replaced
    // while waiting for the rate limit: expected, not flagged.
    if (now >= st.due) {
      st.conflated = true;
      conflated_total_ += 1 + skipped;
    }
    st.pending = std::move(update);
    return;
  }
  st.pending = std::move(update);
  st.due = (!st.sent || min_interval_.count() == 0) ? now : st.last_sent + min_interval_;
  // Updates published while a write was in flight and never collected: conflated away.
  st.conflated = skipped > 0 && now >= st.due;
  if (st.conflated) conflated_total_ += skipped;
  ++pending_count_;
  order_.push_back(slot);
}

void WatchSubscriber::Seed(const std::shared_ptr<const PoseSnapshot>& pose) {
  if (!pose || !PassesPose(*pose)) return;
  uint64_t changes = 0;
  const uint32_t slot = feed_->SlotOf(pose->device_name, &changes);
  std::lock_guard<std::mutex> l(mu_);
  SlotState& st = StateLocked(slot);
  st.changes = std::max(st.changes, changes);
  AddPendingLocked(slot, std::make_shared<const PoseUpdate>(pose), 0, std::chrono::steady_clock::now());
}

void WatchSubscriber::CollectLocked(SteadyTime now, bool register_waiter) {
  if (closing_ || finished_) return;
  scratch_.clear();
  const bool want = register_waiter && !waiting_.load(std::memory_order_relaxed);
  std::weak_ptr<WatchSubscriber> self;
  if (want) {
    self = weak_from_this();
    waiting_.store(true, std::memory_order_relaxed);  // before the feed can wake it
  }
  feed_->Collect(&cursor_, &scratch_, want ? &self : nullptr);
  if (want && !scratch_.empty()) waiting_.store(false, std::memory_order_relaxed);  // not registered
  for (SiteFeed::Change& c : scratch_) {
    SlotState& st = StateLocked(c.slot);
    const uint64_t skipped = c.changes > st.changes + 1 ? c.changes - st.changes - 1 : 0;
    st.changes = c.changes;
    if (!PassesPose(*c.update->pose)) continue;
    AddPendingLocked(c.slot, std::move(c.update), skipped, now);
  }
  scratch_.clear();
}

void WatchSubscriber::Wake() { timer_->Schedule(SteadyTime{}, weak_from_this()); }

void WatchSubscriber::OfferZoneEvent(const ZoneEventRecord& ev) {
  if (!PassesDevice(ev.device_id)) return;
  if (!filter_.zones.empty() && !filter_.zones.count(ev.zone)) return;
  {
    std::lock_guard<std::mutex> l(mu_);
    if (closing_ || finished_) return;
    if (zone_events_.size() >= max_zone_events_) {
      zone_events_.pop_front();
      ++zone_dropped_total_;
    }
    zone_events_.push_back(ev);
    if (writing_ || writer_ == nullptr) return;
  }
  Wake();
}

std::optional<WatchItem> WatchSubscriber::TakeLocked(SteadyTime now, std::optional<SteadyTime>* next_due) {
  if (!zone_events_.empty()) {
    WatchItem item;
    item.zone_event = std::move(zone_events_.front());
    zone_events_.pop_front();
    item.conflated_total = conflated_total_;
    item.zone_events_dropped_total = zone_dropped_total_;
    return item;
  }
  for (auto it = order_.begin(); it != order_.end(); ++it) {
    SlotState& st = slots_[*it];
    if (st.due > now) {
      if (!*next_due || st.due < **next_due) *next_due = st.due;
      continue;
    }
    WatchItem item;
    item.update = std::move(st.pending);
    item.pose = item.update->pose;
    item.conflated = st.conflated;
    item.conflated_total = conflated_total_;
    item.zone_events_dropped_total = zone_dropped_total_;
    if (min_interval_.count() > 0) {
      st.last_sent = now;
      st.sent = true;
    }
    --pending_count_;
    order_.erase(it);
    return item;
  }
  return std::nullopt;
}

void WatchSubscriber::Pump() {
  std::unique_lock<std::mutex> l(mu_);
  if (writer_ == nullptr || writing_ || finished_) return;
  if (closing_) {
    finished_ = true;
    WatchWriter* w = writer_;
    Status st = close_status_;
    l.unlock();
    w->Finish(st);
    return;
  }
  const SteadyTime now = std::chrono::steady_clock::now();
  CollectLocked(now, /*register_waiter=*/false);
  // The tenant's delivery budget: without a token, poses keep conflating until one is there.
  bool token = false;
  if (usage_ != nullptr && zone_events_.empty() && pending_count_ > 0) {
    std::chrono::nanoseconds retry{0};
    if (!usage_->TakeWatchToken(&retry)) {
      const SteadyTime when = now + retry;
      if (!timer_due_ || when < *timer_due_) {
        timer_due_ = when;
        l.unlock();
        timer_->Schedule(when, weak_from_this());
      }
      return;
    }
    token = true;
  }
  std::optional<SteadyTime> next_due;
  auto item = TakeLocked(now, &next_due);
  if (!item && zone_events_.empty()) {
    // Nothing due: wait for the feed (registered atomically with an empty collect; anything
    // that arrived meanwhile is taken now instead).
    CollectLocked(now, /*register_waiter=*/true);
    item = TakeLocked(now, &next_due);
  }
  if (token && (!item || !item->update)) usage_->RefundWatchToken();
  if (!item) {
    if (next_due && (!timer_due_ || *next_due < *timer_due_)) {
      timer_due_ = next_due;
      l.unlock();
      timer_->Schedule(*next_due, weak_from_this());
    }
    return;
  }
  writing_ = true;
  ++written_;
  WatchWriter* w = writer_;
  l.unlock();
  // Safe outside the lock: with writing_ set, Finish (and so OnDone/Detach) cannot happen
  // before this write's OnWriteDone.
  w->Write(std::move(*item));
}

void WatchSubscriber::Attach(WatchWriter* writer) {
  {
    std::lock_guard<std::mutex> l(mu_);
    writer_ = writer;
  }
  Pump();
}

void WatchSubscriber::Detach() {
  std::lock_guard<std::mutex> l(mu_);
  writer_ = nullptr;
  finished_ = true;
  slots_.clear();
  order_.clear();
  pending_count_ = 0;
  zone_events_.clear();
}

void WatchSubscriber::OnWriteDone(bool ok) {
  {
    std::lock_guard<std::mutex> l(mu_);
    writing_ = false;
    if (!ok && !closing_) {
      // The client is gone; finish (the status is not delivered anyway).
      closing_ = true;
      close_status_ = Status::Unavailable("write failed");
    }
  }
  Pump();
}

void WatchSubscriber::OnTimer() {
  {
    std::lock_guard<std::mutex> l(mu_);
    timer_due_.reset();
  }
  Pump();
}

void WatchSubscriber::Close(Status status) {
  {
    std::lock_guard<std::mutex> l(mu_);
    if (closing_ || finished_) return;
    closing_ = true;
    close_status_ = std::move(status);
  }
  Pump();
}

WatchQueueStats WatchSubscriber::stats() {
  std::lock_guard<std::mutex> l(mu_);
  CollectLocked(std::chrono::steady_clock::now(), /*register_waiter=*/false);
  WatchQueueStats s;
  s.pending_poses = pending_count_;
  s.pending_zone_events = zone_events_.size();
  s.written = written_;
  s.conflated_total = conflated_total_;
  s.zone_events_dropped_total = zone_dropped_total_;
  return s;
}

// ---------------------------------------------------------------------------------------------

WatchTimer::WatchTimer() : thread_([this] { Run(); }) {}

WatchTimer::~WatchTimer() {
  {
    std::lock_guard<std::mutex> l(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void WatchTimer::Schedule(SteadyTime when, std::weak_ptr<WatchSubscriber> sub) {
  {
    std::lock_guard<std::mutex> l(mu_);
    q_.push({when, std::move(sub)});
  }
  cv_.notify_all();
}

void WatchTimer::WakeAll(const std::vector<std::weak_ptr<WatchSubscriber>>& subs) {
  {
    std::lock_guard<std::mutex> l(mu_);
    for (const auto& s : subs) q_.push({SteadyTime{}, s});
  }
  cv_.notify_all();
}

void WatchTimer::Run() {
  std::unique_lock<std::mutex> l(mu_);
  while (!stop_) {
    if (q_.empty()) {
      cv_.wait(l);
      continue;
    }
    const SteadyTime when = q_.top().when;
    if (std::chrono::steady_clock::now() < when) {
      cv_.wait_until(l, when);
      continue;
    }
    auto sub = q_.top().sub.lock();
    q_.pop();
    l.unlock();
    if (sub) sub->OnTimer();
    l.lock();
  }
}

// ---------------------------------------------------------------------------------------------

// ---------------------------------------------------------------------------------------------

WatchHub::WatchHub(Options options) : options_(options) {}

std::shared_ptr<WatchSubscriber> WatchHub::Subscribe(const std::string& site_name, WatchFilter filter,
                                                     std::shared_ptr<TenantUsage> usage) {
  std::lock_guard<std::mutex> l(mu_);
  SiteEntry& entry = by_site_[site_name];
  if (!entry.feed) entry.feed = std::make_shared<SiteFeed>();
  auto sub = std::make_shared<WatchSubscriber>(site_name, std::move(filter), options_.max_zone_events, entry.feed,
                                               &timer_, std::move(usage));
  auto list = entry.subscribers ? std::make_shared<List>(*entry.subscribers) : std::make_shared<List>();
  list->push_back(sub);
  entry.subscribers = std::move(list);
  return sub;
}

void WatchHub::Unsubscribe(const std::shared_ptr<WatchSubscriber>& sub) {
  std::lock_guard<std::mutex> l(mu_);
  auto it = by_site_.find(sub->site_name());
  if (it == by_site_.end()) return;
  auto list = std::make_shared<List>(*it->second.subscribers);
  list->erase(std::remove(list->begin(), list->end(), sub), list->end());
  if (list->empty())
    by_site_.erase(it);
  else
    it->second.subscribers = std::move(list);
}

WatchHub::SiteEntry WatchHub::Find(const std::string& site_name) const {
  std::lock_guard<std::mutex> l(mu_);
  auto it = by_site_.find(site_name);
  return it == by_site_.end() ? SiteEntry{} : it->second;
}

bool WatchHub::HasSubscribers(const std::string& site_name) const {
  std::lock_guard<std::mutex> l(mu_);
  return by_site_.count(site_name) > 0;
}

void WatchHub::PublishPose(const std::string& site_name, const std::shared_ptr<const PoseSnapshot>& pose) {
  std::shared_ptr<SiteFeed> feed;
  {
    std::lock_guard<std::mutex> l(mu_);
    auto it = by_site_.find(site_name);
    if (it == by_site_.end()) return;
    feed = it->second.feed;
  }
  thread_local std::vector<std::weak_ptr<WatchSubscriber>> wake;
  wake.clear();
  feed->Publish(pose, &wake);
  if (wake.empty()) return;
  for (const auto& w : wake)
    if (auto s = w.lock()) s->ClearWaiting();
  timer_.WakeAll(wake);
  wake.clear();
}

void WatchHub::PublishZoneEvent(const std::string& site_name, const ZoneEventRecord& ev) {
  if (ZoneEventListener* l = zone_listener_.load(std::memory_order_acquire)) l->OnZoneEvent(site_name, ev);
  auto entry = Find(site_name);
  if (!entry.subscribers) return;
  for (const auto& s : *entry.subscribers) s->OfferZoneEvent(ev);
}

void WatchHub::CloseSite(const std::string& site_name, const Status& status) {
  auto entry = Find(site_name);
  if (!entry.subscribers) return;
  for (const auto& s : *entry.subscribers) s->Close(status);
}

void WatchHub::CloseAll(const Status& status) {
  std::vector<std::shared_ptr<const List>> lists;
  {
    std::lock_guard<std::mutex> l(mu_);
    for (const auto& [site, entry] : by_site_) lists.push_back(entry.subscribers);
  }
  for (const auto& list : lists)
    for (const auto& s : *list) s->Close(status);
}

size_t WatchHub::subscriber_count() const {
  std::lock_guard<std::mutex> l(mu_);
  size_t n = 0;
  for (const auto& [site, entry] : by_site_) n += entry.subscribers->size();
  return n;
}

std::vector<WatchQueueStats> WatchHub::AllStats() const {
  std::vector<std::shared_ptr<const List>> lists;
  {
    std::lock_guard<std::mutex> l(mu_);
    for (const auto& [site, entry] : by_site_) lists.push_back(entry.subscribers);
  }
  std::vector<WatchQueueStats> out;
  for (const auto& list : lists)
    for (const auto& s : *list) out.push_back(s->stats());
  return out;
}

}  // namespace locd::server
