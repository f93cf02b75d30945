// Moving a tenant between data dirs (server/tenant_transfer.h, the locd-tenant tool): exported
// from a Backup copy of a running daemon (snapshots plus a log tail after them), imported into
// another daemon's stopped data dir, the tenant's devices come back bit for bit — poses,
// stats, trajectories, API keys — and continue exactly as on the source; the target's own
// tenant is unchanged. A second import, a damaged or truncated file, and a file with another
// tenant's records are refused with the target unchanged.
#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <fstream>
#include <set>
#include <sstream>

#include <google/protobuf/io/zero_copy_stream_impl.h>
#include <google/protobuf/util/delimited_message_util.h>
#include <openssl/evp.h>

#include "locd/store/v1/store.pb.h"
#include "server/catalog.h"
#include "server/store.h"
#include "server/tenant_transfer.h"
#include "tests/server/test_server.h"

namespace locd {
namespace {

namespace fs = std::filesystem;
using testing::kGlobalKey;
using testing::Odo;

std::string TempDir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("locd_transfer_" + std::to_string(getpid()) + "_" + name);
  fs::remove_all(p);
  return p.string();
}

// Rewrites a transfer file: `edit` may change each entry; the trailer's count and SHA-256 are
// recomputed (the checksum finds damage, it does not authenticate: a forged file is valid).
std::string Rewrite(const std::string& file, const std::function<void(store::v1::TransferRecord::Entry*)>& edit) {
  std::istringstream in(file);
  google::protobuf::io::IstreamInputStream raw(&in);
  std::ostringstream out;
  auto o = std::make_unique<google::protobuf::io::OstreamOutputStream>(&out);
  EVP_MD_CTX* ctx = EVP_MD_CTX_new();
  EVP_DigestInit_ex(ctx, EVP_sha256(), nullptr);
  store::v1::TransferRecord r;
  bool eof = false;
  uint64_t n = 0;
  while (google::protobuf::util::ParseDelimitedFromZeroCopyStream(&r, &raw, &eof)) {
    if (r.has_entry()) {
      edit(r.mutable_entry());
      const std::string bytes = r.entry().SerializeAsString();
      EVP_DigestUpdate(ctx, bytes.data(), bytes.size());
      ++n;
    }
    if (r.has_trailer()) {
      unsigned char md[EVP_MAX_MD_SIZE];
      unsigned int len = 0;
      EVP_DigestFinal_ex(ctx, md, &len);
      r.mutable_trailer()->set_entries(n);
      r.mutable_trailer()->set_sha256(std::string(reinterpret_cast<char*>(md), len));
    }
    google::protobuf::util::SerializeDelimitedToZeroCopyStream(r, o.get());
  }
  EVP_MD_CTX_free(ctx);
  o.reset();  // flushes into `out`
  return out.str();
}

class TenantTransferTest : public testing::ServerTest {
 protected:
  void Configure(server::ServerOptions* o) override {
    o->data_dir = source_dir_;
    o->engine.snapshot_interval = std::chrono::milliseconds(0);  // only at shutdown
    o->engine.pipeline.history_interval_ns = 0;                  // every pose in the history
    o->estimator_factory = nullptr;                              // the real filters (state snapshots)
  }
  // A particle filter (its random generator's state moves too), the CEKF, the Wi-Fi EKF.
  std::string FilterFor(const std::string& id) override {
    return id == "agv-1" ? "pf" : id == "agv-2" ? "cekf" : "ekf_wifi";
  }
  void TearDown() override {
    ServerTest::TearDown();
    for (const auto& d : {source_dir_, backup_parent_, target_dir_}) fs::remove_all(d);
  }

  server::ServerOptions On(const std::string& dir) const {
    server::ServerOptions o = options_;
    o.data_dir = dir;
    return o;
  }

  void SetPose(const std::string& device, const std::string& key, double x, double y) {
    grpc::ClientContext c;
    Auth(&c, key);
    v1::SetPoseRequest r;
    r.set_device(device);
    r.set_x(x);
    r.set_y(y);
    for (double v : {0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001}) r.add_covariance(v);
    v1::Pose p;
    grpc::Status st = admin_->SetPose(&c, r, &p);
    ASSERT_TRUE(st.ok()) << st.error_message();
  }

  // Odometry for `devices` of tenant t, seqs [from, to), plus a SetPose of the first device.
  void Drive(const std::string& t, const std::string& key, uint64_t from, uint64_t to) {
    v1::EventBatch b;
    b.set_site(Site(t));
    for (uint64_t s = from; s < to; ++s)
      for (const char* d : {"agv-1", "agv-2"}) *b.add_events() = Odo(d, s, 1.0 + 0.02 * s, 0.01 * (s % 7), 0.001 * (s % 3));
    b.set_flush(true);
    v1::IngestAck ack;
    grpc::Status st = Write(b, &ack, key);
    ASSERT_TRUE(st.ok()) << st.error_message();
    ASSERT_TRUE(testing::WaitFor([&] { return Stats(Dev("agv-1", t), kGlobalKey).applied_seq() + 1 >= to; }));
  }

  // Everything a reader sees of tenant t's devices, as text with every double printed exactly
  // (%a): a bit-for-bit comparison that shows what differs. Without `server_times` the poses'
  // update times (the server's clock when an event was logged) are left out: two daemons fed
  // the same events at different moments agree on everything else.
  std::string State(const std::string& t, const std::string& key, bool server_times = true) {
    std::string out;
    auto pose = [&](v1::Pose p) {
      if (!server_times) {
        p.clear_update_time();
        p.mutable_omlox()->clear_timestamp_sent();
      }
      char buf[64];
      std::string s = p.ShortDebugString();
      for (double v : {p.x(), p.y(), p.theta()}) {
        std::snprintf(buf, sizeof buf, " %a", v);
        s += buf;
      }
      for (double v : p.covariance()) {
        std::snprintf(buf, sizeof buf, " %a", v);
        s += buf;
      }
      return s + "\n";
    };
    for (const char* d : {"agv-1", "agv-2", "hh-1"}) {
      out += std::string(d) + " pose: " + pose(GetPose(Dev(d, t), key));
      v1::DeviceStats stats = Stats(Dev(d, t), key);
      stats.clear_estimator_bytes();  // memory held (vector capacities differ after a restore), not state
      out += std::string(d) + " stats: " + stats.ShortDebugString() + "\n";
      grpc::ClientContext c;
      Auth(&c, key);
      v1::GetTrajectoryRequest r;
      r.set_device(Dev(d, t));
      v1::Trajectory tr;
      grpc::Status st = query_->GetTrajectory(&c, r, &tr);
      EXPECT_TRUE(st.ok()) << d << ": " << st.error_message();
      out += std::string(d) + " trajectory: " + std::to_string(tr.poses_size()) + " poses\n";
      for (const auto& p : tr.poses()) out += "  " + pose(p);
    }
    return out;
  }

  // EXPECT_EQ of two State()s; on a difference both are written to files for diff(1).
  static void ExpectSameState(const std::string& got, const std::string& want, const std::string& what) {
    if (got == want) return;
    const std::string base = (fs::temp_directory_path() / ("locd_transfer_" + what)).string();
    std::ofstream(base + ".got") << got;
    std::ofstream(base + ".want") << want;
    ADD_FAILURE() << what << ": the states differ (diff " << base << ".want " << base << ".got)";
  }

  std::string Export(const std::string& dir, const std::string& tenant, server::TenantExportReport* r) {
    server::StoreOptions so;
    so.dir = dir;
    auto store = server::Store::Open(so);
    EXPECT_TRUE(store.ok()) << store.status().ToString();
    std::ostringstream out;
    const Status st = server::ExportTenant(**store, tenant, out, r);
    EXPECT_TRUE(st.ok()) << st.ToString();
    return out.str();
  }

  Status Import(const std::string& dir, const std::string& file, server::TenantImportReport* r, uint64_t* last_lsn) {
    server::StoreOptions so;
    so.dir = dir;
    auto store = server::Store::Open(so);
    if (!store.ok()) return store.status();
    std::istringstream in(file);
    Status st = server::ImportTenant(**store, in, r);
    *last_lsn = (*store)->LastLsn().value();
    return st;
  }

  const std::string source_dir_ = TempDir("source");
  const std::string backup_parent_ = TempDir("backup");
  const std::string target_dir_ = TempDir("target");
};

TEST_F(TenantTransferTest, AMovedTenantContinuesBitForBitAndTheTargetsTenantIsUntouched) {
  // Source: acme (moving) and beta (staying), a snapshot at a restart, then a log tail.
  TenantKeys beta;
  ProvisionTenant("beta", &beta);
  for (const char* d : {"agv-1", "agv-2"}) SetPose(Dev(d), acme_.admin, 2, 2);  // the filters track
  Drive("acme", acme_.ingest, 1, 40);
  Drive("beta", beta.ingest, 1, 40);
  StartServer(On(source_dir_));  // shutdown snapshot, recovery
  Drive("acme", acme_.ingest, 40, 70);
  SetPose(Dev("hh-1"), acme_.admin, 3, 4);
  fs::create_directories(backup_parent_);
  const std::string copy = backup_parent_ + "/copy";
  ASSERT_TRUE(server_->Backup(copy).ok());
  const std::string acme_at_backup = State("acme", acme_.read);

  // Target: its own tenant gamma, stopped.
  std::unique_ptr<server::LocdServer> source(server_.release());  // keeps running: the move's source
  TenantKeys gamma;
  StartServer(On(target_dir_));
  ProvisionTenant("gamma", &gamma);
  for (const char* d : {"agv-1", "agv-2"}) SetPose(Dev(d, "gamma"), gamma.admin, 5, 5);
  Drive("gamma", gamma.ingest, 1, 30);
  const std::string gamma_before = State("gamma", gamma.read);
  server_->Shutdown();

  server::TenantExportReport ex;
  const std::string file = Export(copy, "acme", &ex);
  EXPECT_EQ(ex.counts.devices, 3u);
  EXPECT_EQ(ex.counts.snapshots, 3u);
  EXPECT_EQ(ex.counts.keys, 3u);
  EXPECT_GT(ex.counts.log, 0u) << "the records after the snapshot (the tail) must move too";
  EXPECT_GT(ex.counts.history, 0u);
  server::TenantImportReport im;
  uint64_t last = 0;
  Status st = Import(target_dir_, file, &im, &last);
  ASSERT_TRUE(st.ok()) << st.ToString();
  EXPECT_EQ(im.counts.log, ex.counts.log);
  EXPECT_EQ(last, im.target_last_lsn_after);

  StartServer(On(target_dir_));
  EXPECT_EQ(server_->recovery().tenants, 2u);
  EXPECT_GT(server_->recovery().records_replayed, 0u);
  ASSERT_TRUE(testing::WaitFor([&] {
    grpc::ClientContext c;
    Auth(&c, acme_.read);
    v1::GetTrajectoryRequest r;
    r.set_device(Dev("agv-1"));
    v1::Trajectory tr;
    return query_->GetTrajectory(&c, r, &tr).ok();  // history loaded
  }));
  ExpectSameState(State("acme", acme_.read), acme_at_backup, "moved_tenant");
  ExpectSameState(State("gamma", gamma.read), gamma_before, "target_tenant");

  // Both continue the same way: the same events on the source and on the target.
  Drive("acme", acme_.ingest, 70, 100);
  const std::string on_target = State("acme", acme_.read, /*server_times=*/false);
  std::unique_ptr<server::LocdServer> target(server_.release());
  server_ = std::move(source);
  channel_ = grpc::CreateChannel(server_->loopback_address(), grpc::InsecureChannelCredentials());
  admin_ = v1::Admin::NewStub(channel_);
  ingest_ = v1::Ingest::NewStub(channel_);
  query_ = v1::Query::NewStub(channel_);
  Drive("acme", acme_.ingest, 70, 100);
  ExpectSameState(State("acme", acme_.read, false), on_target, "continued");
  target->Shutdown();

  // A second import of the same tenant is refused, and changes nothing.
  uint64_t before = 0;
  {
    server::StoreOptions so;
    so.dir = target_dir_;
    before = server::Store::Open(so).value()->LastLsn().value();
  }
  st = Import(target_dir_, file, &im, &last);
  EXPECT_EQ(st.code(), StatusCode::kAlreadyExists) << st.ToString();
  EXPECT_NE(st.message().find("tenant 'acme' already exists"), std::string::npos) << st.ToString();
  EXPECT_EQ(last, before);
}

TEST_F(TenantTransferTest, ADamagedOrForeignFileIsRefusedAndTheTargetIsUnchanged) {
  Drive("acme", acme_.ingest, 1, 20);
  fs::create_directories(backup_parent_);
  ASSERT_TRUE(server_->Backup(backup_parent_ + "/copy").ok());  // before any snapshot: all in the log
  server_->Shutdown();
  server::TenantExportReport ex;
  const std::string file = Export(backup_parent_ + "/copy", "acme", &ex);
  EXPECT_EQ(ex.counts.snapshots, 0u);
  EXPECT_GT(ex.counts.log, 0u);
  ASSERT_GT(file.size(), 200u);
  server::TenantImportReport im;
  uint64_t last = 0;

  std::string truncated = file.substr(0, file.size() * 2 / 3);
  Status st = Import(target_dir_, truncated, &im, &last);
  EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
  EXPECT_NE(st.message().find("truncated or damaged"), std::string::npos) << st.ToString();
  EXPECT_EQ(last, 0u);

  // One byte changed inside an entry's value: the SHA-256 of the entries no longer matches.
  std::string flipped = file;
  flipped[file.size() / 2] ^= 0x01;
  st = Import(target_dir_, flipped, &im, &last);
  EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
  EXPECT_EQ(last, 0u);

  st = Import(target_dir_, "not a transfer file", &im, &last);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << st.ToString();

  // A file whose header names another tenant than its records: refused, nothing written.
  std::istringstream in(file);
  google::protobuf::io::IstreamInputStream raw(&in);
  store::v1::TransferRecord r;
  bool eof = false;
  ASSERT_TRUE(google::protobuf::util::ParseDelimitedFromZeroCopyStream(&r, &raw, &eof));
  r.mutable_header()->set_tenant("mallory");
  std::ostringstream forged;
  {
    google::protobuf::io::OstreamOutputStream out(&forged);
    ASSERT_TRUE(google::protobuf::util::SerializeDelimitedToZeroCopyStream(r, &out));
  }
  const std::string rest = file.substr(static_cast<size_t>(raw.ByteCount()));
  st = Import(target_dir_, forged.str() + rest, &im, &last);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << st.ToString();
  EXPECT_NE(st.message().find("does not belong to tenant 'mallory'"), std::string::npos) << st.ToString();
  EXPECT_EQ(last, 0u);

  // A well-formed file (valid checksum) whose device record names another tenant: refused.
  const std::string forged_device = Rewrite(file, [](store::v1::TransferRecord::Entry* e) {
    if (e->family() != store::v1::TransferRecord::FAMILY_CATALOG || e->key().rfind("d/", 0) != 0) return;
    store::v1::DeviceRecord d;
    d.ParseFromString(e->value());
    d.set_tenant("beta");
    e->set_value(d.SerializeAsString());
  });
  st = Import(target_dir_, forged_device, &im, &last);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << st.ToString();
  EXPECT_NE(st.message().find("names another tenant"), std::string::npos) << st.ToString();
  EXPECT_EQ(last, 0u);
  // ... or whose log record is another tenant's batch.
  const std::string forged_log = Rewrite(file, [](store::v1::TransferRecord::Entry* e) {
    if (e->family() != store::v1::TransferRecord::FAMILY_LOG) return;
    store::v1::LogRecord rec;
    rec.ParseFromString(e->value());
    if (rec.has_batch()) rec.mutable_batch()->set_site("tenants/beta/sites/hall");
    e->set_value(rec.SerializeAsString());
  });
  ASSERT_NE(forged_log, file);
  st = Import(target_dir_, forged_log, &im, &last);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << st.ToString();
  EXPECT_EQ(last, 0u);
  EXPECT_TRUE(Import(target_dir_, Rewrite(file, [](auto*) {}), &im, &last).ok()) << "the rewrite itself is sound";
  fs::remove_all(target_dir_);

  // The intact file still imports.
  st = Import(target_dir_, file, &im, &last);
  EXPECT_TRUE(st.ok()) << st.ToString();
  EXPECT_EQ(im.counts.devices, 3u);
}

TEST_F(TenantTransferTest, AShutdownFlushInTheTailMovesLimitedToTheTenantsDevices) {
  server_->Shutdown();
  // A store whose log tail holds a shutdown's flush of every device (as when the shutdown
  // snapshot failed): the export keeps it for acme's devices only.
  server::StoreOptions so;
  so.dir = source_dir_;
  auto store = server::Store::Open(so);
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  {
    server::WriteSet w;
    store::v1::LogRecord rec;
    rec.set_server_ns(1);
    rec.mutable_flush_all();
    const uint64_t lsn = (*store)->LastLsn().value() + 1;
    w.Put(server::WriteSet::kLog, server::Store::LsnKey(lsn), rec.SerializeAsString());
    store::v1::TenantRecord t;
    t.set_format_version(server::Store::kFormatVersion);
    t.set_id("other");
    w.Put(server::WriteSet::kCatalog, server::Catalog::TenantKey("other"), t.SerializeAsString());
    ASSERT_TRUE((*store)->Write(w, true).ok());
  }
  std::ostringstream out;
  server::TenantExportReport ex;
  ASSERT_TRUE(server::ExportTenant(**store, "acme", out, &ex).ok());
  std::istringstream in(out.str());
  google::protobuf::io::IstreamInputStream raw(&in);
  store::v1::TransferRecord r;
  bool eof = false;
  int flushes = 0;
  while (google::protobuf::util::ParseDelimitedFromZeroCopyStream(&r, &raw, &eof)) {
    if (!r.has_entry() || r.entry().family() != store::v1::TransferRecord::FAMILY_LOG) continue;
    store::v1::LogRecord rec;
    ASSERT_TRUE(rec.ParseFromString(r.entry().value()));
    if (!rec.has_flush_all()) continue;
    ++flushes;
    std::set<std::string> devices(rec.flush_all().devices().begin(), rec.flush_all().devices().end());
    EXPECT_EQ(devices, (std::set<std::string>{Dev("agv-1"), Dev("agv-2"), Dev("hh-1")}));
  }
  EXPECT_EQ(flushes, 1);
  EXPECT_EQ(server::ExportTenant(**store, "nobody", out, &ex).code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace locd
