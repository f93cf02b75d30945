// Durability of the in-process daemon (LocdServer with a data dir): the catalog, keys and
// device state survive a restart; a second daemon on the same data dir is refused; a data dir
// that is not a locd store, or whose store is damaged, is refused naming what is wrong — never
// started empty over it. The kill -9 cases run against the real binary in
// tests/clients/e2e_determinism_test.cc (KilledAndRestartedDaemonEndsInTheSameState).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <future>
#include <tuple>

#include "core/models/radio_map_model.h"
#include "locd/v1/ingest.grpc.pb.h"
#include "server/auth.h"
#include "server/catalog.h"
#include "server/server.h"
#include "tests/server/test_server.h"

namespace locd {
namespace {

namespace fs = std::filesystem;

std::string TempDir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("locd_durability_" + std::to_string(getpid()) + "_" + name);
  fs::remove_all(p);
  return p.string();
}

server::ServerOptions Options(const std::string& dir) {
  server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.admin_key = testing::kGlobalKey;
  o.data_dir = dir;
  o.engine.workers = 2;
  o.engine.pipeline.history_interval_ns = 0;
  o.engine.snapshot_interval = std::chrono::milliseconds(0);  // only at shutdown
  return o;
}

TEST(Durability, CatalogKeysAndPosesSurviveARestart) {
  const std::string dir = TempDir("restart");
  std::string secret;
  Vec3 pose_before;
  {
    server::LocdServer s(Options(dir));
    ASSERT_TRUE(s.Start().ok());
    ASSERT_TRUE(s.catalog().CreateTenant("acme", "Acme").ok());
    ASSERT_TRUE(s.keys().Create("acme", server::Role::kRead, "reader", &secret).ok());
    SiteMapSpec map;
    map.tags.push_back({"T1", Vec2(0, 0), 0});
    map.tags.push_back({"T2", Vec2(1, 0), 0});
    ASSERT_TRUE(s.catalog().CreateSite("acme", "dc", "DC", &map).ok());
    DeviceSpec spec;
    spec.config.filter.kind = "odometry";
    auto d = s.catalog().CreateDevice("acme", "dc", "agv", spec);
    ASSERT_TRUE(d.ok()) << d.status().ToString();
    std::promise<StatusOr<std::shared_ptr<const server::PoseSnapshot>>> p;
    s.engine().SetPose(d->device, NanosFromSeconds(1.0), Vec3(2, 3, 0.5), Mat3::Identity() * 0.01,
                       [&](auto r) { p.set_value(std::move(r)); });
    auto r = p.get_future().get();
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    pose_before = (*r)->est.pose;
    s.Shutdown();
  }
  server::LocdServer s(Options(dir));
  ASSERT_TRUE(s.Start().ok());
  EXPECT_EQ(s.recovery().tenants, 1u);
  EXPECT_EQ(s.recovery().devices, 1u);
  EXPECT_EQ(s.recovery().snapshots, 1u);  // the shutdown snapshot
  auto principal = s.keys().Authenticate(secret);
  ASSERT_TRUE(principal.ok()) << "the API key did not survive the restart";
  EXPECT_EQ(principal->tenant, "acme");
  auto site = s.catalog().FindSite("acme", "dc");
  ASSERT_TRUE(site.ok());
  EXPECT_EQ((*site)->map().map->tags().size(), 2u);
  auto dev = s.catalog().FindDevice("acme", "dc", "agv");
  ASSERT_TRUE(dev.ok());
  const auto latest = (*dev)->latest();
  EXPECT_EQ(latest->est.status, TrackStatus::kTracking);
  EXPECT_EQ(latest->est.pose, pose_before);  // bit for bit
  s.Shutdown();
  fs::remove_all(dir);
}

// A site's radio map is stored with its map and a device's Wi-Fi counters (readings of
// foreign APs, outliers) with its state: both come back after a restart.
TEST(Durability, RadioMapAndWifiCountersSurviveARestart) {
  const std::string dir = TempDir("radio");
  SiteMapSpec map;
  for (auto [id, x, y] : {std::tuple{"ap1", 0.0, 0.0}, {"ap2", 10.0, 0.0}, {"ap3", 5.0, 10.0}})
    map.access_points.push_back({id, Vec2(x, y), -40, 3.0, 4.0});
  RadioMapSpec rm;
  rm.pitch = 5;
  for (int b = 0; b < 3; ++b)
    for (int a = 0; a < 3; ++a) {
      RadioMapNode n{Vec2(5.0 * a, 5.0 * b), {}};
      for (const AccessPoint& ap : map.access_points)
        n.readings.push_back({ap.id, -40 - 30 * std::log10(std::max(1.0, (n.pos - ap.pos).norm())), 1.5, 4});
      rm.nodes.push_back(std::move(n));
    }
  map.radio_map = rm;
  auto stats = [](server::LocdServer& s) {
    auto dev = s.catalog().FindDevice("acme", "dc", "hh");
    EXPECT_TRUE(dev.ok());
    return dev.ok() ? (*dev)->stats() : server::DeviceStatsSnapshot{};
  };
  server::DeviceStatsSnapshot before;
  {
    server::LocdServer s(Options(dir));
    ASSERT_TRUE(s.Start().ok());
    ASSERT_TRUE(s.catalog().CreateTenant("acme", "Acme").ok());
    ASSERT_TRUE(s.catalog().CreateSite("acme", "dc", "DC", &map).ok());
    DeviceSpec spec;
    spec.kind = DeviceKind::kHandheld;
    spec.config.filter.kind = "ekf_wifi_bias";
    spec.config.filter.wifi_use_radio_map = true;
    ASSERT_TRUE(s.catalog().CreateDevice("acme", "dc", "hh", spec).ok());
    auto ch = grpc::CreateChannel(s.loopback_address(), grpc::InsecureChannelCredentials());
    auto ingest = v1::Ingest::NewStub(ch);
    v1::EventBatch b;
    b.set_site("tenants/acme/sites/dc");
    b.set_flush(true);
    for (int i = 1; i <= 40; ++i) {
      v1::Event e;
      e.set_device("hh");
      e.set_seq(static_cast<uint64_t>(i));
      testing::SetTime(0.1 * i, e.mutable_time());
      if (i % 10 == 0) {
        for (const AccessPoint& ap : map.access_points) {
          auto* r = e.mutable_wifi()->add_readings();
          r->set_ap_id(ap.id);
          r->set_rssi_dbm(-40 - 30 * std::log10((Vec2(4, 6) - ap.pos).norm()) - (i == 40 && ap.id == "ap2" ? 45 : 0));
        }
        auto* foreign = e.mutable_wifi()->add_readings();  // a neighbour's network
        foreign->set_ap_id("de:ad:be:ef:00:0" + std::to_string(i / 10));
        foreign->set_rssi_dbm(-80);
      } else {
        e.mutable_imu()->set_dvx(0.0);
      }
      *b.add_events() = e;
    }
    grpc::ClientContext c;
    c.AddMetadata("authorization", std::string("Bearer ") + testing::kGlobalKey);
    c.AddMetadata("x-tenant", "acme");
    v1::IngestAck ack;
    grpc::Status st = ingest->WriteEvents(&c, b, &ack);
    ASSERT_TRUE(st.ok()) << st.error_message();
    ASSERT_EQ(ack.rejected_count(), 0u) << (ack.rejected_size() ? ack.rejected(0).message() : "");
    before = stats(s);
    EXPECT_EQ(before.events_applied, 40u);
    EXPECT_EQ(before.wifi_readings_ignored, 4u);  // one foreign AP per scan
    EXPECT_GE(before.wifi_readings_gated, 1u);     // the 45 dB spike of the last scan
    s.Shutdown();
  }
  server::LocdServer s(Options(dir));
  ASSERT_TRUE(s.Start().ok());
  auto site = s.catalog().FindSite("acme", "dc");
  ASSERT_TRUE(site.ok());
  const auto& m = (*site)->map().map;
  ASSERT_TRUE(m->spec().radio_map.has_value());
  ASSERT_NE(m->radio_map(), nullptr);
  EXPECT_EQ(m->spec().radio_map->nodes.size(), 9u);
  EXPECT_EQ(m->radio_map()->h(1, Vec2(2.5, 7.5)), RadioMapModel::Create(*m, rm).value()->h(1, Vec2(2.5, 7.5)));
  const server::DeviceStatsSnapshot after = stats(s);
  EXPECT_EQ(after.events_applied, before.events_applied);
  EXPECT_EQ(after.wifi_readings_ignored, before.wifi_readings_ignored);
  EXPECT_EQ(after.wifi_readings_gated, before.wifi_readings_gated);
  s.Shutdown();
  fs::remove_all(dir);
}

TEST(Durability, ASecondDaemonOnTheSameDataDirIsRefused) {
  const std::string dir = TempDir("second");
  server::LocdServer a(Options(dir));
  ASSERT_TRUE(a.Start().ok());
  server::LocdServer b(Options(dir));
  const Status st = b.Start();
  EXPECT_EQ(st.code(), StatusCode::kFailedPrecondition) << st.ToString();
  EXPECT_NE(st.message().find("in use by another locd"), std::string::npos) << st.ToString();
  a.Shutdown();
  fs::remove_all(dir);
}

TEST(Durability, ADirectoryThatIsNotAStoreIsRefused) {
  const std::string dir = TempDir("foreign");
  fs::create_directories(dir);
  std::ofstream(dir + "/notes.txt") << "someone else's data";
  server::LocdServer s(Options(dir));
  const Status st = s.Start();
  EXPECT_EQ(st.code(), StatusCode::kFailedPrecondition) << st.ToString();
  EXPECT_NE(st.message().find("holds no locd store"), std::string::npos) << st.ToString();
  EXPECT_TRUE(fs::exists(dir + "/notes.txt"));
  fs::remove_all(dir);
}

TEST(Durability, ADamagedStoreIsRefusedNamingTheFile) {
  const std::string dir = TempDir("damaged");
  {
    server::LocdServer s(Options(dir));
    ASSERT_TRUE(s.Start().ok());
    ASSERT_TRUE(s.catalog().CreateTenant("acme", "Acme").ok());
    s.Shutdown();
  }
  // The store's CURRENT file names its manifest; remove what it names.
  std::ifstream in(dir + "/CURRENT");
  std::string manifest;
  std::getline(in, manifest);
  ASSERT_FALSE(manifest.empty());
  fs::remove(dir + "/" + manifest);
  server::LocdServer s(Options(dir));
  const Status st = s.Start();
  EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
  EXPECT_NE(st.message().find(dir), std::string::npos) << st.ToString();
  fs::remove_all(dir);
}

TEST(Durability, BackupOverGrpcRestoresTheStateAtTheBackup) {
  const std::string dir = TempDir("backup_src");
  const std::string parent = TempDir("backup_dst");
  fs::create_directories(parent);
  const std::string copy = parent + "/copy";
  {
    server::LocdServer s(Options(dir));
    ASSERT_TRUE(s.Start().ok());
    ASSERT_TRUE(s.catalog().CreateTenant("acme", "Acme").ok());
    SiteMapSpec map;
    map.tags.push_back({"T1", Vec2(0, 0), 0});
    map.tags.push_back({"T2", Vec2(1, 0), 0});
    ASSERT_TRUE(s.catalog().CreateSite("acme", "dc", "DC", &map).ok());
    DeviceSpec spec;
    spec.config.filter.kind = "odometry";
    ASSERT_TRUE(s.catalog().CreateDevice("acme", "dc", "agv", spec).ok());  // a log record (install)
    auto channel = grpc::CreateChannel(s.loopback_address(), grpc::InsecureChannelCredentials());
    auto admin = v1::Admin::NewStub(channel);
    auto call = [&](const std::string& d, v1::BackupResponse* r) {
      grpc::ClientContext ctx;
      ctx.AddMetadata("authorization", std::string("Bearer ") + testing::kGlobalKey);
      ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
      v1::BackupRequest req;
      req.set_directory(d);
      return admin->Backup(&ctx, req, r);
    };
    v1::BackupResponse r;
    grpc::Status gs = call(copy, &r);
    ASSERT_TRUE(gs.ok()) << gs.error_message();
    EXPECT_GT(r.bytes(), 0u);
    EXPECT_GT(r.last_lsn(), 0u);
    gs = call(copy, &r);  // exists now
    EXPECT_EQ(gs.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << gs.error_message();
    // Not in the backup.
    ASSERT_TRUE(s.catalog().CreateTenant("later", "Later").ok());
    s.Shutdown();
  }
  server::LocdServer restored(Options(copy));
  ASSERT_TRUE(restored.Start().ok());
  EXPECT_TRUE(restored.catalog().GetTenant("acme").ok());
  EXPECT_TRUE(restored.catalog().FindDevice("acme", "dc", "agv").ok());
  EXPECT_EQ(restored.catalog().GetTenant("later").status().code(), StatusCode::kNotFound);
  restored.Shutdown();
  fs::remove_all(dir);
  fs::remove_all(parent);
}

TEST(Durability, AnEphemeralDaemonHasNoBackup) {
  server::LocdServer s(Options(""));
  ASSERT_TRUE(s.Start().ok());
  EXPECT_EQ(s.Backup(TempDir("nothing")).status().code(), StatusCode::kFailedPrecondition);
  s.Shutdown();
}

}  // namespace
}  // namespace locd
