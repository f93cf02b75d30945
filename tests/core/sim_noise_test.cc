// Noise statistics of the simulators match their configuration, the simulated truth is
// reproduced exactly by the models' f(), and the shipped scenarios' parameters are consistent.
#include <gtest/gtest.h>

#include "tests/core/sim_test_util.h"

#include <cmath>
#include <memory>
#include <numbers>
#include <string>

#include "core/models/imu_model.h"
#include "core/models/odometry_model.h"
#include "core/models/rssi_model.h"
#include "core/sim/imu_simulator.h"
#include "core/sim/odometry_simulator.h"
#include "core/sim/rfid_simulator.h"
#include "core/sim/scenario.h"
#include "core/sim/simulation.h"
#include "core/sim/trajectory.h"
#include "core/sim/wifi_simulator.h"

namespace locd::sim {
namespace {

using testing::Load;
using testing::ScenarioPath;

struct Moments {
  double sum = 0, sum2 = 0;
  int n = 0;
  void Add(double v) {
    sum += v;
    sum2 += v * v;
    ++n;
  }
  double mean() const { return sum / n; }
  double std() const { return std::sqrt(sum2 / n - mean() * mean()); }
};

constexpr int kSamples = 200000;  // relative std error of a std estimate: 1/sqrt(2n) = 0.16%

TEST(OdometrySimulator, MeasuredIncrementHasAlphaTimesAbsU) {
  OdometryNoiseConfig cfg;
  cfg.alpha << 0.5, 0.1, 0.2, 0, 0.1, 0.5, 0.2, 0, 0.02, 0.02, 0.5, 0;
  OdometrySimulator sim(cfg, SimRng(11));
  const OdometryIncrement u{3e-4, -1e-4, 2e-4, 0};
  const Vec3 expected = OdometryModel(cfg).Sigma(u);
  Moments mx, my, mt;
  for (int i = 0; i < kSamples; ++i) {
    const OdometryIncrement m = sim.Measure(u);
    mx.Add(m.dx - u.dx);
    my.Add(m.dy - u.dy);
    mt.Add(m.dtheta - u.dtheta);
  }
  EXPECT_NEAR(mx.std(), expected.x(), 0.01 * expected.x());
  EXPECT_NEAR(my.std(), expected.y(), 0.01 * expected.y());
  EXPECT_NEAR(mt.std(), expected.z(), 0.01 * expected.z());
  EXPECT_NEAR(mx.mean(), 0.0, 4 * expected.x() / std::sqrt(kSamples));
}

TEST(OdometrySimulator, DrivenTruthHasAlphaTimesAbsU) {
  OdometryNoiseConfig cfg;
  cfg.alpha << 0.5, 0.1, 0.0, 0, 0.1, 0.5, 0.0, 0, 0.02, 0.02, 0.5, 0;
  OdometrySimulator sim(cfg, SimRng(12));
  const OdometryIncrement u{2e-4, 5e-5, 1e-4, 0};
  const Vec3 expected = OdometryModel(cfg).Sigma(u);
  const Vec3 x0(1.0, 2.0, 0.7);
  Moments mx, my, mt;
  for (int i = 0; i < kSamples; ++i) {
    const OdometryIncrement d = OdometrySimulator::TrueIncrement(x0, sim.Drive(x0, u));
    mx.Add(d.dx - u.dx);
    my.Add(d.dy - u.dy);
    mt.Add(d.dtheta - u.dtheta);
  }
  EXPECT_NEAR(mx.std(), expected.x(), 0.01 * expected.x());
  EXPECT_NEAR(my.std(), expected.y(), 0.01 * expected.y());
  EXPECT_NEAR(mt.std(), expected.z(), 0.01 * expected.z());
}

TEST(OdometrySimulator, TrueIncrementInvertsTheModel) {
  const Vec3 a(1.0, -2.0, 3.1), b(1.002, -1.9995, -3.12);
  const OdometryIncrement u = OdometrySimulator::TrueIncrement(a, b);
  const Vec3 c = OdometryModel::f(a, u);
  EXPECT_NEAR(c.x(), b.x(), 1e-15);
  EXPECT_NEAR(c.y(), b.y(), 1e-15);
  EXPECT_NEAR(WrapAngle(c.z() - b.z()), 0.0, 1e-15);
}

TEST(ImuSimulator, MeasurementNoiseIsP) {
  const Eigen::Vector3d P(9.424e-8, 4e-8, 0.247e-8);
  ImuSimulator sim(P, SimRng(13));
  const ImuIncrement u{0.01, -0.02, 0.001};
  Moments a, b, c;
  for (int i = 0; i < kSamples; ++i) {
    const ImuIncrement m = sim.Measure(u);
    a.Add(m.dvx - u.dvx);
    b.Add(m.dvy - u.dvy);
    c.Add(m.dtheta - u.dtheta);
  }
  EXPECT_NEAR(a.std() * a.std(), P(0), 0.01 * P(0));
  EXPECT_NEAR(b.std() * b.std(), P(1), 0.01 * P(1));
  EXPECT_NEAR(c.std() * c.std(), P(2), 0.01 * P(2));
}

TEST(ImuSimulator, TruthIsReproducedByTheModel) {
  // The simulated IMU truth follows eq. 1 exactly: f(x_{k-1}, u_true, Ts) == x_k.
  ImuModel::State a, b;
  a << 3, 4, 0.5, -0.2, 2.9;
  b << 3.05, 3.98, 0.1, 0.8, -3.0;
  const ImuIncrement u = ImuSimulator::TrueIncrement(a, b);
  const ImuModel::State c = ImuModel::f(a, u, 0.1);
  EXPECT_NEAR(c(2), b(2), 1e-14);
  EXPECT_NEAR(c(3), b(3), 1e-14);
  EXPECT_NEAR(WrapAngle(c(4) - b(4)), 0.0, 1e-14);
  EXPECT_NEAR(c(0), a(0) + 0.1 * a(2), 1e-15);
}

TEST(WifiSimulator, ShadowingHasTheConfiguredVariance) {
  SiteMapSpec spec;
  spec.access_points.push_back({"ap1", {0, 0}, -40, 3.6885, 1.0});
  spec.access_points.push_back({"ap2", {20, 0}, -38, 3.6885, 4.0});
  auto map = SiteMap::Create(spec);
  ASSERT_TRUE(map.ok());
  WifiSimSpec ws;
  ws.enabled = true;
  ws.min_rssi_dbm = -300;
  WifiSimulator sim = WifiSimulator::ForRun(*map, ws, 14);  // shadowing_db < 0: sqrt(r_db2) per AP
  const Vec2 p(7, 3);
  const double h1 = RssiModel::h((*map)->access_point(0), p), h2 = RssiModel::h((*map)->access_point(1), p);
  Moments m1, m2;
  for (int i = 0; i < kSamples / 2; ++i) {
    const WifiScanEvent s = sim.Scan(p, 2.0 * i);
    ASSERT_EQ(s.readings.size(), 2u);
    m1.Add(s.readings[0].rssi_dbm - h1);
    m2.Add(s.readings[1].rssi_dbm - h2);
  }
  EXPECT_NEAR(m1.std() * m1.std(), 1.0, 0.02);
  EXPECT_NEAR(m2.std() * m2.std(), 4.0, 0.08);
  EXPECT_NEAR(m1.mean(), 0.0, 0.02);
}

TEST(WifiSimulator, MissProbabilities) {
  SiteMapSpec spec;
  spec.access_points.push_back({"ap1", {0, 0}, -40, 3.6885, 1.0});
  auto map = SiteMap::Create(spec);
  ASSERT_TRUE(map.ok());
  WifiSimSpec ws;
  ws.scan_miss_probability = 0.3;
  ws.ap_miss_probability = 0.5;
  WifiSimulator sim = WifiSimulator::ForRun(*map, ws, 15);
  int heard = 0;
  const int n = 100000;
  for (int i = 0; i < n; ++i) heard += !sim.Scan({5, 0}, i).readings.empty();
  EXPECT_NEAR(static_cast<double>(heard) / n, 0.7 * 0.5, 0.01);
  // Below the sensitivity nothing is heard.
  EXPECT_TRUE(sim.Scan({5000, 0}, n).readings.empty());
}

TEST(RfidSimulator, TagPlacementNoiseAndDetection) {
  SiteMapSpec spec;
  spec.tag_grids.push_back({"T", {0, 0}, 0.25, 200, 200, 0.003});
  auto map = SiteMap::Create(spec);
  ASSERT_TRUE(map.ok());
  RfidSimSpec rs;
  rs.enabled = true;
  rs.reader.radius = 0.1;
  RfidSimulator sim(*map, rs, SimRng(16));
  Moments ex, ey;
  for (size_t i = 0; i < (*map)->tags().size(); ++i) {
    ex.Add(sim.true_positions()[i].x() - (*map)->tag(i).pos.x());
    ey.Add(sim.true_positions()[i].y() - (*map)->tag(i).pos.y());
  }
  EXPECT_NEAR(ex.std(), 0.003, 0.00005);
  EXPECT_NEAR(ey.std(), 0.003, 0.00005);
  // A reader right above a tag reads exactly that tag; half-way between two tags, none.
  const Vec2 t = sim.true_positions()[(*map)->FindTag("T10-10").value()];
  EXPECT_EQ(sim.Read({t.x(), t.y(), 0.3}), std::vector<std::string>{"T10-10"});
  EXPECT_TRUE(sim.Read({2.625, 2.625, 0}).empty());
  // Antenna offset and rotation: the area moves with the antenna.
  RfidReaderConfig off = rs.reader;
  off.antenna = {0.2, 0.0, 0.0};
  EXPECT_TRUE(RfidSimulator::InDetectionArea(off, {0, 0, std::numbers::pi / 2}, {0.0, 0.25}));
  EXPECT_FALSE(RfidSimulator::InDetectionArea(off, {0, 0, 0}, {0.0, 0.25}));
  off.shape = DetectionShape::kRectangle;
  off.width = 0.1;
  off.height = 0.02;
  EXPECT_TRUE(RfidSimulator::InDetectionArea(off, {0, 0, 0}, {0.24, 0.005}));
  EXPECT_FALSE(RfidSimulator::InDetectionArea(off, {0, 0, 0}, {0.24, 0.02}));
}

TEST(Trajectory, TrapezoidLegsAndTurnsInPlace) {
  TrajectorySpec t;
  t.start = {0, 0};
  t.waypoints = {{1, 0}, {1, 1}};
  t.speed = 0.5;
  t.accel = 0.5;
  t.heading_mode = HeadingMode::kTangent;
  t.yaw_rate = std::numbers::pi / 4;
  t.yaw_accel = std::numbers::pi / 2;
  auto tr = Trajectory::Create(t);
  ASSERT_TRUE(tr.ok());
  EXPECT_NEAR(tr->length(), 2.0, 1e-12);
  // Leg: 1 s accel (0.25 m), 1 s cruise (0.5 m), 1 s decel (0.25 m) = 3 s; turn of 90 deg at
  // 45 deg/s with 90 deg/s^2: 0.5 + 1.5 + 0.5 = 2.5 s; second leg 3 s.
  EXPECT_NEAR(tr->duration(), 8.5, 1e-9);
  EXPECT_NEAR(tr->At(1.5).pose.x(), 0.5, 1e-12);
  EXPECT_NEAR(tr->At(1.5).velocity.x(), 0.5, 1e-12);
  EXPECT_NEAR(tr->At(3.0).pose.x(), 1.0, 1e-12);
  EXPECT_NEAR(tr->At(4.25).pose.z(), std::numbers::pi / 4, 1e-12);  // middle of the turn
  EXPECT_NEAR(tr->At(4.25).yaw_rate, std::numbers::pi / 4, 1e-12);
  EXPECT_NEAR(tr->At(8.5).pose.y(), 1.0, 1e-12);
  EXPECT_NEAR(tr->At(8.5).pose.z(), std::numbers::pi / 2, 1e-12);
}

// R of the paper-1 scenarios describes what the simulator does (docs/scenarios.md): the tag
// placement sigma is in the map (the filters add it to R), and the reader's R_sigma is the
// position error from the communication delay d ~ U[dmin, dmax] plus the read-period
// quantization u ~ U[0, T] at the cruise speed v: R_sigma^2 = v^2 E[(d + u)^2].
TEST(ShippedScenarios, ReaderNoiseMatchesTheSimulator) {
  for (const char* name : {"paper1_reader1", "paper1_reader2"}) {
    const Scenario s = Load(name);
    const double T = SecondsFromNanos(s.rfid.period_ns);
    const double mean = 0.5 * (s.rfid.delay_min + s.rfid.delay_max) + 0.5 * T;
    const double var = std::pow(s.rfid.delay_max - s.rfid.delay_min, 2) / 12 + T * T / 12;
    const double v = s.trajectory.speed;
    EXPECT_NEAR(std::sqrt(s.device.reader.R(0, 0)), v * std::sqrt(mean * mean + var), 1e-6) << name;
    EXPECT_EQ(s.device.reader.R(0, 1), 0.0);
    EXPECT_LT(s.rfid.tag_sigma, 0) << "true tag sigma must come from the map";
    EXPECT_EQ(s.map.tag_grids[0].sigma, 0.003) << name;
    EXPECT_EQ(s.rfid.reader.radius, s.device.reader.radius);
    EXPECT_EQ(s.odometry.noise.alpha, s.device.odometry.alpha);
  }
  const Scenario r1 = Load("paper1_reader1"), r2 = Load("paper1_reader2");
  EXPECT_EQ(r1.device.reader.radius, 0.045);
  EXPECT_EQ(r2.device.reader.radius, 0.1);
  EXPECT_EQ(r2.odometry.period_ns, 3'000'000);
  EXPECT_EQ(r2.rfid.period_ns, 20'000'000);
}

TEST(ShippedScenarios, Paper1Reader2Geometry) {
  const Scenario s = Load("paper1_reader2");
  auto tr = Trajectory::Create(s.trajectory);
  ASSERT_TRUE(tr.ok());
  EXPECT_NEAR(tr->length(), 9.0, 1e-3);  // 1.5 m x 3 m rectangle
  EXPECT_NEAR(tr->At(10).pose.z(), 100 * std::numbers::pi / 180, 1e-12);
  // Starts and ends near tag (1.75, 4.5); passes over (1.75, 4.75) on the first leg.
  EXPECT_LT((tr->At(0).pose.head<2>() - Vec2(1.75, 4.5)).norm(), 0.1);
  EXPECT_LT((tr->At(tr->duration()).pose.head<2>() - Vec2(1.75, 4.5)).norm(), 0.1);
  const Vec2 dir = tr->At(5).velocity.normalized();
  EXPECT_NEAR(std::atan2(dir.y(), dir.x()), 100 * std::numbers::pi / 180, 1e-5);
}

TEST(ShippedScenarios, Paper2WarehouseJourney) {
  const Scenario s = Load("paper2_warehouse");
  auto tr = Trajectory::Create(s.trajectory);
  ASSERT_TRUE(tr.ok());
  EXPECT_NEAR(tr->length(), 425, 5);
  EXPECT_GT(tr->duration(), 6.5 * 60);
  EXPECT_LT(tr->duration(), 10.5 * 60);
  EXPECT_EQ(s.map.access_points.size(), 6u);
  EXPECT_EQ(s.map.storage_areas.size(), 2u);
  ASSERT_TRUE(s.initial_pose.has_value());
  EXPECT_NEAR(s.initial_pose->pose.z(), -std::numbers::pi / 3, 1e-12);
  // Inside the storage areas the motion is along the aisles (y) only.
  for (double t = 0; t < tr->duration(); t += 0.05) {
    const TruthState x = tr->At(t);
    for (const StorageArea& a : s.map.storage_areas)
      if (a.Contains(x.pose.head<2>())) {
        EXPECT_NEAR(x.velocity.x(), 0.0, 1e-12) << t;
      }
  }
  // Sparse scans: the paper's table has 90-244 RSSI detections per journey.
  for (uint64_t seed = 1; seed <= 5; ++seed) {
    auto log = Simulate(s, seed);
    ASSERT_TRUE(log.ok());
    size_t readings = 0;
    for (const auto& r : log->records)
      if (const auto* w = std::get_if<WifiScanEvent>(&r.event.payload); w && r.kind == LogRecord::Kind::kEvent)
        readings += w->readings.size();
    EXPECT_GE(readings, 90u) << seed;
    EXPECT_LE(readings, 250u) << seed;
  }
}

double LabyrinthDeadReckoningRmse(const Scenario& s) {
  auto log = Simulate(s, 1);
  EXPECT_TRUE(log.ok()) << log.status().ToString();
  Vec3 x = Vec3::Zero();
  bool started = false;
  double sum2 = 0;
  int n = 0;
  for (const auto& r : log->records) {
    if (r.kind == LogRecord::Kind::kTruth) {
      if (!started) {
        x = r.truth.vec();
        started = true;
      }
      sum2 += (x.head<2>() - Vec2(r.truth.x, r.truth.y)).squaredNorm();
      ++n;
    } else if (const auto* u = std::get_if<OdometryIncrement>(&r.event.payload); u && started) {
      x = OdometryModel::f(x, *u);
    }
  }
  EXPECT_GT(n, 200);
  return std::sqrt(sum2 / n);
}

TEST(ShippedScenarios, LabyrinthConversionMatchesGroundTruth) {
  // Dead reckoning with the documented conversion, started from the first truth pose (heading
  // = first direction of travel), follows the recorded ground truth over the 9 m path; the
  // readme's literal omega = (v_r - v_l) / b does not.
  Scenario s = Load("labyrinth_rfid");
  EXPECT_LT(LabyrinthDeadReckoningRmse(s), 0.3);
  s.labyrinth.yaw_sign = 1;
  s.labyrinth.wheel_base_factor = 1;
  EXPECT_GT(LabyrinthDeadReckoningRmse(s), 1.0);
}

}  // namespace
}  // namespace locd::sim
