// pf_wifi: the Rao-Blackwellized Wi-Fi particle filter with per-AP shadowing biases (issue 9
// §3). The snapshot, divergence and pose-fix behaviour every kind shares are in
// estimator_state_test and pose_fix_test (parameterized over KnownFilterKinds()).
#include <gtest/gtest.h>

#include "tests/core/sim_test_util.h"

#include <cmath>
#include <string>

#include "core/filters/factory.h"
#include "core/filters/filter_spec.h"
#include "core/filters/pf_random.h"
#include "core/filters/pf_wifi.h"
#include "core/models/rssi_model.h"
#include "core/sim/evaluator.h"
#include "core/sim/scenario.h"
#include "core/sim/static_eval.h"

namespace locd {
namespace {

using sim::Scenario;
using sim::testing::Load;

std::shared_ptr<const SiteMap> SquareMap() {
  SiteMapSpec spec;
  spec.access_points = {{"a", {0, 0}, -40, 3.0, 16}, {"b", {20, 0}, -40, 3.0, 16}, {"c", {20, 20}, -40, 3.0, 16},
                        {"d", {0, 20}, -40, 3.0, 16}, {"e", {10, 0}, -40, 3.0, 16}, {"f", {10, 20}, -40, 3.0, 16}};
  auto m = SiteMap::Create(spec);
  EXPECT_TRUE(m.ok());
  return *m;
}

std::unique_ptr<Estimator> MakePf(std::shared_ptr<const SiteMap> map, int particles = 500) {
  DeviceConfig cfg;
  cfg.filter.kind = "pf_wifi";
  cfg.filter.particles = particles;
  cfg.filter.seed = 3;
  auto e = MakeEstimator(cfg, std::move(map));
  EXPECT_TRUE(e.ok()) << e.status().ToString();
  return std::move(e).value();
}

std::vector<WifiReading> Readings(const SiteMap& map, const Vec2& p) {
  std::vector<WifiReading> out;
  for (ApIndex i = 0; i < map.access_points().size(); ++i) out.push_back({i, RssiModel::h(map.access_point(i), p)});
  return out;
}

std::string Snap(const Estimator& e) {
  std::string s;
  e.SaveState(&s);
  return s;
}

// The accuracy goal on rooms with correlated shadowing (20 fixed cases here, 100 in
// docs/accuracy.md): after 60 s a static device on the radio map is at least as accurate as
// WKNN on the same survey and scans, and its 95% ellipse holds the truth in >= 90% of the cases
// (20 of these 20 with the motion modes, 16 without them; 98% and 96% of cases 1-100 and
// 101-200 in accuracy.md). The bound, 0.9, is the target (2 of the 20 may fall outside).
TEST(PfWifiStaticRoom, OnTheRadioMapItIsAtLeastAsAccurateAsWknnAndConsistent) {
  Scenario sc = Load("wifi_room_static");
  sim::StaticEvalOptions o;
  o.specs = {"pf_wifi:radio_map", "ekf_wifi_bias:radio_map"};
  o.runs = 20;
  o.seed = 1;
  o.threads = 2;
  auto ev = sim::EvaluateStatic(sc, o);
  ASSERT_TRUE(ev.ok()) << ev.status().ToString();
  ASSERT_EQ(ev->methods.size(), 4u);
  const auto& pf = ev->methods[0];
  const auto& ekf = ev->methods[1];
  const auto& wknn = ev->methods[2];
  ASSERT_EQ(wknn.name, "wknn");
  EXPECT_EQ(pf.scored, 20);
  EXPECT_LE(pf.mean_m, wknn.mean_m) << "pf_wifi:radio_map " << pf.mean_m << " m vs WKNN " << wknn.mean_m << " m";
  EXPECT_GE(pf.contained, 0.9);
  // The same model in the EKF, linearized on the rough map, is neither.
  EXPECT_GT(ekf.mean_m, pf.mean_m);
  EXPECT_LT(ekf.contained, pf.contained);
}

// Paper 2's speed constraint works in the particle filter as in the EKF (the issue: >= 19%
// lower RMSE than unconstrained; 100 runs in docs/accuracy.md), and the filter is consistent
// while the device moves (its headings do not collapse).
TEST(PfWifiPaper2, TheSpeedConstraintGainsAndTheCovarianceHolds) {
  Scenario sc = Load("paper2_warehouse");
  auto ev = sim::Evaluate(sc, {"pf_wifi:unconstrained", "pf_wifi"}, 8, 1, 2);
  ASSERT_TRUE(ev.ok()) << ev.status().ToString();
  ASSERT_EQ(ev->summary.size(), 2u);
  const auto& un = ev->summary[0];
  const auto& con = ev->summary[1];
  EXPECT_EQ(con.apply_errors, 0u) << con.first_error;
  EXPECT_LT(con.position_rmse.mean, 0.9 * un.position_rmse.mean) << con.position_rmse.mean << " vs " << un.position_rmse.mean;
  EXPECT_GE(con.nees_in_bound.mean, 0.85);
  EXPECT_GE(un.nees_in_bound.mean, 0.75);
}

// A filter sent far off (a wrong manual pose with a small covariance) is told so by the scans:
// it re-initializes from them and ends where the device is.
TEST(PfWifi, AFilterFarOffReinitializesFromTheScans) {
  auto map = SquareMap();
  auto e = MakePf(map);
  Mat3 cov = Mat3::Zero();
  cov.diagonal() << 0.25, 0.25, 0.01;
  ASSERT_TRUE(e->SetPose(0.0, Vec3(17, 17, 0), cov).ok());
  const Vec2 truth(4, 5);
  bool reinit = false;
  for (int k = 1; k <= 40; ++k) {
    ASSERT_TRUE(e->Apply({k * 1.0, WifiScan{Readings(*map, truth)}}).ok());
    reinit = reinit || e->estimate().reason.find("re-initializing") != std::string::npos;
  }
  EXPECT_TRUE(reinit) << "the status never said the particles no longer explain the readings";
  const Estimate est = e->estimate();
  ASSERT_EQ(est.status, TrackStatus::kTracking) << est.reason;
  EXPECT_LT((est.pose.head<2>() - truth).norm(), 1.5) << est.pose.transpose();
}

// Readings: an unknown access point index and a non-finite IMU increment are refused, naming
// what was wrong, and change nothing.
TEST(PfWifi, BadInputIsRefusedAndChangesNothing) {
  auto map = SquareMap();
  auto e = MakePf(map);
  ASSERT_TRUE(e->Apply({1.0, WifiScan{Readings(*map, Vec2(5, 5))}}).ok());
  ASSERT_EQ(e->estimate().status, TrackStatus::kTracking);
  const std::string before = Snap(*e);
  const Status bad_ap = e->Apply({2.0, WifiScan{{{99, -60}}}});
  EXPECT_EQ(bad_ap.code(), StatusCode::kInvalidArgument) << bad_ap.ToString();
  EXPECT_EQ(Snap(*e), before);
  const Status bad_imu = e->Apply({2.0, ImuIncrement{NAN, 0, 0}});
  EXPECT_EQ(bad_imu.code(), StatusCode::kInvalidArgument) << bad_imu.ToString();
  EXPECT_EQ(Snap(*e), before);
}

// A multipath spike (+30 dB on one AP) is the outlier part of the likelihood: counted, and
// the position hardly moves.
TEST(PfWifi, AMultipathSpikeIsCountedAndBarelyMovesTheEstimate) {
  auto map = SquareMap();
  const Vec2 truth(8, 6);
  auto a = MakePf(map, 1000);
  for (int k = 1; k <= 10; ++k) ASSERT_TRUE(a->Apply({k * 1.0, WifiScan{Readings(*map, truth)}}).ok());
  auto b = a->Clone();
  std::vector<WifiReading> spiked = Readings(*map, truth);
  spiked[2].rssi_dbm += 30;
  const uint64_t before = b->gated_readings();
  ASSERT_TRUE(a->Apply({11.0, WifiScan{Readings(*map, truth)}}).ok());
  ASSERT_TRUE(b->Apply({11.0, WifiScan{spiked}}).ok());
  EXPECT_EQ(b->gated_readings(), before + 1);
  EXPECT_LT((a->estimate().pose.head<2>() - b->estimate().pose.head<2>()).norm(), 0.5);
}

// The motion modes (M1)-(M3): a device that stands still is inferred to stand (its particles
// stop wandering), and sets off — the mode switches to walking and the estimate follows — as
// soon as the accelerometer shows it accelerating. IMU noise as the configuration's P.
TEST(PfWifiModes, AStandingDeviceStandsAndWalksAssoonAsItAccelerates) {
  auto map = SquareMap();
  DeviceConfig cfg;
  cfg.filter.kind = "pf_wifi";
  cfg.filter.particles = 500;
  cfg.filter.seed = 5;
  auto made = MakeEstimator(cfg, map);
  ASSERT_TRUE(made.ok()) << made.status().ToString();
  std::unique_ptr<Estimator> e = std::move(made).value();
  const auto* pf = dynamic_cast<const PfWifi*>(e.get());
  ASSERT_NE(pf, nullptr);
  Mat3 cov = Mat3::Zero();
  cov.diagonal() << 1.0, 1.0, 0.01;
  Vec2 truth(5, 10);
  ASSERT_TRUE(e->SetPose(0.0, Vec3(truth.x(), truth.y(), 0), cov).ok());
  PfRandom noise(11);
  const double sv = std::sqrt(cfg.imu.P_diag(0)), sw = std::sqrt(cfg.imu.P_diag(2));
  double v = 0;  // the truth's speed along x (heading 0: device frame = world frame)
  auto step = [&](int k, double dv) {
    v += dv;
    truth.x() += 0.1 * v;
    const double t = 0.1 * k;
    ASSERT_TRUE(e->Apply({t, ImuIncrement{dv + sv * noise.Normal(), sv * noise.Normal(), sw * noise.Normal()}}).ok());
    if (k % 10 == 0) {
      ASSERT_TRUE(e->Apply({t, WifiScan{Readings(*map, truth)}}).ok());
    }
  };
  for (int k = 1; k <= 300; ++k) step(k, 0.0);  // 30 s standing
  EXPECT_GT(pf->standing_probability(), 0.95);
  EXPECT_LT(e->estimate().velocity.norm(), 0.01);
  // Sets off at 0.5 m/s² to 1 m/s: walking within 0.3 s.
  int walking_after = -1;
  for (int k = 301; k <= 320; ++k) {
    step(k, 0.05);
    if (walking_after < 0 && pf->standing_probability() < 0.05) walking_after = k - 300;
  }
  EXPECT_GE(walking_after, 1);
  EXPECT_LE(walking_after, 3) << "steps of 0.1 s";
  for (int k = 321; k <= 400; ++k) step(k, 0.0);  // 8 s at 1 m/s, coasting: still walking
  EXPECT_LT(pf->standing_probability(), 0.05);
  EXPECT_NEAR(e->estimate().velocity.x(), 1.0, 0.1);
  EXPECT_LT((e->estimate().pose.head<2>() - truth).norm(), 1.5) << e->estimate().pose.transpose();
  // Stops (2 s at -0.5 m/s²) and stands again within 3 s.
  for (int k = 401; k <= 420; ++k) step(k, -0.05);
  for (int k = 421; k <= 450; ++k) step(k, 0.0);
  EXPECT_GT(pf->standing_probability(), 0.9);
}

// Snapshots keep the modes (version 4); a version 3 record, without them, loads as all
// walking (paper 2's model, what version 3 ran).
TEST(PfWifiModes, SnapshotsKeepTheModesAndVersionThreeLoadsAsWalking) {
  auto map = SquareMap();
  auto e = MakePf(map, 200);
  ASSERT_TRUE(e->SetPose(0.0, Vec3(5, 5, 0), Mat3::Identity()).ok());
  for (int k = 1; k <= 20; ++k) ASSERT_TRUE(e->Apply({0.1 * k, ImuIncrement{0, 0, 0}}).ok());
  ASSERT_GT(dynamic_cast<const PfWifi&>(*e).standing_probability(), 0.5);
  const std::string v4 = Snap(*e);
  auto c = MakePf(map, 200);
  ASSERT_TRUE(c->LoadState(v4).ok());
  EXPECT_EQ(Snap(*c), v4);
  EXPECT_EQ(dynamic_cast<const PfWifi&>(*c).standing_probability(),
            dynamic_cast<const PfWifi&>(*e).standing_probability());
  // The same record without its 200 mode bytes, as version 3: every particle walking (the
  // standing ones have V = 0, a valid walker's state).
  std::string v3 = v4.substr(0, v4.size() - 200);
  v3[4] = 3;
  auto old = MakePf(map, 200);
  ASSERT_TRUE(old->LoadState(v3).ok());
  EXPECT_EQ(dynamic_cast<const PfWifi&>(*old).standing_probability(), 0.0);
  // A mode byte other than 0 or 1 is refused, and changes nothing.
  std::string bad = v4;
  bad[bad.size() - 1] = 2;
  const std::string before = Snap(*old);
  EXPECT_EQ(old->LoadState(bad).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(Snap(*old), before);
}

TEST(PfWifi, SpecOptions) {
  FilterConfig f;
  ASSERT_TRUE(ParseFilterSpec("pf_wifi:2000:radio_map:unconstrained", &f).ok());
  EXPECT_EQ(f.kind, "pf_wifi");
  EXPECT_EQ(f.particles, 2000);
  EXPECT_TRUE(f.wifi_use_radio_map);
  EXPECT_FALSE(f.speed_constraint);
  EXPECT_EQ(ParseFilterSpec("pf_wifi:0", &f).message(), "filter 'pf_wifi:0': particle count must be an integer in [1, 1000000]");
  EXPECT_EQ(ParseFilterSpec("pf_wifi:gate=3", &f).message(), "filter 'pf_wifi:gate=3': 'pf_wifi' takes no option 'gate=3'");
  EXPECT_TRUE(UsesParticles("pf_wifi"));
  EXPECT_TRUE(UsesParticles("pf"));
  EXPECT_FALSE(UsesParticles("ekf_wifi"));
  // The radio map needs one: refused, not silently the path-loss model.
  DeviceConfig cfg;
  cfg.filter.kind = "pf_wifi";
  cfg.filter.wifi_use_radio_map = true;
  auto e = MakeEstimator(cfg, SquareMap());
  EXPECT_EQ(e.status().code(), StatusCode::kFailedPrecondition) << e.status().ToString();
}

}  // namespace
}  // namespace locd
