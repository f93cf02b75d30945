// `locd --demo` end to end (its simulated fleet streams over real gRPC on loopback), and the
// locctl verbs against it: list, get, watch (bounded), history, set-pose, apply, simulate.
// Finally SIGTERM ends the daemon (and its fleet) cleanly with streams open.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <thread>

#include "clients/client/convert.h"
#include "tests/clients/locd_harness.h"

namespace locd {
namespace {

namespace v1 = locd::v1;

constexpr char kAdminKey[] = "test-admin-key-0123456789";
constexpr char kDemoKey[] = "test-demo-key-0123456789";
constexpr char kSite[] = "tenants/demo/sites/warehouse";

class DemoCliTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    locd_ = new testing::LocdProcess({"--demo", "--admin-key", kAdminKey, "--demo-key", kDemoKey}, "locd_demo");
    ASSERT_TRUE(locd_->WaitReady(kAdminKey)) << locd_->Output();
  }
  static void TearDownTestSuite() {
    delete locd_;
    locd_ = nullptr;
  }

  // Runs locctl against the demo; returns its exit code and output.
  int Locctl(std::vector<std::string> args, std::string* out, const std::string& key = kDemoKey) {
    std::vector<std::string> argv = {LOCCTL_BIN, "--server", locd_->address(), "--key", key};
    argv.insert(argv.end(), args.begin(), args.end());
    return testing::RunProgram(argv, testing::TempPath("locctl.out"), out, 120);
  }

  // Waits until every demo device has applied events (bounded).
  nlohmann::json WaitForLiveFleet() {
    nlohmann::json j;
    for (int i = 0; i < 100; ++i) {
      std::string out;
      if (Locctl({"--json", "list", kSite}, &out) == 0) {
        j = nlohmann::json::parse(out, nullptr, false);
        bool all = j.contains("poses") && j["poses"].size() >= 6;
        for (const auto& p : j["poses"]) all = all && std::stoull(p.value("seq", std::string("0"))) > 0;
        if (all) return j;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    return j;
  }

  static testing::LocdProcess* locd_;
};

testing::LocdProcess* DemoCliTest::locd_ = nullptr;

TEST_F(DemoCliTest, PrintsAddressKeyAndCommands) {
  // The banner comes after the demo is provisioned and its fleet simulated, which can be after
  // the server first answers (WaitReady): wait for it, bounded.
  std::string out = locd_->Output();
  for (int i = 0; i < 300 && out.find("locctl --server") == std::string::npos; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    out = locd_->Output();
  }
  EXPECT_NE(out.find(locd_->address()), std::string::npos) << out;
  EXPECT_NE(out.find(kDemoKey), std::string::npos) << out;
  EXPECT_NE(out.find("locctl --server"), std::string::npos) << out;
}

TEST_F(DemoCliTest, FleetStreamsLiveData) {
  nlohmann::json j = WaitForLiveFleet();
  ASSERT_TRUE(j.contains("poses")) << j.dump();
  ASSERT_GE(j["poses"].size(), 6u) << j.dump();
  // Give the filters time to localize: vehicles by two tags, handhelds by Wi-Fi.
  int tracking = 0;
  for (int i = 0; i < 100 && tracking < 6; ++i) {
    std::string out;
    ASSERT_EQ(Locctl({"--json", "list", kSite, "--status", "tracking"}, &out), 0) << out;
    tracking = static_cast<int>(nlohmann::json::parse(out)["poses"].size());
    if (tracking < 6) std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  EXPECT_EQ(tracking, 6) << locd_->Output();

  std::string out;
  ASSERT_EQ(Locctl({"list", kSite, "--kind", "vehicle"}, &out), 0) << out;
  EXPECT_NE(out.find("agv-1"), std::string::npos) << out;
  EXPECT_EQ(out.find("hh-1"), std::string::npos) << out;
  ASSERT_EQ(Locctl({"get", std::string(kSite) + "/devices/agv-1"}, &out), 0) << out;
  EXPECT_NE(out.find("agv-1"), std::string::npos);
  ASSERT_EQ(Locctl({"--json", "get", "--stats", std::string(kSite) + "/devices/hh-1"}, &out), 0) << out;
  EXPECT_GT(std::stoull(nlohmann::json::parse(out)["events_applied"].get<std::string>()), 0u) << out;
}

TEST_F(DemoCliTest, WatchIsBoundedByCountAndDuration) {
  WaitForLiveFleet();
  std::string out;
  ASSERT_EQ(Locctl({"--json", "watch", kSite, "--count", "30"}, &out), 0) << out;
  int lines = 0;
  for (size_t p = 0; (p = out.find('\n', p)) != std::string::npos; ++p) ++lines;
  EXPECT_EQ(lines, 30) << out;
  EXPECT_NE(out.find("\"pose\""), std::string::npos);
  ASSERT_EQ(Locctl({"watch", kSite, "--lines", "--device", "agv-2", "--duration", "1.5"}, &out), 0) << out;
  EXPECT_NE(out.find("agv-2"), std::string::npos) << out;
  EXPECT_EQ(out.find("agv-1 "), std::string::npos) << out;
}

TEST_F(DemoCliTest, HistoryAndSetPose) {
  WaitForLiveFleet();
  std::this_thread::sleep_for(std::chrono::seconds(1));
  const std::string dev = std::string(kSite) + "/devices/agv-3";
  std::string out;
  ASSERT_EQ(Locctl({"--json", "history", dev}, &out), 0) << out;
  auto tr = nlohmann::json::parse(out);
  ASSERT_GE(tr["poses"].size(), 3u) << out;
  const std::string t = tr["poses"][tr["poses"].size() / 2]["time"];
  ASSERT_EQ(Locctl({"--json", "history", dev, "--at", t}, &out), 0) << out;
  EXPECT_EQ(nlohmann::json::parse(out)["time"], t);
  // The whole fleet at that time (ListPoses with time): agv-3 at exactly that history entry.
  ASSERT_EQ(Locctl({"--json", "list", kSite, "--at", t}, &out), 0) << out;
  const auto fleet = nlohmann::json::parse(out);
  bool found = false;
  for (const auto& p : fleet["poses"])
    if (p["device"] == dev) found = p["time"] == t;
  EXPECT_TRUE(found) << out;
  EXPECT_TRUE(fleet.contains("missing")) << out;
  ASSERT_EQ(Locctl({"--json", "set-pose", dev, "--x", "20", "--y", "4", "--theta", "0"}, &out), 0) << out;
  EXPECT_EQ(nlohmann::json::parse(out)["status"], "TRACK_STATUS_TRACKING") << out;
  EXPECT_NE(Locctl({"history", dev, "--at", "not-a-time"}, &out), 0);
  EXPECT_NE(out.find("--at"), std::string::npos) << out;
}

TEST_F(DemoCliTest, ApplyExampleIsIdempotent) {
  const std::string file = std::string(LOCD_SOURCE_DIR) + "/deploy/examples/warehouse.yaml";
  std::string out;
  ASSERT_EQ(Locctl({"apply", file}, &out, kAdminKey), 0) << out;
  EXPECT_NE(out.find("site tenants/acme/sites/dortmund created"), std::string::npos) << out;
  EXPECT_NE(out.find("device tenants/acme/sites/dortmund/devices/agv-2 created"), std::string::npos) << out;
  ASSERT_EQ(Locctl({"apply", file}, &out, kAdminKey), 0) << out;
  EXPECT_NE(out.find("map tenants/acme/sites/dortmund/map replaced"), std::string::npos) << out;
  EXPECT_NE(out.find("agv-1 unchanged"), std::string::npos) << out;
  // The demo key belongs to tenant demo: another tenant's site is refused.
  EXPECT_NE(Locctl({"--json", "list", "tenants/acme/sites/dortmund", "--devices"}, &out), 0) << out;
  EXPECT_NE(out.find("PERMISSION_DENIED"), std::string::npos) << out;
  ASSERT_EQ(Locctl({"--json", "list", "tenants/acme/sites/dortmund", "--devices"}, &out, kAdminKey), 0) << out;
  EXPECT_EQ(nlohmann::json::parse(out)["devices"].size(), 3u) << out;
}

TEST_F(DemoCliTest, SimulateProvisionsStreamsAndReports) {
  std::string out;
  ASSERT_EQ(Locctl({"--json", "simulate", "--tenant", "demo", "--vehicles", "3", "--handhelds", "2", "--duration", "2",
                    "--watch-latency"},
                   &out),
            0)
      << out;
  auto j = nlohmann::json::parse(out.substr(out.find('{')));
  EXPECT_GT(j["sent_events_per_s"].get<double>(), 0.5 * j["offered_events_per_s"].get<double>()) << out;
  EXPECT_EQ(j["refused"], 0) << out;
  EXPECT_EQ(j["rejected"], 0) << out;
  EXPECT_GT(j["ack_latency_ms"]["samples"].get<int>(), 10) << out;
  EXPECT_GT(j["ack_latency_ms"]["p99"].get<double>(), 0) << out;
  EXPECT_GE(j["ack_latency_ms"]["p99"].get<double>(), j["ack_latency_ms"]["p50"].get<double>());
}

// --warmup: streamed first, left out of the figures: the events counted are those of
// --duration alone (3 vehicles x 383 events/s x 1 s, not x 2 s).
TEST_F(DemoCliTest, SimulateWarmupIsLeftOutOfTheFigures) {
  std::string out;
  ASSERT_EQ(Locctl({"--json", "simulate", "--tenant", "demo", "--vehicles", "3", "--warmup", "1", "--duration", "1"},
                   &out),
            0)
      << out;
  auto j = nlohmann::json::parse(out.substr(out.find('{')));
  EXPECT_EQ(j["warmup_s"].get<double>(), 1.0) << out;
  const double per_s = j["offered_events_per_s"].get<double>();
  const double sent = j["events_sent"].get<double>();
  EXPECT_GT(sent, 0.6 * per_s) << out;
  EXPECT_LT(sent, 1.4 * per_s) << out;  // without the warm-up's second
  EXPECT_EQ(j["refused"], 0) << out;
  EXPECT_GT(j["ack_latency_ms"]["samples"].get<int>(), 5) << out;
  EXPECT_NE(Locctl({"simulate", "--tenant", "demo", "--vehicles", "1", "--warmup", "-1", "--duration", "1"}, &out), 0);
  EXPECT_NE(out.find("--warmup"), std::string::npos) << out;
}

TEST_F(DemoCliTest, UsageErrorsAreClear) {
  std::string out;
  EXPECT_NE(Locctl({"list", kSite, "--bbox", "1,2,3"}, &out), 0);
  EXPECT_NE(out.find("--bbox"), std::string::npos) << out;
  EXPECT_NE(Locctl({"get", "tenants/demo/sites/warehouse/devices/nope"}, &out), 0);
  EXPECT_NE(out.find("NOT_FOUND"), std::string::npos) << out;
  EXPECT_NE(Locctl({"list", kSite}, &out, "wrong-key-0123456789"), 0);
  EXPECT_NE(out.find("UNAUTHENTICATED"), std::string::npos) << out;
}

// Last (gtest runs tests in order within a suite): SIGTERM with the fleet streaming and a
// watcher open ends the daemon with exit code 0.
TEST_F(DemoCliTest, ZzSigtermShutsDownCleanly) {
  WaitForLiveFleet();
  testing::ChildProcess watcher({LOCCTL_BIN, "--server", locd_->address(), "--key", kDemoKey, "watch", kSite,
                                 "--lines", "--duration", "60"},
                                testing::TempPath("watch.out"));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  locd_->process().Signal(SIGTERM);
  EXPECT_EQ(locd_->process().Wait(30), 0) << locd_->Output();
  const int wrc = watcher.Wait(30);
  EXPECT_GE(wrc, 0) << "watcher did not end after the daemon stopped";
}

}  // namespace
}  // namespace locd
