// Store: locd's durable state in one RocksDB database in --data-dir (docs/architecture.md
// "Durability"). Column families:
//   catalog   tenants, key hashes, sites, map revisions, devices (store.proto *Record)
//   log       the event log: LSN (8 bytes big-endian) -> LogRecord
//   snapshot  device name -> DeviceSnapshot
//   history   device name + '\0' + index (8 bytes big-endian) -> HistoryRecord
//   default   meta: format version, the log's truncation point
// Every Write() is one atomic RocksDB WriteBatch over the families, through RocksDB's
// write-ahead log (group-committed by the CommitLog thread, server/commit_log.h).
//
// Errors: Open() refuses a data dir that another process holds (FAILED_PRECONDITION), that is
// corrupt or of another format version (INTERNAL, naming the file and the problem), or that
// cannot be created (UNAVAILABLE). A failed write (disk full, read-only) is RESOURCE_EXHAUSTED
// or UNAVAILABLE; nothing of the batch is applied; later writes try to resume.
//
// Thread safety: thread-safe (RocksDB is); the iteration helpers may run concurrently.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/status.h"
#include "server/thread_annotations.h"

namespace rocksdb {
class DB;
class ColumnFamilyHandle;
class Logger;
}  // namespace rocksdb

namespace locd::server {

enum class SyncMode {
  kAlways,    // fsync the WAL before a write returns (the ack follows it)
  kInterval,  // write to the WAL (the OS has it), fsync every interval
  kNone,      // write to the WAL, never fsync explicitly
};

struct StoreOptions {
  std::string dir;
  SyncMode sync = SyncMode::kAlways;
};

// One atomic write.
struct WriteSet {
  enum Family { kCatalog, kLog, kSnapshot, kHistory, kMeta };
  struct Op {
    Family family;
    std::string key;
    std::string value;
    bool del = false;
    bool range = false;  // delete [key, value)
  };
  std::vector<Op> ops;
  void Put(Family f, std::string key, std::string value) { ops.push_back({f, std::move(key), std::move(value)}); }
  void Delete(Family f, std::string key) { ops.push_back({f, std::move(key), {}, true}); }
  void DeleteRange(Family f, std::string begin, std::string end) {
    ops.push_back({f, std::move(begin), std::move(end), true, true});
  }
  bool empty() const { return ops.empty(); }
};

class Store {
 public:
  static constexpr uint32_t kFormatVersion = 1;

  static StatusOr<std::unique_ptr<Store>> Open(const StoreOptions& options);
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  const StoreOptions& options() const { return options_; }

  // Applies `w` atomically; `sync` forces an fsync of the WAL before returning.
  Status Write(const WriteSet& w, bool sync);
  // fsyncs the WAL (for --sync interval and before the log is truncated).
  Status SyncWal();

  // Iterates a family in key order from `from` (inclusive) while the key starts with
  // `prefix`; `fn` returns false to stop. INTERNAL on a read error.
  Status Scan(WriteSet::Family f, std::string_view prefix, std::string_view from,
              const std::function<bool(std::string_view key, std::string_view value)>& fn) const;
  StatusOr<std::string> Get(WriteSet::Family f, std::string_view key) const;  // NOT_FOUND if absent

  // The highest LSN in the log, or the truncation point if the log is empty (0 if new).
  StatusOr<uint64_t> LastLsn() const;

  // A consistent copy of the database in `dir` (must not exist) — RocksDB checkpoint. With
  // `flush` false the memtables are not flushed first: the copy holds the live WAL instead,
  // i.e. what a crash (kill -9) at this instant leaves (its open replays the WAL).
  Status Checkpoint(const std::string& dir, bool flush = true);

  // Bytes per family (catalog, log, snapshot, history): its SST files in the current version
  // (data deleted but not yet compacted away still counts) plus its memtables (data so far only
  // in the write-ahead log); and the size of every file in the data dir.
  struct Sizes {
    uint64_t catalog = 0, log = 0, snapshot = 0, history = 0, total_files = 0;
  };
  Sizes ApproximateSizes() const;

  // Number of WAL corruption reports RocksDB made while opening (a torn tail was cut off).
  int recovery_warnings() const { return recovery_warnings_; }

  // Adds to `w` the deletion of every log record with LSN <= upto (and remembers upto).
  static void AddTruncateLog(uint64_t upto, WriteSet* w);

  static std::string LsnKey(uint64_t lsn);
  static uint64_t LsnFromKey(std::string_view key);

  // History family keys: <device resource name> NUL <LsnKey(index)>.
  static std::string HistoryPrefix(const std::string& device) { return device + '\0'; }
  static std::string HistoryKey(const std::string& device, uint64_t index) {
    return HistoryPrefix(device) + LsnKey(index);
  }
  // Meta keys of the events that kept a worker busy beyond --stall-budget-ms (written by the
  // engine's watchdog, removed when the task returns; recovery skips what is still marked):
  // "stuck/" <device resource name> NUL <LsnKey(lsn)>.
  static constexpr std::string_view kStuckPrefix = "stuck/";
  static std::string StuckKey(const std::string& device, uint64_t lsn) {
    return std::string(kStuckPrefix) + device + '\0' + LsnKey(lsn);
  }

  // Adds to `w` the deletion of every history entry of `device`.
  static void AddDeleteHistory(const std::string& device, WriteSet* w) {
    w->DeleteRange(WriteSet::kHistory, HistoryKey(device, 0), HistoryPrefix(device) + '\xff');
  }

 private:
  explicit Store(StoreOptions options);
  rocksdb::ColumnFamilyHandle* handle(WriteSet::Family f) const;

  const StoreOptions options_;
  std::shared_ptr<rocksdb::Logger> logger_;
  std::unique_ptr<rocksdb::DB> db_;
  std::vector<rocksdb::ColumnFamilyHandle*> handles_;  // index = Family
  int recovery_warnings_ = 0;
  std::atomic<bool> failed_{false};  // a write failed: try Resume() before the next one
};

}  // namespace locd::server
