// The locctl verbs that change a fleet wholesale or watch it live, against a real `locd` on a
// free loopback port: apply --prune (and its dry run), delete (devices, sites, tenants, API
// keys; confirmation for what cascades), top (a live table whose rates come from the seq
// advance), and the progress line of simulate.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <fstream>
#include <thread>

#include "tests/clients/locd_harness.h"

namespace locd {
namespace {

namespace v1 = locd::v1;

constexpr char kAdminKey[] = "test-admin-key-0123456789";

std::string WriteFile(const std::string& name, const std::string& text) {
  const std::string path = testing::TempPath(name);
  std::ofstream(path) << text;
  return path;
}

std::string SiteYaml(const std::string& site, const std::vector<std::string>& vehicles) {
  std::string y = "  - name: tenants/ops/sites/" + site + "\n    map:\n      tag_grids:\n"
                  "        - {id_prefix: T, origin: [0, 0], pitch: 0.5, rows: 11, cols: 11, sigma: 0.003}\n"
                  "    devices:\n";
  for (const auto& v : vehicles) y += "      - {id: " + v + ", kind: vehicle}\n";
  return y;
}

class LocctlManageTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    locd_ = new testing::LocdProcess({"--admin-key", kAdminKey}, "locd_manage");
    ASSERT_TRUE(locd_->WaitReady(kAdminKey)) << locd_->Output();
  }
  static void TearDownTestSuite() {
    delete locd_;
    locd_ = nullptr;
  }

  int Locctl(std::vector<std::string> args, std::string* out, const std::string& key = kAdminKey) {
    std::vector<std::string> argv = {LOCCTL_BIN, "--server", locd_->address(), "--key", key};
    argv.insert(argv.end(), args.begin(), args.end());
    return testing::RunProgram(argv, testing::TempPath("locctl_manage.out"), out, 120);
  }

  std::vector<std::string> DeviceIds(const std::string& site) {
    std::string out;
    EXPECT_EQ(Locctl({"--json", "list", site, "--devices"}, &out), 0) << out;
    std::vector<std::string> ids;
    const auto j = nlohmann::json::parse(out);  // not a temporary: the loop holds references into it
    for (const auto& d : j["devices"]) {
      const std::string n = d["name"];
      ids.push_back(n.substr(n.rfind('/') + 1));
    }
    return ids;
  }
  std::vector<std::string> SiteNames() {
    std::string out;
    EXPECT_EQ(Locctl({"--json", "list", "tenants/ops"}, &out), 0) << out;
    std::vector<std::string> names;
    const auto j = nlohmann::json::parse(out);
    for (const auto& s : j["sites"]) names.push_back(s["name"]);
    return names;
  }

  static testing::LocdProcess* locd_;
};

testing::LocdProcess* LocctlManageTest::locd_ = nullptr;

TEST_F(LocctlManageTest, ApplyPruneDeletesWhatTheFileNoLongerDeclaresAndDryRunDeletesNothing) {
  const std::string full = WriteFile("prune_full.yaml", "tenants:\n  - id: ops\nsites:\n" +
                                                            SiteYaml("hall", {"agv-1", "agv-2", "agv-3"}) +
                                                            SiteYaml("yard", {"agv-9"}));
  std::string out;
  ASSERT_EQ(Locctl({"apply", full}, &out), 0) << out;
  ASSERT_EQ(DeviceIds("tenants/ops/sites/hall").size(), 3u);

  // The file drops agv-3 and the whole yard site.
  const std::string smaller =
      WriteFile("prune_smaller.yaml", "tenants:\n  - id: ops\nsites:\n" + SiteYaml("hall", {"agv-1", "agv-2"}));
  ASSERT_EQ(Locctl({"--json", "apply", smaller, "--prune", "--dry-run"}, &out), 0) << out;
  auto j = nlohmann::json::parse(out);
  int would = 0;
  for (const auto& a : j["actions"])
    if (a["action"] == "would delete") {
      ++would;
      EXPECT_TRUE(a["name"] == "tenants/ops/sites/hall/devices/agv-3" || a["name"] == "tenants/ops/sites/yard")
          << a.dump();
    }
  EXPECT_EQ(would, 2) << out;
  EXPECT_EQ(DeviceIds("tenants/ops/sites/hall").size(), 3u) << "a dry run deleted something";
  EXPECT_EQ(SiteNames().size(), 2u);

  // Without --prune, apply never deletes.
  ASSERT_EQ(Locctl({"apply", smaller}, &out), 0) << out;
  EXPECT_EQ(DeviceIds("tenants/ops/sites/hall").size(), 3u);

  ASSERT_EQ(Locctl({"apply", smaller, "--prune"}, &out), 0) << out;
  EXPECT_NE(out.find("device tenants/ops/sites/hall/devices/agv-3 deleted"), std::string::npos) << out;
  EXPECT_NE(out.find("site tenants/ops/sites/yard deleted"), std::string::npos) << out;
  EXPECT_EQ(DeviceIds("tenants/ops/sites/hall"), (std::vector<std::string>{"agv-1", "agv-2"}));
  EXPECT_EQ(SiteNames(), (std::vector<std::string>{"tenants/ops/sites/hall"}));
  // Pruning again finds nothing to do.
  ASSERT_EQ(Locctl({"--json", "apply", smaller, "--prune"}, &out), 0) << out;
  EXPECT_EQ(out.find("deleted"), std::string::npos) << out;
}

// The radio map workflow of an operator: `locctl calibrate --radio-map-pitch --apply` builds
// the site's radio map from a survey and stores it in the map; a device on the radio map runs;
// re-applying the site's file (which has no radio map) keeps it; `radio_map: none` is refused
// while the device uses it.
TEST_F(LocctlManageTest, CalibrateStoresTheRadioMapAndApplyKeepsIt) {
  const std::string head =
      "tenants:\n  - id: radio\nsites:\n  - name: tenants/radio/sites/room\n    map:\n      access_points:\n"
      "        - {id: ap1, x: 0, y: 0, a_dbm: -40, n: 3, r_db2: 4}\n"
      "        - {id: ap2, x: 10, y: 0, a_dbm: -40, n: 3, r_db2: 4}\n"
      "        - {id: ap3, x: 5, y: 10, a_dbm: -40, n: 3, r_db2: 4}\n";
  const std::string devices = "    devices:\n      - {id: hh, kind: handheld, filter: 'pf_wifi:200:radio_map'}\n";
  std::string out;
  ASSERT_EQ(Locctl({"apply", WriteFile("radio_site.yaml", head)}, &out), 0) << out;
  // Before the survey, the device cannot run on a radio map.
  EXPECT_NE(Locctl({"apply", WriteFile("radio_dev0.yaml", head + devices)}, &out), 0) << out;
  EXPECT_NE(out.find("the site map has no radio map"), std::string::npos) << out;

  std::string samples;
  const double aps[3][2] = {{0, 0}, {10, 0}, {5, 10}};
  for (int b = 0; b <= 5; ++b)
    for (int a = 0; a <= 5; ++a)
      for (int i = 0; i < 3; ++i)
        for (int k = 0; k < 3; ++k) {
          const double x = 1 + 2.0 * a, y = 1 + 2.0 * b;
          const double rssi = -40 - 30 * std::log10(std::hypot(x - aps[i][0], y - aps[i][1])) + (k - 1);
          samples += nlohmann::json({{"x", x}, {"y", y}, {"ap_id", "ap" + std::to_string(i + 1)}, {"rssi_dbm", rssi}}).dump() + "\n";
        }
  const std::string survey = WriteFile("radio_survey.jsonl", samples);
  EXPECT_EQ(Locctl({"calibrate", "tenants/radio/sites/room", survey, "--radio-map-pitch", "3"}, &out), 1) << out;
  EXPECT_NE(out.find("is not on the 3 m grid"), std::string::npos) << out;
  ASSERT_EQ(Locctl({"calibrate", "tenants/radio/sites/room", survey, "--radio-map-pitch", "2", "--apply"}, &out), 0) << out;
  EXPECT_NE(out.find("radio map: 36 nodes, 108 readings on a 2 m grid"), std::string::npos) << out;
  EXPECT_NE(out.find("stored in tenants/radio/sites/room/map, revision 3"), std::string::npos) << out;

  ASSERT_EQ(Locctl({"apply", WriteFile("radio_dev.yaml", head + devices)}, &out), 0) << out;
  EXPECT_NE(out.find("radio map kept (36 nodes)"), std::string::npos) << out;
  ASSERT_EQ(Locctl({"--json", "get", "tenants/radio/sites/room/devices/hh", "--config"}, &out), 0) << out;
  const auto dev = nlohmann::json::parse(out);
  EXPECT_EQ(dev["filter"]["kind"], "pf_wifi") << out;
  EXPECT_EQ(dev["filter"]["wifi_radio_map"], true) << out;
  ASSERT_EQ(Locctl({"--json", "get", "tenants/radio/sites/room/map"}, &out), 0) << out;
  const auto map = nlohmann::json::parse(out);
  EXPECT_EQ(map["revision"], "4") << out;  // site 1, apply 2, calibrate 3, apply 4
  EXPECT_EQ(map["radio_map"]["nodes"].size(), 36u);
  ASSERT_EQ(Locctl({"get", "tenants/radio/sites/room/map"}, &out), 0) << out;
  EXPECT_NE(out.find("radio map: 36 nodes, 108 readings, 2 m grid"), std::string::npos) << out;

  // A file that drops an access point the kept radio map names: refused, and the error says
  // that the radio map is the site's (kept), not the file's.
  const std::string two_aps = head.substr(0, head.rfind("        - {id: ap3")) + devices;
  EXPECT_NE(Locctl({"apply", WriteFile("radio_two.yaml", two_aps)}, &out), 0) << out;
  EXPECT_NE(out.find("unknown access point 'ap3'"), std::string::npos) << out;
  EXPECT_NE(out.find("the map kept the site's radio map"), std::string::npos) << out;
  const std::string none = head + "      radio_map: none\n" + devices;
  EXPECT_NE(Locctl({"apply", WriteFile("radio_none.yaml", none)}, &out), 0) << out;
  EXPECT_NE(out.find("FAILED_PRECONDITION"), std::string::npos) << out;
  EXPECT_NE(out.find("no radio map"), std::string::npos) << out;
  ASSERT_EQ(Locctl({"--json", "get", "tenants/radio/sites/room/map"}, &out), 0) << out;
  EXPECT_EQ(nlohmann::json::parse(out)["radio_map"]["nodes"].size(), 36u);
}

TEST_F(LocctlManageTest, DeleteNeedsConfirmationForWhatCascadesAndChecksEveryNameFirst) {
  const std::string file =
      WriteFile("delete.yaml", "tenants:\n  - id: ops\nsites:\n" + SiteYaml("del", {"agv-1", "agv-2"}));
  std::string out;
  ASSERT_EQ(Locctl({"apply", file}, &out), 0) << out;

  // A device goes at once.
  ASSERT_EQ(Locctl({"delete", "tenants/ops/sites/del/devices/agv-1"}, &out), 0) << out;
  EXPECT_NE(out.find("deleted tenants/ops/sites/del/devices/agv-1"), std::string::npos) << out;
  EXPECT_EQ(DeviceIds("tenants/ops/sites/del"), (std::vector<std::string>{"agv-2"}));
  EXPECT_NE(Locctl({"delete", "tenants/ops/sites/del/devices/agv-1"}, &out), 0);
  EXPECT_NE(out.find("NOT_FOUND"), std::string::npos) << out;

  // A bad name anywhere: nothing is deleted.
  EXPECT_NE(Locctl({"delete", "tenants/ops/sites/del/devices/agv-2", "tenants/ops/bogus/x"}, &out), 0);
  EXPECT_NE(out.find("INVALID_ARGUMENT"), std::string::npos) << out;
  EXPECT_NE(out.find("tenants/ops/bogus/x"), std::string::npos) << out;
  EXPECT_EQ(DeviceIds("tenants/ops/sites/del").size(), 1u);

  // A site takes its devices: without --yes (not a terminal) it is refused, naming what it takes.
  EXPECT_NE(Locctl({"delete", "tenants/ops/sites/del"}, &out), 0);
  EXPECT_NE(out.find("FAILED_PRECONDITION"), std::string::npos) << out;
  EXPECT_NE(out.find("1 device(s)"), std::string::npos) << out;
  EXPECT_NE(out.find("--yes"), std::string::npos) << out;
  EXPECT_EQ(DeviceIds("tenants/ops/sites/del").size(), 1u);
  ASSERT_EQ(Locctl({"--json", "delete", "--yes", "tenants/ops/sites/del"}, &out), 0) << out;
  EXPECT_EQ(nlohmann::json::parse(out)["deleted"][0], "tenants/ops/sites/del") << out;
  EXPECT_NE(Locctl({"get", "tenants/ops/sites/del"}, &out), 0);
  EXPECT_NE(out.find("NOT_FOUND"), std::string::npos) << out;
}

TEST_F(LocctlManageTest, DeletedApiKeyStopsWorkingAndTenantDeletionCascades) {
  auto c = locd_->Connect(kAdminKey);
  {
    v1::CreateTenantRequest req;
    req.set_tenant_id("gone");
    v1::Tenant t;
    auto ctx = c->NewContext("", 10);
    ASSERT_TRUE(c->admin().CreateTenant(ctx.get(), req, &t).ok());
  }
  v1::CreateApiKeyResponse key;
  {
    v1::CreateApiKeyRequest req;
    req.set_parent("tenants/gone");
    req.mutable_api_key()->set_role(v1::ROLE_READ);
    auto ctx = c->NewContext("", 10);
    grpc::Status s = c->admin().CreateApiKey(ctx.get(), req, &key);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  std::string out;
  ASSERT_EQ(Locctl({"list", "tenants/gone"}, &out, key.secret()), 0) << out;
  ASSERT_EQ(Locctl({"delete", key.api_key().name()}, &out), 0) << out;
  EXPECT_NE(Locctl({"list", "tenants/gone"}, &out, key.secret()), 0);
  EXPECT_NE(out.find("UNAUTHENTICATED"), std::string::npos) << out;

  EXPECT_NE(Locctl({"delete", "tenants/gone"}, &out), 0);
  EXPECT_NE(out.find("0 site(s)"), std::string::npos) << out;
  ASSERT_EQ(Locctl({"delete", "-y", "tenants/gone"}, &out), 0) << out;
  EXPECT_NE(Locctl({"get", "tenants/gone"}, &out), 0);
  EXPECT_NE(out.find("NOT_FOUND"), std::string::npos) << out;
}

TEST_F(LocctlManageTest, TopShowsLiveRatesAndSimulateShowsProgress) {
  const std::string site = "tenants/sim/sites/top";
  testing::ChildProcess sim({LOCCTL_BIN, "--server", locd_->address(), "--key", kAdminKey, "--json", "simulate",
                             "--tenant", "sim", "--site", site, "--vehicles", "3", "--duration", "6", "--keep",
                             "--progress"},
                            testing::TempPath("locctl_sim_progress.out"));
  // The site exists once simulate has provisioned it (bounded).
  std::string out;
  bool ok = false;
  for (int i = 0; i < 100 && !ok; ++i) {
    ok = Locctl({"--json", "top", site, "--count", "1"}, &out) == 0 && out.find("\"devices\":3") != std::string::npos;
    if (!ok) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_TRUE(ok) << out;
  ASSERT_EQ(Locctl({"--json", "top", site, "--count", "3", "--interval", "0.5", "--sort", "rate"}, &out), 0) << out;
  std::vector<nlohmann::json> refreshes;
  size_t pos = 0;
  for (size_t nl; (nl = out.find('\n', pos)) != std::string::npos; pos = nl + 1)
    refreshes.push_back(nlohmann::json::parse(out.substr(pos, nl - pos)));
  ASSERT_EQ(refreshes.size(), 3u) << out;
  EXPECT_TRUE(refreshes[0]["events_per_s"].is_null()) << "no rate before a second refresh";
  const auto& last = refreshes[2];
  EXPECT_EQ(last["devices"], 3);
  // 3 vehicles at 333 + 50 Hz: the applied rate is far above zero on any machine.
  EXPECT_GT(last["events_per_s"].get<double>(), 100.0) << last.dump();
  for (const auto& r : last["rows"]) {
    EXPECT_GT(r["events_per_s"].get<double>(), 10.0) << r.dump();
    EXPECT_LT(r["age_s"].get<double>(), 5.0) << r.dump();
  }
  // Sorted by rate, highest first.
  EXPECT_GE(last["rows"][0]["events_per_s"].get<double>(), last["rows"][2]["events_per_s"].get<double>());

  EXPECT_NE(Locctl({"top", site, "--sort", "bogus", "--count", "1"}, &out), 0);
  EXPECT_NE(out.find("--sort"), std::string::npos) << out;

  ASSERT_EQ(sim.Wait(60), 0) << sim.Output();
  // --progress on a stream that is not a terminal: plain lines with bar, rate and ETA, and a
  // final line at 100%.
  const std::string o = sim.Output();
  EXPECT_NE(o.find("simulate ["), std::string::npos) << o;
  EXPECT_NE(o.find("events/s"), std::string::npos) << o;
  EXPECT_NE(o.find("ETA"), std::string::npos) << o;
  EXPECT_NE(o.find("100%"), std::string::npos) << o;
  EXPECT_NE(o.find("acked"), std::string::npos) << o;
  // stdout still carries the JSON result.
  EXPECT_NE(o.find("\"sent_events_per_s\""), std::string::npos) << o;
}

}  // namespace
}  // namespace locd
