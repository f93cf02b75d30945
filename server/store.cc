#include "server/store.h"

#include <rocksdb/db.h>
#include <rocksdb/env.h>
#include <rocksdb/listener.h>
#include <rocksdb/options.h>
#include <rocksdb/utilities/checkpoint.h>
#include <rocksdb/write_batch.h>
#include <spdlog/spdlog.h>

#include <cerrno>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <system_error>
#include <vector>

namespace locd::server {
namespace {

const char* const kFamilies[] = {"catalog", "log", "snapshot", "history", "default"};
constexpr std::string_view kFormatKey = "format_version";
constexpr std::string_view kTruncatedKey = "log_truncated_lsn";

// RocksDB's info log, forwarded to spdlog at warning and above; counts the corruption reports
// of WAL recovery (a torn tail is cut off at the last valid record).
class SpdLogger final : public rocksdb::Logger {
 public:
  SpdLogger() : rocksdb::Logger(rocksdb::InfoLogLevel::WARN_LEVEL) {}
  using rocksdb::Logger::Logv;
  void Logv(const rocksdb::InfoLogLevel level, const char* format, va_list ap) override {
    if (level < rocksdb::InfoLogLevel::WARN_LEVEL) return;
    char buf[1024];
    std::vsnprintf(buf, sizeof buf, format, ap);
    std::string_view msg(buf);
    if (msg.find("orrupt") != std::string_view::npos || msg.find("truncated") != std::string_view::npos ||
        msg.find("dropping") != std::string_view::npos)
      corruption_reports.fetch_add(1);
    spdlog::warn("store: rocksdb: {}", msg);
  }
  void Logv(const char* format, va_list ap) override { Logv(rocksdb::InfoLogLevel::INFO_LEVEL, format, ap); }
  std::atomic<int> corruption_reports{0};
};

// An I/O error that means "no room": ENOSPC (RocksDB's NoSpace), and the two it reports as a
// plain IOError with the errno's text — EDQUOT (quota exceeded) and EFBIG (file size limit,
// RLIMIT_FSIZE / systemd LimitFSIZE).
bool IsOutOfSpace(const rocksdb::Status& s) {
  if (s.IsNoSpace() || s.subcode() == rocksdb::Status::kSpaceLimit) return true;
  if (!s.IsIOError()) return false;
  static const std::vector<std::string> kTexts = {std::strerror(ENOSPC), std::strerror(EDQUOT), std::strerror(EFBIG)};
  const std::string m = s.ToString();
  for (const auto& t : kTexts)
    if (m.find(t) != std::string::npos) return true;
  return false;
}

// RocksDB stops writes after a failed write, flush or MANIFEST update. For ENOSPC the stop is a
// "hard" error that DB::Resume() clears once there is room again; a plain IOError is "fatal"
// and Resume() refuses it for good (the daemon would have to be restarted). EDQUOT and EFBIG
// are the same condition as ENOSPC, so they are made hard errors too: the next Store::Write
// resumes (Resume flushes the memtables and starts a new WAL, so a record torn by the failed
// write is never followed by newer ones in the same WAL).
class OutOfSpaceIsRecoverable final : public rocksdb::EventListener {
 public:
  void OnBackgroundError(rocksdb::BackgroundErrorReason, rocksdb::Status* bg_error) override {
    if (bg_error->severity() == rocksdb::Status::Severity::kFatalError && IsOutOfSpace(*bg_error))
      *bg_error = rocksdb::Status(*bg_error, rocksdb::Status::Severity::kHardError);
  }
};

Status FromRocks(const rocksdb::Status& s, const std::string& what) {
  if (s.ok()) return Status::Ok();
  const std::string m = what + ": " + s.ToString();
  if (IsOutOfSpace(s))
    return Status::ResourceExhausted(m + " (no space for the data dir: disk full, quota or file size limit)");
  if (s.IsCorruption()) return Status::Internal(m);
  if (s.IsIOError()) return Status::Unavailable(m);
  return Status::Internal(m);
}

}  // namespace

std::string Store::LsnKey(uint64_t lsn) {
  std::string k(8, '\0');
  for (int i = 7; i >= 0; --i) {
    k[static_cast<size_t>(i)] = static_cast<char>(lsn & 0xff);
    lsn >>= 8;
  }
  return k;
}

uint64_t Store::LsnFromKey(std::string_view key) {
  uint64_t v = 0;
  for (size_t i = 0; i < 8 && i < key.size(); ++i) v = (v << 8) | static_cast<unsigned char>(key[i]);
  return v;
}

void Store::AddTruncateLog(uint64_t upto, WriteSet* w) {
  w->DeleteRange(WriteSet::kLog, LsnKey(0), LsnKey(upto + 1));
  w->Put(WriteSet::kMeta, std::string(kTruncatedKey), std::to_string(upto));
}

Store::Store(StoreOptions options) : options_(std::move(options)) {}

Store::~Store() {
  if (db_) {
    // Flush the memtables, so that the next open has no write-ahead log to replay (a clean
    // restart is then as fast as the snapshots load; after a crash the WAL is replayed).
    rocksdb::FlushOptions fo;
    fo.allow_write_stall = true;
    rocksdb::Status s = db_->Flush(fo, handles_);
    if (!s.ok()) spdlog::warn("store: flush at close failed, the next start replays the write-ahead log: {}", s.ToString());
    for (auto* h : handles_) db_->DestroyColumnFamilyHandle(h);
    (void)db_->Close();
  }
}

StatusOr<std::unique_ptr<Store>> Store::Open(const StoreOptions& options) {
  namespace fs = std::filesystem;
  const fs::path dir(options.dir);
  std::error_code ec;
  const bool exists = fs::exists(dir, ec);
  if (exists && !fs::is_directory(dir, ec))
    return Status::FailedPrecondition("data dir '" + options.dir + "' is not a directory");
  const bool has_db = exists && fs::exists(dir / "CURRENT", ec);
  if (exists && !has_db) {
    bool empty = fs::is_empty(dir, ec);
    if (ec) return Status::Unavailable("data dir '" + options.dir + "': " + ec.message());
    if (!empty) {
      if (fs::exists(dir / "IDENTITY", ec) || fs::exists(dir / "LOCK", ec))
        return Status::Internal("data dir '" + options.dir + "' is corrupt: " + (dir / "CURRENT").string() +
                                " is missing (refusing to start empty over existing data)");
      return Status::FailedPrecondition("data dir '" + options.dir +
                                        "' is not empty and holds no locd store (refusing to use it)");
    }
  }
  if (!exists) {
    fs::create_directories(dir, ec);
    if (ec) return Status::Unavailable("cannot create data dir '" + options.dir + "': " + ec.message());
  }

  std::unique_ptr<Store> store(new Store(options));
  auto logger = std::make_shared<SpdLogger>();
  store->logger_ = logger;
  rocksdb::DBOptions db;
  db.create_if_missing = !has_db;
  db.create_missing_column_families = !has_db;
  db.error_if_exists = false;
  db.paranoid_checks = true;
  db.wal_recovery_mode = rocksdb::WALRecoveryMode::kPointInTimeRecovery;
  db.info_log = logger;
  db.listeners.push_back(std::make_shared<OutOfSpaceIsRecoverable>());
  db.keep_log_file_num = 2;
  db.max_background_jobs = 2;
  db.enable_pipelined_write = true;
  std::vector<rocksdb::ColumnFamilyDescriptor> cfs;
  for (const char* name : kFamilies) {
    rocksdb::ColumnFamilyOptions co;
    co.OptimizeForPointLookup(16);
    co.write_buffer_size = 32 << 20;
    // The log family is written once and deleted behind the next snapshot round: LZ4 (in
    // Debian's RocksDB) compresses its flushes for ~2/3 of Snappy's CPU, same size
    // (docs/performance.md "Durable ingest").
    if (std::string_view(name) == kFamilies[WriteSet::kLog]) co.compression = rocksdb::kLZ4Compression;
    cfs.emplace_back(name, co);
  }
  rocksdb::DB* raw = nullptr;
  rocksdb::Status s = rocksdb::DB::Open(db, options.dir, cfs, &store->handles_, &raw);
  if (!s.ok()) {
    const std::string m = s.ToString();
    if (s.IsIOError() && m.find("lock") != std::string::npos)
      return Status::FailedPrecondition("data dir '" + options.dir +
                                        "' is in use by another locd process (" + m + ")");
    if (s.IsInvalidArgument() && m.find("does not exist") != std::string::npos)
      return Status::Internal("data dir '" + options.dir + "' is not a locd store of this version: " + m);
    return Status::Internal("data dir '" + options.dir + "' cannot be opened: " + m);
  }
  store->db_.reset(raw);
  store->recovery_warnings_ = logger->corruption_reports.load();

  // Format version.
  std::string v;
  s = store->db_->Get(rocksdb::ReadOptions(), store->handle(WriteSet::kMeta), kFormatKey, &v);
  if (s.IsNotFound()) {
    if (has_db)
      return Status::Internal("data dir '" + options.dir + "': meta key '" + std::string(kFormatKey) +
                              "' is missing (not a locd store, or damaged)");
    rocksdb::WriteOptions wo;
    wo.sync = true;
    LOCD_RETURN_IF_ERROR(FromRocks(store->db_->Put(wo, store->handle(WriteSet::kMeta), kFormatKey,
                                                   std::to_string(kFormatVersion)),
                                   "data dir '" + options.dir + "': writing the format version"));
  } else if (!s.ok()) {
    return FromRocks(s, "data dir '" + options.dir + "': reading the format version");
  } else if (v != std::to_string(kFormatVersion)) {
    return Status::FailedPrecondition("data dir '" + options.dir + "' has store format version " + v +
                                      "; this locd reads version " + std::to_string(kFormatVersion));
  }
  return store;
}

rocksdb::ColumnFamilyHandle* Store::handle(WriteSet::Family f) const { return handles_[static_cast<size_t>(f)]; }

Status Store::Write(const WriteSet& w, bool sync) {
  if (failed_.load()) {
    // A previous write failed (disk full, I/O error): RocksDB stopped writes; try again.
    rocksdb::Status r = db_->Resume();
    if (!r.ok()) return FromRocks(r, "store: writes are stopped after an error, resume failed");
    failed_.store(false);
    spdlog::info("store: writes resumed");
  }
  rocksdb::WriteBatch b;
  for (const auto& op : w.ops) {
    rocksdb::Status s;
    if (op.range)
      s = b.DeleteRange(handle(op.family), op.key, op.value);
    else if (op.del)
      s = b.Delete(handle(op.family), op.key);
    else
      s = b.Put(handle(op.family), op.key, op.value);
    if (!s.ok()) return FromRocks(s, "store: building a write batch");
  }
  rocksdb::WriteOptions wo;
  wo.sync = sync;
  rocksdb::Status s = db_->Write(wo, &b);
  if (!s.ok()) {
    failed_.store(true);
    return FromRocks(s, "store: write");
  }
  return Status::Ok();
}

Status Store::SyncWal() {
  if (failed_.load()) return Status::Unavailable("store: writes are stopped after an error");
  return FromRocks(db_->FlushWAL(/*sync=*/true), "store: syncing the write-ahead log");
}

Status Store::Scan(WriteSet::Family f, std::string_view prefix, std::string_view from,
                   const std::function<bool(std::string_view, std::string_view)>& fn) const {
  rocksdb::ReadOptions ro;
  ro.verify_checksums = true;
  // Scans are bulk reads (recovery, history loading): each block is read once, so it is not
  // worth inserting into the block cache (measured: at 10,000 devices the cache inserts, with
  // their allocations and page faults, were a third of the restart), and reading ahead pays.
  ro.fill_cache = false;
  ro.readahead_size = 2 << 20;
  std::unique_ptr<rocksdb::Iterator> it(db_->NewIterator(ro, handle(f)));
  const std::string start = from.empty() ? std::string(prefix) : std::string(from);
  for (it->Seek(start); it->Valid(); it->Next()) {
    const rocksdb::Slice k = it->key();
    const std::string_view key(k.data(), k.size());
    if (key.substr(0, prefix.size()) != prefix) break;
    const rocksdb::Slice v = it->value();
    if (!fn(key, std::string_view(v.data(), v.size()))) break;
  }
  return FromRocks(it->status(), std::string("store: reading '") + kFamilies[static_cast<size_t>(f)] + "'");
}

StatusOr<std::string> Store::Get(WriteSet::Family f, std::string_view key) const {
  std::string v;
  rocksdb::Status s = db_->Get(rocksdb::ReadOptions(), handle(f), rocksdb::Slice(key.data(), key.size()), &v);
  if (s.IsNotFound()) return Status::NotFound("store: key not found");
  LOCD_RETURN_IF_ERROR(FromRocks(s, "store: get"));
  return v;
}

StatusOr<uint64_t> Store::LastLsn() const {
  uint64_t last = 0;
  auto t = Get(WriteSet::kMeta, kTruncatedKey);
  if (t.ok()) last = std::strtoull(t->c_str(), nullptr, 10);
  std::unique_ptr<rocksdb::Iterator> it(db_->NewIterator(rocksdb::ReadOptions(), handle(WriteSet::kLog)));
  it->SeekToLast();
  if (it->Valid()) last = std::max(last, LsnFromKey(std::string_view(it->key().data(), it->key().size())));
  LOCD_RETURN_IF_ERROR(FromRocks(it->status(), "store: reading the log's end"));
  return last;
}

Status Store::Checkpoint(const std::string& dir, bool flush) {
  rocksdb::Checkpoint* cp = nullptr;
  LOCD_RETURN_IF_ERROR(FromRocks(rocksdb::Checkpoint::Create(db_.get(), &cp), "backup: creating a checkpoint"));
  std::unique_ptr<rocksdb::Checkpoint> owned(cp);
  return FromRocks(cp->CreateCheckpoint(dir, flush ? 0 : std::numeric_limits<uint64_t>::max()),
                   "backup: writing the checkpoint to '" + dir + "'");
}

Store::Sizes Store::ApproximateSizes() const {
  Sizes out;
  auto size = [&](WriteSet::Family f) {
    uint64_t live = 0, mem = 0;
    db_->GetIntProperty(handle(f), "rocksdb.live-sst-files-size", &live);
    db_->GetIntProperty(handle(f), "rocksdb.cur-size-all-mem-tables", &mem);
    return live + mem;
  };
  out.catalog = size(WriteSet::kCatalog);
  out.log = size(WriteSet::kLog);
  out.snapshot = size(WriteSet::kSnapshot);
  out.history = size(WriteSet::kHistory);
  std::error_code ec;
  for (const auto& e : std::filesystem::recursive_directory_iterator(options_.dir, ec))
    if (e.is_regular_file(ec)) out.total_files += e.file_size(ec);
  return out;
}

}  // namespace locd::server
