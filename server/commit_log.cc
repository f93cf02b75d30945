#include "server/commit_log.h"

#include <spdlog/spdlog.h>

#include <future>
#include <memory>

namespace locd::server {

CommitLog::CommitLog(Store* store, SyncMode sync, std::chrono::milliseconds sync_interval, uint64_t last_lsn)
    : store_(store), sync_(sync), sync_interval_(sync_interval), last_lsn_(last_lsn) {
  thread_ = std::thread([this] { Run(); });
}

CommitLog::~CommitLog() { Stop(); }

void CommitLog::Append(Entry e) {
  {
    MutexLock l(&mu_);
    if (!exited_ && !stop_) {
      queue_.push_back(std::move(e));
      cv_.notify_one();
      return;
    }
  }
  if (e.done) e.done(Status::Unavailable("server is shutting down"), 0);
}

Status CommitLog::AppendAndWait(Entry e) {
  auto p = std::make_shared<std::promise<Status>>();
  auto f = p->get_future();
  auto inner = std::move(e.done);
  e.done = [p, inner = std::move(inner)](Status st, uint64_t lsn) {
    if (inner) inner(st, lsn);
    p->set_value(std::move(st));
  };
  Append(std::move(e));
  return f.get();
}

void CommitLog::Stop() {
  {
    MutexLock l(&mu_);
    if (stop_) {
      // Already stopping or stopped; wait below only once.
    }
    stop_ = true;
    cv_.notify_one();
  }
  if (thread_.joinable()) thread_.join();
}

uint64_t CommitLog::last_lsn() const {
  MutexLock l(&mu_);
  return last_lsn_;
}

CommitLog::Stats CommitLog::stats() const {
  MutexLock l(&mu_);
  return stats_;
}

void CommitLog::Run() {
  std::deque<Entry> group;
  auto next_sync = std::chrono::steady_clock::now() + sync_interval_;
  bool unsynced = false;
  while (true) {
    uint64_t first_lsn = 0;
    {
      UniqueLock l(&mu_);
      const bool timed = sync_ == SyncMode::kInterval && store_ != nullptr && unsynced;
      if (queue_.empty() && !stop_) {
        if (timed)
          l.WaitFor(cv_, next_sync - std::chrono::steady_clock::now(), [&]() LOCD_REQUIRES(mu_) { return !queue_.empty() || stop_; });
        else
          l.Wait(cv_, [&]() LOCD_REQUIRES(mu_) { return !queue_.empty() || stop_; });
      }
      if (queue_.empty() && stop_) {
        exited_ = true;
        break;
      }
      group.swap(queue_);
      first_lsn = last_lsn_ + 1;
    }
    // LSNs in queue order; records only.
    WriteSet w;
    uint64_t lsn = first_lsn - 1;
    std::vector<uint64_t> lsns;
    lsns.reserve(group.size());
    for (auto& e : group) {
      if (!e.record.empty()) {
        ++lsn;
        lsns.push_back(lsn);
        if (store_ != nullptr) w.Put(WriteSet::kLog, Store::LsnKey(lsn), std::move(e.record));
      } else {
        lsns.push_back(0);
      }
      if (e.prepare) e.prepare(lsns.back(), &e.writes);
      if (store_ != nullptr)
        for (auto& op : e.writes.ops) w.ops.push_back(std::move(op));
    }
    Status st;
    if (store_ != nullptr && !w.empty()) {
      st = store_->Write(w, sync_ == SyncMode::kAlways);
      if (st.ok() && sync_ != SyncMode::kAlways) unsynced = true;
    }
    uint64_t records = 0;
    for (uint64_t x : lsns) records += x != 0;
    {
      MutexLock l(&mu_);
      ++stats_.groups;
      stats_.entries += group.size();
      if (st.ok()) {
        last_lsn_ = lsn;  // a failed group's LSNs are reused: nothing of it was written
        stats_.records += records;
      } else {
        ++stats_.failed_groups;
      }
    }
    if (!st.ok()) spdlog::error("commit log: a group of {} entries was not written: {}", group.size(), st.ToString());
    for (size_t i = 0; i < group.size(); ++i)
      if (group[i].done) group[i].done(st, st.ok() ? lsns[i] : 0);
    group.clear();
    if (sync_ == SyncMode::kInterval && store_ != nullptr && unsynced &&
        std::chrono::steady_clock::now() >= next_sync) {
      Status s = store_->SyncWal();
      if (!s.ok()) spdlog::error("commit log: periodic WAL sync failed: {}", s.ToString());
      unsynced = false;
      next_sync = std::chrono::steady_clock::now() + sync_interval_;
      MutexLock l(&mu_);
      ++stats_.syncs;
    }
  }
  if (store_ != nullptr && unsynced) (void)store_->SyncWal();
}

}  // namespace locd::server
