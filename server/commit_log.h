// CommitLog: the one writer of the store, and the sequencer of everything that changes device
// state. The shape is LevelDB's DBImpl::Write: callers queue entries (never blocking); one
// thread takes every queued entry, gives each the next LSN, writes them as one atomic batch
// through the store's write-ahead log (one fsync for the whole group with --sync always),
// then runs the entries' callbacks in LSN order. A callback hands the entry to the shards, so
// the shards see records in log order, which is what makes a replay of the log equal to the
// live run.
//
// Sync modes (docs/operations.md "Durability"):
//   always    callbacks (and so acks) run after the group's fsync
//   interval  callbacks run after the write reached the OS; an fsync every interval
//   none      callbacks run after the write reached the OS; no explicit fsync
// Without a store (--ephemeral) the thread only sequences.
//
// If a write fails, every entry of its group gets the error (nothing of it was applied or
// acknowledged) and the next group tries again.
//
// Thread safety: Append/AppendAndWait are thread-safe; callbacks run on the commit thread and
// must not block.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <string>
#include <thread>

#include "core/common/status.h"
#include "server/store.h"
#include "server/thread_annotations.h"

namespace locd::server {

class CommitLog {
 public:
  struct Entry {
    // Serialized store::v1::LogRecord, or empty for a catalog-only change.
    std::string record;
    // Written in the same atomic batch (catalog changes of an admin call).
    WriteSet writes;
    // Called on the commit thread with the record's LSN (0 without a record) to add writes
    // that need it (a device's install LSN in its catalog record).
    std::function<void(uint64_t lsn, WriteSet* w)> prepare;
    // Runs on the commit thread with the write's outcome and the record's LSN (0 without a
    // record), in LSN order.
    std::function<void(Status, uint64_t lsn)> done;
  };

  // `store` may be null (ephemeral). `last_lsn`: the highest LSN already in the log.
  CommitLog(Store* store, SyncMode sync, std::chrono::milliseconds sync_interval, uint64_t last_lsn);
  ~CommitLog();  // Stop()
  CommitLog(const CommitLog&) = delete;
  CommitLog& operator=(const CommitLog&) = delete;

  // Queues `e`. After Stop(), `done` runs at once with UNAVAILABLE.
  void Append(Entry e) LOCD_EXCLUDES(mu_);
  // Queues `e` and waits for its outcome (admin calls). `done` may be empty.
  Status AppendAndWait(Entry e) LOCD_EXCLUDES(mu_);

  // Writes what is queued, then stops the thread. Idempotent.
  void Stop() LOCD_EXCLUDES(mu_);

  uint64_t last_lsn() const LOCD_EXCLUDES(mu_);
  bool durable() const { return store_ != nullptr; }

  struct Stats {
    uint64_t groups = 0, entries = 0, records = 0, failed_groups = 0, syncs = 0;
  };
  Stats stats() const LOCD_EXCLUDES(mu_);

 private:
  void Run() LOCD_EXCLUDES(mu_);

  Store* const store_;
  const SyncMode sync_;
  const std::chrono::milliseconds sync_interval_;

  mutable Mutex mu_;
  std::condition_variable cv_;
  std::deque<Entry> queue_ LOCD_GUARDED_BY(mu_);
  bool stop_ LOCD_GUARDED_BY(mu_) = false;
  bool exited_ LOCD_GUARDED_BY(mu_) = false;
  uint64_t last_lsn_ LOCD_GUARDED_BY(mu_);
  Stats stats_ LOCD_GUARDED_BY(mu_);
  std::thread thread_;
};

}  // namespace locd::server
