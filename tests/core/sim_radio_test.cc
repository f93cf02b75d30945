// Realistic radio in the Wi-Fi simulator (issue 9 §3): the spatial shadowing field has the
// covariance of eq. S1, the temporal part is AR(1) (S4), foreign APs are ignored and counted
// end to end, spikes and moved APs do what the scenario says, and a scenario that does not
// opt in produces the log it produced before.
#include <gtest/gtest.h>

#include "tests/core/sim_test_util.h"

#include <cmath>
#include <sstream>
#include <string>

#include "core/models/rssi_model.h"
#include "core/sim/evaluator.h"
#include "core/sim/event_log.h"
#include "core/sim/scenario.h"
#include "core/sim/shadowing_field.h"
#include "core/sim/simulation.h"
#include "core/sim/wifi_simulator.h"

namespace locd::sim {
namespace {

using testing::Load;
using testing::Record;

// Correlation of the field at lags 0, L/2, L, 2L over many independent fields: exp(-d/L).
TEST(ShadowingField, HasTheExponentialCovarianceOfEqS1) {
  constexpr int kFields = 4000;
  const double sigma = 4.0, L = 5.0;
  ShadowingField f(kFields, sigma, L, ShadowingField::kDefaultComponents, SimRng(3));
  const Vec2 p0(12.3, -4.5);
  for (double d : {0.0, 2.5, 5.0, 10.0}) {
    double s00 = 0, s01 = 0, s11 = 0;
    for (int i = 0; i < kFields; ++i) {
      const double a = f.At(i, p0), b = f.At(i, p0 + Vec2(d * 0.6, d * 0.8));
      s00 += a * a;
      s01 += a * b;
      s11 += b * b;
    }
    EXPECT_NEAR(s00 / kFields, sigma * sigma, 0.08 * sigma * sigma) << "variance at lag " << d;
    EXPECT_NEAR(s01 / std::sqrt(s00 * s11), std::exp(-d / L), 0.04) << "correlation at lag " << d;
  }
}

WifiSimSpec RadioSpec() {
  WifiSimSpec ws;
  ws.enabled = true;
  ws.shadowing_db = 0;
  ws.min_rssi_dbm = -300;
  ws.correlated.enabled = true;
  ws.correlated.sigma_db = 0;  // only the temporal part
  ws.correlated.temporal_sigma_db = 2.0;
  ws.correlated.temporal_tau_s = 10.0;
  return ws;
}

std::shared_ptr<const SiteMap> OneApMap() {
  SiteMapSpec spec;
  spec.access_points.push_back({"ap1", {0, 0}, -40, 3.0, 1.0});
  auto m = SiteMap::Create(spec);
  EXPECT_TRUE(m.ok());
  return *m;
}

TEST(WifiSimulatorRadio, TemporalPartIsAr1WithTheConfiguredTimeConstant) {
  auto map = OneApMap();
  WifiSimulator sim = WifiSimulator::ForRun(map, RadioSpec(), 5);
  const Vec2 p(10, 0);
  const double h = RssiModel::h(map->access_point(0), p);
  double prev = 0, s2 = 0, s11 = 0;
  const int n = 40000;
  for (int i = 0; i < n; ++i) {
    const double e = sim.Scan(p, 2.0 * i).readings.at(0).rssi_dbm - h;
    s2 += e * e;
    if (i > 0) s11 += e * prev;
    prev = e;
  }
  EXPECT_NEAR(s2 / n, 4.0, 0.25);
  EXPECT_NEAR(s11 / s2, std::exp(-2.0 / 10.0), 0.03);  // a = exp(-Δt/τ), eq. S4
}

TEST(WifiSimulatorRadio, OutliersHaveTheConfiguredRateAndSize) {
  auto map = OneApMap();
  WifiSimSpec ws;
  ws.enabled = true;
  ws.shadowing_db = 1.0;
  ws.min_rssi_dbm = -300;
  ws.outliers = {0.05, 10, 25};
  WifiSimulator sim = WifiSimulator::ForRun(map, ws, 6);
  const Vec2 p(10, 0);
  const double h = RssiModel::h(map->access_point(0), p);
  int spikes = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) spikes += std::fabs(sim.Scan(p, i).readings.at(0).rssi_dbm - h) > 6.0;
  EXPECT_NEAR(static_cast<double>(spikes) / n, 0.05, 0.006);
}

TEST(WifiSimulatorRadio, MovedAccessPointFollowsItsNewPositionAfterItsTime) {
  auto map = OneApMap();
  WifiSimSpec ws;
  ws.enabled = true;
  ws.shadowing_db = 0;
  ws.min_rssi_dbm = -300;
  ws.moved_aps.push_back({"ap1", {20, 0}, 100.0});
  WifiSimulator sim = WifiSimulator::ForRun(map, ws, 7);
  const Vec2 p(10, 1);
  AccessPoint moved = map->access_point(0);
  moved.pos = Vec2(20, 0);
  EXPECT_DOUBLE_EQ(sim.Scan(p, 99.0).readings.at(0).rssi_dbm, RssiModel::h(map->access_point(0), p));
  EXPECT_DOUBLE_EQ(sim.Scan(p, 100.0).readings.at(0).rssi_dbm, RssiModel::h(moved, p));
}

// The new parts draw from their own streams: asking for them with zero size leaves the log of a
// shipped scenario byte for byte as it was (the determinism tests compare the daemon with
// `locsim replay` on these logs).
TEST(WifiSimulatorRadio, ScenarioThatDoesNotOptInKeepsItsLog) {
  Scenario plain = Load("paper2_warehouse");
  Scenario zero = plain;
  zero.wifi.correlated.enabled = true;
  zero.wifi.correlated.sigma_db = 0;
  zero.wifi.correlated.temporal_sigma_db = 0;
  zero.wifi.foreign.count = 0;
  zero.wifi.outliers.probability = 0;
  EXPECT_EQ(Record(plain, 11), Record(zero, 11));
  Scenario on = plain;
  on.wifi.correlated.enabled = true;
  EXPECT_NE(Record(plain, 11), Record(on, 11));
}

// Foreign APs reach the log, are dropped and counted by Resolve (PrepareReplay), and the
// evaluator reports the count; the filters still initialize and track.
TEST(WifiSimulatorRadio, ForeignAccessPointsAreIgnoredAndCountedEndToEnd) {
  Scenario sc = Load("wifi_room_static");
  auto log = Simulate(sc, 3);
  ASSERT_TRUE(log.ok()) << log.status().ToString();
  size_t foreign_in_log = 0;
  for (const LogRecord& r : log->records)
    if (const auto* w = std::get_if<WifiScanEvent>(&r.event.payload))
      for (const WifiReadingEvent& x : w->readings) foreign_in_log += x.ap_id.rfind("foreign-", 0) == 0;
  EXPECT_GT(foreign_in_log, 100u);
  auto map = SiteMap::Create(sc.map);
  ASSERT_TRUE(map.ok());
  auto steps = PrepareReplay(*log, **map, sc.device_id, "log");
  ASSERT_TRUE(steps.ok()) << steps.status().ToString();
  FilterSetup setup{*map, sc.device, sc.initial_pose, sc.scoring.heading};
  for (const char* spec : {"ekf_wifi", "ekf_wifi_bias"}) {
    auto res = RunFilter(*steps, setup, spec, 3);
    ASSERT_TRUE(res.ok()) << res.status().ToString();
    EXPECT_EQ(res->ignored_readings, foreign_in_log) << spec;
    EXPECT_TRUE(res->initialized) << spec;
    EXPECT_EQ(res->apply_errors, 0u) << spec;
  }
}

// A survey of a seed sees the same spatial field as the run of that seed.
TEST(WifiSimulatorRadio, SurveySharesTheRunsSpatialField) {
  Scenario sc = Load("wifi_room_static");
  auto map = SiteMap::Create(sc.map);
  ASSERT_TRUE(map.ok());
  WifiSimulator run = WifiSimulator::ForRun(*map, sc.wifi, 9), survey = WifiSimulator::ForSurvey(*map, sc.wifi, 9);
  WifiSimulator other = WifiSimulator::ForRun(*map, sc.wifi, 10);
  const Vec2 p(13, 7);
  EXPECT_EQ(run.field()->At(2, p), survey.field()->At(2, p));
  EXPECT_NE(run.field()->At(2, p), other.field()->At(2, p));
  auto samples = SimulateSurvey(sc, 9);
  ASSERT_TRUE(samples.ok()) << samples.status().ToString();
  EXPECT_GT(samples->size(), 21u * 16u * 4u * 6u);  // 21 x 16 points, 4 scans, most of 8 APs
}

TEST(ScenarioRadio, BadKeysAreRefusedNamingTheField) {
  auto parse = [](const std::string& wifi) {
    const std::string text = R"({"name": "x", "map": {"access_points": [{"id": "a", "pos": [0, 0], "a_dbm": -40,
      "n": 3, "r_db2": 4}, {"id": "b", "pos": [10, 0], "a_dbm": -40, "n": 3, "r_db2": 4}]},
      "trajectory": {"start": [1, 1], "waypoints": [[2, 1]], "speed": 0.5, "heading": {"mode": "tangent"}},
      "sensors": {"imu": {}, "wifi": )" + wifi + "}}";
    return ParseScenario(nlohmann::json::parse(text), "");
  };
  EXPECT_TRUE(parse(R"({"correlated_shadowing": {"sigma_db": 4, "correlation_m": 5}})").ok());
  auto e1 = parse(R"({"correlated_shadowing": {"correlation_m": 0}})");
  ASSERT_FALSE(e1.ok());
  EXPECT_NE(e1.status().message().find("correlation_m"), std::string::npos) << e1.status().message();
  auto e2 = parse(R"({"moved_aps": [{"id": "zz", "pos": [1, 1], "at_s": 3}]})");
  ASSERT_FALSE(e2.ok());
  EXPECT_NE(e2.status().message().find("not an access point"), std::string::npos) << e2.status().message();
  auto e3 = parse(R"({"outliers": {"probability": 2}})");
  ASSERT_FALSE(e3.ok());
  EXPECT_NE(e3.status().message().find("probability"), std::string::npos) << e3.status().message();
}

}  // namespace
}  // namespace locd::sim
