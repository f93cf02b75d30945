// EkfWifiMh: paper 2's constrained EKF as a bank of heading hypotheses while the heading is
// unknown.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>

#include "core/filters/ekf_wifi_mh.h"
#include "core/models/rssi_model.h"

namespace locd {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::shared_ptr<const SiteMap> WarehouseMap() {
  SiteMapSpec spec;
  spec.access_points = {
      {"ap0", {0, 0}, -38, 3.6885, 1.0},   {"ap1", {60, 0}, -41, 3.6885, 1.0},
      {"ap2", {0, 100}, -36, 3.6885, 1.0}, {"ap3", {60, 100}, -40, 3.6885, 1.0},
      {"ap4", {45, 50}, -39, 3.6885, 1.0}, {"ap5", {5, 60}, -42, 3.6885, 1.0},
  };
  spec.storage_areas = {{"a1", 10, 30, 10, 90, ConstrainedVelocity::kVx, 1.0}};
  return *SiteMap::Create(spec);
}

std::unique_ptr<EkfWifiMh> MakeMh(std::shared_ptr<const SiteMap> map, bool constrained = true) {
  DeviceConfig cfg;
  cfg.filter.speed_constraint = constrained;
  auto e = EkfWifiMh::Create(std::move(map), cfg);
  EXPECT_TRUE(e.ok()) << e.status().ToString();
  return std::unique_ptr<EkfWifiMh>(static_cast<EkfWifiMh*>(e->release()));
}

void ExpectSameEstimate(const Estimate& a, const Estimate& b) {
  EXPECT_EQ(a.t, b.t);
  EXPECT_EQ(a.pose, b.pose);
  EXPECT_EQ(a.cov, b.cov);
  EXPECT_EQ(a.velocity, b.velocity);
  EXPECT_EQ(a.velocity_cov, b.velocity_cov);
  EXPECT_EQ(a.status, b.status);
  EXPECT_EQ(a.reason, b.reason);
}

// A device walking up the aisle x = 20 of a1 (+y, heading 90°) at 0.8 m/s after a 1 s
// acceleration, IMU at 10 Hz with paper 2's noise, a scan of all six APs every second.
struct Walk {
  explicit Walk(std::shared_ptr<const SiteMap> m) : map(std::move(m)) {}
  std::shared_ptr<const SiteMap> map;
  std::mt19937 rng{4};
  std::normal_distribution<double> n01{0, 1};
  DeviceConfig cfg;

  // Feeds 60 s into every filter; returns the true final position.
  Vec2 Run(const std::vector<Estimator*>& fs) {
    Vec2 p(20, 15);
    double v = 0;
    for (int k = 1; k <= 600; ++k) {
      const double t = 0.1 * k;
      const double v_next = std::min(0.8, v + 0.08);
      p.y() += 0.1 * v;  // the model's discretization (eq. 1)
      // World ΔV = (0, v_next - v); device frame at heading 90°: (ΔV, 0).
      const ImuIncrement u{(v_next - v) - std::sqrt(cfg.imu.P_diag(0)) * n01(rng),
                           -std::sqrt(cfg.imu.P_diag(1)) * n01(rng), -std::sqrt(cfg.imu.P_diag(2)) * n01(rng)};
      v = v_next;
      for (Estimator* f : fs) EXPECT_TRUE(f->Apply({t, u}).ok());
      if (k % 10 == 0) {
        WifiScan z;
        for (ApIndex i = 0; i < 6; ++i) z.readings.push_back({i, RssiModel::h(map->access_point(i), p) + n01(rng)});
        for (Estimator* f : fs) EXPECT_TRUE(f->Apply({t + 0.05, z}).ok());
      }
    }
    return p;
  }
};

TEST(EkfWifiMh, KnownHeadingIsExactlyEkfWifi) {
  auto map = WarehouseMap();
  auto mh = MakeMh(map);
  auto single = std::move(EkfWifi::Create(map, DeviceConfig{}).value());
  EXPECT_EQ(mh->kind(), "ekf_wifi_mh");
  const Mat3 cov = Vec3(1.0, 1.0, 0.01).asDiagonal();  // heading std 5.7° < 45°: no split
  ASSERT_TRUE(mh->SetPose(0, Vec3(20, 15, M_PI / 2), cov).ok());
  ASSERT_TRUE(single->SetPose(0, Vec3(20, 15, M_PI / 2), cov).ok());
  Walk w(map);
  w.Run({mh.get(), single.get()});
  EXPECT_EQ(mh->hypotheses(), 1);
  const Estimate a = mh->estimate(), b = single->estimate();
  EXPECT_EQ(a.pose, b.pose);
  EXPECT_EQ(a.cov, b.cov);
  EXPECT_EQ(a.velocity, b.velocity);
}

TEST(EkfWifiMh, UnknownHeadingIsSplitIntoHypotheses) {
  auto mh = MakeMh(WarehouseMap());
  ASSERT_TRUE(mh->SetPose(0, Vec3(20, 15, 0.3), Vec3(1.0, 1.0, 25.0).asDiagonal()).ok());
  ASSERT_EQ(mh->hypotheses(), EkfWifiMh::kHypotheses);
  const std::vector<double> w = mh->weights();
  EXPECT_NEAR(std::accumulate(w.begin(), w.end(), 0.0), 1.0, 1e-12);
  for (double v : w) EXPECT_GT(v, 0.5 / EkfWifiMh::kHypotheses);  // almost flat prior (σ = 5 rad)
  const Estimate e = mh->estimate();
  EXPECT_EQ(e.status, TrackStatus::kTracking);
  EXPECT_NEAR(e.pose.x(), 20, 1e-9);
  EXPECT_NEAR(e.pose.y(), 15, 1e-9);
  EXPECT_GT(e.cov(2, 2), 2.0);  // mixture spread over the circle
  EXPECT_NEAR(e.cov(0, 0), 1.0, 1e-9);
  EXPECT_NE(e.reason.find("12 heading hypotheses"), std::string::npos) << e.reason;
}

TEST(EkfWifiMh, RecoversAWrongInitialHeading) {
  // True heading 90°; the pose says -30° with paper 2's Σ0 heading variance (25 rad²).
  auto map = WarehouseMap();
  auto mh = MakeMh(map);
  auto single = std::move(EkfWifi::Create(map, DeviceConfig{}).value());
  const Mat3 cov = Vec3(1.0, 1.0, 25.0).asDiagonal();
  const double wrong = -M_PI / 6;
  ASSERT_TRUE(mh->SetPose(0, Vec3(20, 15, wrong), cov).ok());
  ASSERT_TRUE(single->SetPose(0, Vec3(20, 15, wrong), cov).ok());
  Walk w(map);
  const Vec2 truth = w.Run({mh.get(), single.get()});
  const Estimate e = mh->estimate();
  EXPECT_EQ(mh->hypotheses(), 1);
  EXPECT_LT(std::fabs(WrapAngle(e.pose.z() - M_PI / 2)), 0.2) << e.pose.transpose();
  EXPECT_LT((e.pose.head<2>() - truth).norm(), 1.5);
  // Consistent: the error is within 3σ.
  const Vec2 err = e.pose.head<2>() - truth;
  EXPECT_LT(err.dot(e.cov.topLeftCorner<2, 2>().ldlt().solve(err)), 11.8);  // chi2_2(0.997)
  // The single EKF is printed for comparison only (it may or may not recover).
  std::cout << "single EKF error " << (single->estimate().pose.head<2>() - truth).norm() << " m, mh "
            << err.norm() << " m\n";
}

TEST(EkfWifiMh, BadInputLeavesTheBankUnchanged) {
  auto map = WarehouseMap();
  auto mh = MakeMh(map);
  ASSERT_TRUE(mh->SetPose(0, Vec3(20, 15, 0), Vec3(1.0, 1.0, 25.0).asDiagonal()).ok());
  ASSERT_TRUE(mh->Apply({0.1, ImuIncrement{0.1, 0, 0}}).ok());
  ASSERT_EQ(mh->hypotheses(), EkfWifiMh::kHypotheses);
  const Estimate before = mh->estimate();
  const std::vector<double> w = mh->weights();
  EXPECT_EQ(mh->Apply({0.2, ImuIncrement{kNaN, 0, 0}}).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(mh->Apply({0.1, ImuIncrement{0.1, 0, 0}}).code(), StatusCode::kInvalidArgument);  // zero dt
  EXPECT_EQ(mh->Apply({0.2, WifiScan{{{77, -60}}}}).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(mh->Apply({0.2, WifiScan{{{1, kNaN}}}}).code(), StatusCode::kInvalidArgument);
  ExpectSameEstimate(mh->estimate(), before);
  EXPECT_EQ(mh->weights(), w);
  EXPECT_EQ(mh->hypotheses(), EkfWifiMh::kHypotheses);
}

TEST(EkfWifiMh, CloneAndReset) {
  auto map = WarehouseMap();
  auto mh = MakeMh(map);
  ASSERT_TRUE(mh->SetPose(0, Vec3(20, 15, 0), Vec3(1.0, 1.0, 25.0).asDiagonal()).ok());
  ASSERT_TRUE(mh->Apply({0.1, ImuIncrement{0.1, 0, 0}}).ok());
  std::unique_ptr<Estimator> c = mh->Clone();
  ExpectSameEstimate(c->estimate(), mh->estimate());
  for (Estimator* e : {static_cast<Estimator*>(mh.get()), c.get()}) {
    ASSERT_TRUE(e->Apply({0.2, ImuIncrement{0.1, 0, 0}}).ok());
    ASSERT_TRUE(e->Apply({0.25, WifiScan{{{0, -70}, {4, -68}}}}).ok());
  }
  ExpectSameEstimate(c->estimate(), mh->estimate());
  EXPECT_GT(mh->MemoryBytes(), EkfWifiMh::kHypotheses * sizeof(EkfWifi));
  mh->Reset();
  EXPECT_EQ(mh->hypotheses(), 1);
  EXPECT_EQ(mh->estimate().status, TrackStatus::kInitializing);
  EXPECT_EQ(c->estimate().status, TrackStatus::kTracking);
}

TEST(EkfWifiMh, SplitsAfterAFixFromScans) {
  auto map = WarehouseMap();
  auto mh = MakeMh(map);
  WifiScan z;
  for (ApIndex i = 0; i < 6; ++i) z.readings.push_back({i, RssiModel::h(map->access_point(i), {22, 40})});
  ASSERT_TRUE(mh->Apply({1.0, z}).ok());
  EXPECT_EQ(mh->hypotheses(), EkfWifiMh::kHypotheses);
  EXPECT_LT((mh->estimate().pose.head<2>() - Vec2(22, 40)).norm(), 1e-6);
}

TEST(EkfWifiMh, CreateErrorsAreEkfWifis) {
  auto empty = *SiteMap::Create(SiteMapSpec{});
  EXPECT_EQ(EkfWifiMh::Create(empty, DeviceConfig{}).status().code(), StatusCode::kFailedPrecondition);
  DeviceConfig cfg;
  cfg.imu.Q_diag(0) = -1;  // the one validator's rule: noise >= 0 (core/filters/device_config.h)
  EXPECT_EQ(EkfWifiMh::Create(WarehouseMap(), cfg).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace locd
