// Faults of the durable store (issue 6 §4), against an in-process LocdServer with a data dir:
//   - a torn or corrupt tail of RocksDB's write-ahead log (what a crash during a write leaves):
//     the start succeeds, everything up to the last valid record is there, the damaged record
//     is not, the damage is reported (RecoveryReport::store_warnings), and what is written
//     after the recovery survives the next crash;
//   - a corrupt snapshot or catalog record: the start fails with INTERNAL naming the key, the
//     port does not serve, and the failed start writes nothing (the store is unchanged, so
//     repairing the record gives back all the data); the same for a start that fails to bind;
//   - disk full, simulated with RLIMIT_FSIZE (SIGXFSZ ignored): a write past the limit fails
//     with EFBIG, which RocksDB treats like a full disk once the store says so: an ingest batch
//     gets RESOURCE_EXHAUSTED naming the store and is not applied, admin writes fail and change
//     nothing, and once the limit is raised the next write resumes the store.
// A crash is simulated by copying the data dir while the daemon runs (--sync always: every
// acknowledged record is in the copied WAL), then starting a second daemon on the copy.
// A read-only data dir cannot be simulated as root (chmod does not stop root): not tested.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>

#include "server/catalog.h"
#include "server/ingest.h"
#include "server/server.h"
#include "server/store.h"

namespace locd {
namespace {

namespace fs = std::filesystem;
using server::IngestResult;
using server::LocdServer;
using server::Store;
using server::WriteSet;

constexpr const char* kAdminKey = "store-fault-test-admin-key-0001";
constexpr const char* kTenant = "acme";
constexpr const char* kSite = "dc";
constexpr const char* kDevice = "agv";
constexpr const char* kDeviceName = "tenants/acme/sites/dc/devices/agv";

std::string TempDir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("locd_store_fault_" + std::to_string(getpid()) + "_" + name);
  fs::remove_all(p);
  return p.string();
}

server::ServerOptions Options(const std::string& dir) {
  server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.admin_key = kAdminKey;
  o.data_dir = dir;
  o.sync = server::SyncMode::kAlways;
  o.engine.workers = 2;
  o.engine.pipeline.history_interval_ns = 0;
  o.engine.snapshot_interval = std::chrono::milliseconds(0);  // only at shutdown
  o.shutdown_grace = std::chrono::milliseconds(500);
  return o;
}

void Provision(LocdServer& s) {
  ASSERT_TRUE(s.catalog().CreateTenant(kTenant, "Acme").ok());
  SiteMapSpec map;
  TagGrid g;
  g.id_prefix = "T";
  g.pitch = 1.0;
  g.rows = 5;
  g.cols = 5;
  map.tag_grids.push_back(g);
  ASSERT_TRUE(s.catalog().CreateSite(kTenant, kSite, "DC", &map).ok());
  DeviceSpec spec;
  spec.config.filter.kind = "odometry";
  auto d = s.catalog().CreateDevice(kTenant, kSite, kDevice, spec);
  ASSERT_TRUE(d.ok()) << d.status().ToString();
}

// One batch of `n` odometry events seq first..first+n-1 (device time 0.1 s apart, from
// first * 0.1 s), applied at once (flush). Waits at most 10 s for the ack.
IngestResult Ingest(LocdServer& s, uint64_t first, int n) {
  IngestResult out;
  auto site = s.catalog().FindSite(kTenant, kSite);
  if (!site.ok()) {
    out.status = site.status();
    return out;
  }
  server::IngestBatch b;
  b.site = (*site)->name;
  b.batch_id = first;
  b.flush = true;
  for (int i = 0; i < n; ++i) {
    server::IngestEvent e;
    e.device = kDevice;
    e.seq = first + static_cast<uint64_t>(i);
    e.t_ns = static_cast<int64_t>(e.seq) * 100'000'000;
    e.ev.t = SecondsFromNanos(e.t_ns);
    e.ev.payload = OdometryIncrement{0.01, 0, 0.001};
    b.events.push_back(std::move(e));
  }
  server::IngestLimits limits;
  limits.reorder_window_ns = s.engine().options().pipeline.reorder_window_ns;
  auto vb = server::ValidateBatch(std::move(b), **site, limits);
  if (!vb.ok()) {
    out.status = vb.status();
    return out;
  }
  auto p = std::make_shared<std::promise<IngestResult>>();
  auto f = p->get_future();
  Status st = s.engine().SubmitBatch(*vb, [p](IngestResult r) { p->set_value(std::move(r)); });
  if (!st.ok()) {
    out.status = st;
    return out;
  }
  if (f.wait_for(std::chrono::seconds(10)) != std::future_status::ready) {
    out.status = Status::Unavailable("test: no ack within 10 s");
    return out;
  }
  return f.get();
}

server::DeviceStatsSnapshot Stats(LocdServer& s) {
  auto d = s.catalog().FindDevice(kTenant, kSite, kDevice);
  EXPECT_TRUE(d.ok()) << d.status().ToString();
  if (!d.ok()) return {};
  return (*d)->stats();
}

// The newest write-ahead log file of a RocksDB dir (largest number).
fs::path NewestWal(const std::string& dir) {
  fs::path best;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".log" && (best.empty() || e.path().filename() > best.filename())) best = e.path();
  return best;
}

void CopyDir(const std::string& from, const std::string& to) {
  fs::remove_all(to);
  fs::copy(from, to, fs::copy_options::recursive);
}

// Every key and value of every family (the store must not be held by a daemon).
using Dump = std::map<std::pair<int, std::string>, std::string>;
Dump DumpStore(const std::string& dir) {
  Dump out;
  server::StoreOptions so;
  so.dir = dir;
  auto store = Store::Open(so);
  EXPECT_TRUE(store.ok()) << store.status().ToString();
  if (!store.ok()) return out;
  for (auto f : {WriteSet::kCatalog, WriteSet::kLog, WriteSet::kSnapshot, WriteSet::kHistory, WriteSet::kMeta}) {
    Status st = (*store)->Scan(f, "", "", [&](std::string_view k, std::string_view v) {
      out[{static_cast<int>(f), std::string(k)}] = std::string(v);
      return true;
    });
    EXPECT_TRUE(st.ok()) << st.ToString();
  }
  return out;
}

void RawPut(const std::string& dir, WriteSet::Family f, const std::string& key, const std::string& value) {
  server::StoreOptions so;
  so.dir = dir;
  auto store = Store::Open(so);
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  WriteSet w;
  w.Put(f, key, value);
  ASSERT_TRUE((*store)->Write(w, true).ok());
}

bool PortAnswers(int port) {
  auto ch = grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials());
  return ch->WaitForConnected(std::chrono::system_clock::now() + std::chrono::milliseconds(300));
}

// Not a protobuf: 'n' (0x6e) is field 13 with the invalid wire type 6.
const std::string kGarbage = "not a protobuf \xff\xff\xff";

// --- torn or corrupt log tail ------------------------------------------------------------------

enum class Damage { kTruncateLastRecord, kFlipByteInLastRecord, kAppendGarbage };

void TailDamageCase(Damage damage, const std::string& name) {
  SCOPED_TRACE(name);
  const std::string dir = TempDir(name);
  const std::string crash = dir + "_crash";
  uint64_t wal_before_last = 0, wal_after_last = 0, lsn_before_last = 0, lsn_last = 0;
  fs::path wal;
  {
    LocdServer s(Options(dir));
    ASSERT_TRUE(s.Start().ok());
    Provision(s);
    for (int b = 0; b < 5; ++b) {
      const IngestResult r = Ingest(s, 1 + 10 * static_cast<uint64_t>(b), 10);
      ASSERT_TRUE(r.status.ok()) << r.status.ToString();
      ASSERT_EQ(r.accepted, 10u);
      wal = NewestWal(dir);
      ASSERT_FALSE(wal.empty());
      if (b == 3) {
        wal_before_last = fs::file_size(wal);
        lsn_before_last = s.commit_log().last_lsn();
      }
    }
    wal_after_last = fs::file_size(wal);
    lsn_last = s.commit_log().last_lsn();
    ASSERT_EQ(lsn_last, lsn_before_last + 1);
    ASSERT_GT(wal_after_last, wal_before_last + 16);
    CopyDir(dir, crash);  // what kill -9 leaves: the WAL holds every acknowledged record
    s.Shutdown();
  }
  const fs::path crashed_wal = fs::path(crash) / wal.filename();
  ASSERT_EQ(fs::file_size(crashed_wal), wal_after_last);
  const uint64_t mid = wal_before_last + (wal_after_last - wal_before_last) / 2;
  switch (damage) {
    case Damage::kTruncateLastRecord:
      fs::resize_file(crashed_wal, mid);
      break;
    case Damage::kFlipByteInLastRecord: {
      std::fstream f(crashed_wal, std::ios::in | std::ios::out | std::ios::binary);
      f.seekg(static_cast<std::streamoff>(mid));
      char c = 0;
      f.read(&c, 1);
      c = static_cast<char>(c ^ 0x5a);
      f.seekp(static_cast<std::streamoff>(mid));
      f.write(&c, 1);
      break;
    }
    case Damage::kAppendGarbage: {
      std::ofstream f(crashed_wal, std::ios::binary | std::ios::app);
      for (int i = 0; i < 200; ++i) f.put(static_cast<char>(0x41 + (i * 37) % 190));
      break;
    }
  }
  const bool last_survives = damage == Damage::kAppendGarbage;
  const uint64_t expect_seq = last_survives ? 50 : 40;
  {
    LocdServer s(Options(crash));
    const Status st = s.Start();
    ASSERT_TRUE(st.ok()) << st.ToString();
    EXPECT_GE(s.recovery().store_warnings, 1) << "the damaged WAL tail was not reported";
    EXPECT_EQ(s.recovery().last_lsn, last_survives ? lsn_last : lsn_before_last);
    const auto stats = Stats(s);
    EXPECT_EQ(stats.accepted_seq, expect_seq);
    EXPECT_EQ(stats.applied_seq, expect_seq);
    EXPECT_EQ(stats.events_applied, expect_seq);
    if (!last_survives) {
      // The torn batch was never acknowledged to the client: it resends it, and it is new.
      const IngestResult r = Ingest(s, 41, 10);
      ASSERT_TRUE(r.status.ok()) << r.status.ToString();
      EXPECT_EQ(r.accepted, 10u);
      EXPECT_EQ(r.duplicates, 0u);
    }
    const IngestResult r = Ingest(s, 51, 10);
    ASSERT_TRUE(r.status.ok()) << r.status.ToString();
    EXPECT_EQ(r.accepted, 10u);
    // A second crash: what was written after the recovery must not sit behind the damage.
    CopyDir(crash, crash + "2");
    s.Shutdown();
  }
  {
    LocdServer s(Options(crash + "2"));
    const Status st = s.Start();
    ASSERT_TRUE(st.ok()) << st.ToString();
    EXPECT_EQ(s.recovery().store_warnings, 0) << "the damage was reported again";
    EXPECT_EQ(Stats(s).applied_seq, 60u);
    EXPECT_EQ(Stats(s).events_applied, 60u);
  }
  fs::remove_all(dir);
  fs::remove_all(crash);
  fs::remove_all(crash + "2");
}

TEST(StoreFault, TruncatedLastWalRecordIsCutOffAndReported) {
  TailDamageCase(Damage::kTruncateLastRecord, "truncated");
}

TEST(StoreFault, CorruptLastWalRecordIsCutOffAndReported) {
  TailDamageCase(Damage::kFlipByteInLastRecord, "flipped");
}

TEST(StoreFault, GarbageAfterTheLastWalRecordIsCutOffAndReported) {
  TailDamageCase(Damage::kAppendGarbage, "garbage");
}

// --- corrupt snapshot / catalog record; failed starts write nothing -----------------------------

// Provisions a store, ingests 20 events and shuts down (snapshot), then another 10 events are
// only in the log tail of a crash copy. Returns the crash copy's dir.
std::string StoreWithSnapshotAndTail(const std::string& name) {
  const std::string dir = TempDir(name);
  {
    LocdServer s(Options(dir));
    EXPECT_TRUE(s.Start().ok());
    Provision(s);
    EXPECT_TRUE(Ingest(s, 1, 20).status.ok());
    s.Shutdown();
  }
  const std::string crash = dir + "_crash";
  {
    LocdServer s(Options(dir));
    EXPECT_TRUE(s.Start().ok());
    EXPECT_EQ(s.recovery().snapshots, 1u);
    EXPECT_TRUE(Ingest(s, 21, 10).status.ok());
    CopyDir(dir, crash);
    s.Shutdown();
  }
  fs::remove_all(dir);
  return crash;
}

void CorruptRecordCase(WriteSet::Family family, const std::string& key, const std::string& name) {
  SCOPED_TRACE(name);
  const std::string dir = StoreWithSnapshotAndTail(name);
  const Dump before = DumpStore(dir);
  auto it = before.find({static_cast<int>(family), key});
  ASSERT_NE(it, before.end()) << "no record '" << key << "'";
  const std::string good = it->second;
  RawPut(dir, family, key, kGarbage);
  const Dump damaged = DumpStore(dir);
  {
    LocdServer s(Options(dir));
    const Status st = s.Start();
    EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
    EXPECT_NE(st.message().find("'" + key + "'"), std::string::npos) << st.ToString();
    EXPECT_NE(st.message().find("corrupt"), std::string::npos) << st.ToString();
    EXPECT_GT(s.port(), 0);
    EXPECT_FALSE(PortAnswers(s.port())) << "the daemon serves after a failed start";
    s.Shutdown();
  }
  // The failed start (and its shutdown) wrote nothing: no flush record, no snapshot over the
  // partial state, no log truncation.
  EXPECT_TRUE(DumpStore(dir) == damaged) << "the failed start changed the store";
  // So repairing the record gives back everything, including the log tail.
  RawPut(dir, family, key, good);
  {
    LocdServer s(Options(dir));
    const Status st = s.Start();
    ASSERT_TRUE(st.ok()) << st.ToString();
    EXPECT_EQ(Stats(s).applied_seq, 30u);
    EXPECT_EQ(Stats(s).events_applied, 30u);
  }
  fs::remove_all(dir);
}

TEST(StoreFault, CorruptSnapshotRefusesToStartNamingTheKey) {
  CorruptRecordCase(WriteSet::kSnapshot, kDeviceName, "snapshot");
}

TEST(StoreFault, CorruptCatalogDeviceRefusesToStartNamingTheKey) {
  CorruptRecordCase(WriteSet::kCatalog, server::Catalog::DeviceKey(kTenant, kSite, kDevice), "catalog_device");
}

TEST(StoreFault, CorruptCatalogTenantRefusesToStartNamingTheKey) {
  CorruptRecordCase(WriteSet::kCatalog, server::Catalog::TenantKey(kTenant), "catalog_tenant");
}

TEST(StoreFault, AStartThatCannotBindWritesNothing) {
  const std::string dir = StoreWithSnapshotAndTail("bind");
  const Dump before = DumpStore(dir);
  {
    auto o = Options(dir);
    o.listen = "192.0.2.1:1";  // TEST-NET-1: not an address of this host
    LocdServer s(o);
    const Status st = s.Start();
    EXPECT_FALSE(st.ok());
    s.Shutdown();
  }
  EXPECT_TRUE(DumpStore(dir) == before) << "the failed start changed the store";
  LocdServer s(Options(dir));
  ASSERT_TRUE(s.Start().ok());
  EXPECT_EQ(Stats(s).applied_seq, 30u);
  s.Shutdown();
  fs::remove_all(dir);
}

// --- disk full -----------------------------------------------------------------------------------

// Lowers this process's file size limit (soft) while alive; SIGXFSZ is ignored, so a write
// beyond the limit fails with EFBIG instead of killing the process.
class FileSizeLimit {
 public:
  FileSizeLimit() {
    getrlimit(RLIMIT_FSIZE, &saved_);
    old_handler_ = signal(SIGXFSZ, SIG_IGN);
  }
  ~FileSizeLimit() {
    setrlimit(RLIMIT_FSIZE, &saved_);
    signal(SIGXFSZ, old_handler_);
  }
  void Set(uint64_t bytes) {
    rlimit l = saved_;
    l.rlim_cur = static_cast<rlim_t>(bytes);
    ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &l), 0);
  }
  void Lift() { setrlimit(RLIMIT_FSIZE, &saved_); }

 private:
  rlimit saved_{};
  sighandler_t old_handler_ = SIG_DFL;
};

TEST(StoreFault, DiskFullFailsWritesCleanlyAndServiceResumesWhenSpaceReturns) {
  const std::string dir = TempDir("diskfull");
  const std::string crash = dir + "_crash";
  {
    LocdServer s(Options(dir));
    ASSERT_TRUE(s.Start().ok());
    Provision(s);
    ASSERT_TRUE(Ingest(s, 1, 10).status.ok());
    const auto before = Stats(s);
    ASSERT_EQ(before.applied_seq, 10u);
    const uint64_t lsn = s.commit_log().last_lsn();
    const fs::path wal = NewestWal(dir);
    {
      FileSizeLimit limit;
      // Room for 10 more bytes in the WAL: the next record is torn on disk, not just refused.
      limit.Set(fs::file_size(wal) + 10);
      const auto t0 = std::chrono::steady_clock::now();
      IngestResult r = Ingest(s, 11, 10);
      EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));
      EXPECT_EQ(r.status.code(), StatusCode::kResourceExhausted) << r.status.ToString();
      EXPECT_NE(r.status.message().find("store"), std::string::npos) << r.status.ToString();
      EXPECT_NE(r.status.message().find(dir), std::string::npos) << "the error does not name the data dir: "
                                                                 << r.status.ToString();
      EXPECT_EQ(r.accepted, 0u);
      // Nothing of it was applied.
      auto after = Stats(s);
      EXPECT_EQ(after.accepted_seq, 10u);
      EXPECT_EQ(after.applied_seq, 10u);
      EXPECT_EQ(after.events_applied, 10u);
      EXPECT_EQ(s.commit_log().last_lsn(), lsn);

      // The disk stays full (no file may grow at all): admin writes fail and change nothing.
      limit.Set(1);
      auto t = s.catalog().CreateTenant("beta", "Beta");
      EXPECT_EQ(t.status().code(), StatusCode::kResourceExhausted) << t.status().ToString();
      EXPECT_EQ(s.catalog().GetTenant("beta").status().code(), StatusCode::kNotFound);
      DeviceSpec spec;
      spec.config.filter.kind = "odometry";
      auto d = s.catalog().CreateDevice(kTenant, kSite, "agv2", spec);
      EXPECT_FALSE(d.ok());
      EXPECT_EQ(s.catalog().FindDevice(kTenant, kSite, "agv2").status().code(), StatusCode::kNotFound);
      r = Ingest(s, 11, 10);
      EXPECT_EQ(r.status.code(), StatusCode::kResourceExhausted) << r.status.ToString();
      EXPECT_EQ(Stats(s).applied_seq, 10u);
      // Space returns.
      limit.Lift();
    }
    IngestResult r = Ingest(s, 11, 10);
    ASSERT_TRUE(r.status.ok()) << "the store did not resume: " << r.status.ToString();
    EXPECT_EQ(r.accepted, 10u);
    EXPECT_EQ(r.duplicates, 0u);
    EXPECT_EQ(Stats(s).applied_seq, 20u);
    EXPECT_TRUE(s.catalog().CreateTenant("beta", "Beta").ok());
    CopyDir(dir, crash);  // a crash after the resume
    s.Shutdown();
  }
  {
    LocdServer s(Options(crash));
    const Status st = s.Start();
    ASSERT_TRUE(st.ok()) << st.ToString();
    EXPECT_EQ(Stats(s).applied_seq, 20u);
    EXPECT_EQ(Stats(s).events_applied, 20u);
    EXPECT_TRUE(s.catalog().GetTenant("beta").ok());
    EXPECT_EQ(s.catalog().FindDevice(kTenant, kSite, "agv2").status().code(), StatusCode::kNotFound);
  }
  fs::remove_all(dir);
  fs::remove_all(crash);
}

}  // namespace
}  // namespace locd
