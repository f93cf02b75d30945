// EkfWifi (paper 2): Joseph correction, speed constraint (eqs. 14-21), initialization,
// health checks and bad input.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>
#include <random>

#include "core/filters/ekf_wifi.h"
#include "core/models/rssi_model.h"

namespace locd {
namespace {

using State = EkfWifi::State;
using StateCov = EkfWifi::StateCov;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// A 60 m x 100 m floor, 6 APs, area "a1" (shelves along y: V_x constrained) and
// area "a2" (shelves along x: V_y constrained).
std::shared_ptr<const SiteMap> WarehouseMap() {
  SiteMapSpec spec;
  spec.access_points = {
      {"ap0", {0, 0}, -38, 3.6885, 1.0},   {"ap1", {60, 0}, -41, 3.6885, 1.0},
      {"ap2", {0, 100}, -36, 3.6885, 1.5}, {"ap3", {60, 100}, -40, 3.6885, 1.0},
      {"ap4", {30, 50}, -39, 3.6885, 2.0}, {"ap5", {5, 60}, -42, 3.6885, 1.0},
  };
  spec.storage_areas = {
      {"a1", 10, 30, 20, 80, ConstrainedVelocity::kVx, 1.0},
      {"a2", 40, 58, 20, 50, ConstrainedVelocity::kVy, 0.5},
  };
  auto m = SiteMap::Create(spec);
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  return *m;
}

std::unique_ptr<EkfWifi> Make(std::shared_ptr<const SiteMap> map, EkfWifi::Options o = {}) {
  DeviceConfig cfg;
  auto e = EkfWifi::Create(std::move(map), cfg, o);
  EXPECT_TRUE(e.ok()) << e.status().ToString();
  return std::unique_ptr<EkfWifi>(static_cast<EkfWifi*>(e->release()));
}

ResolvedEvent Imu(double t, double dvx, double dvy, double dth) { return {t, ImuIncrement{dvx, dvy, dth}}; }
ResolvedEvent Scan(double t, std::vector<WifiReading> r) { return {t, WifiScan{std::move(r)}}; }

// Noise-free readings of the given APs at p.
std::vector<WifiReading> Readings(const SiteMap& map, const Vec2& p, std::vector<ApIndex> aps) {
  std::vector<WifiReading> out;
  for (ApIndex i : aps) out.push_back({i, RssiModel::h(map.access_point(i), p)});
  return out;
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

StateCov RandomSpd(std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  StateCov A;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j) A(i, j) = n(rng);
  StateCov S = A * A.transpose() + 0.05 * StateCov::Identity();
  return (0.5 * (S + S.transpose())).eval();
}

bool IsSpd(const StateCov& S) {
  if (!(S - S.transpose()).isZero(0)) return false;
  Eigen::SelfAdjointEigenSolver<StateCov> eig(S);
  return eig.eigenvalues().minCoeff() > 0;
}

// ---------------------------------------------------------------------------------------
// Creation

TEST(EkfWifi, CreateRejectsMapWithoutAccessPoints) {
  auto m = SiteMap::Create(SiteMapSpec{});
  ASSERT_TRUE(m.ok());
  auto e = EkfWifi::Create(*m, DeviceConfig{});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(e.status().message(), "site map has no Wi-Fi access points");
  EXPECT_EQ(EkfWifi::Create(nullptr, DeviceConfig{}).status().code(), StatusCode::kInvalidArgument);
}

TEST(EkfWifi, CreateRejectsNegativeNoiseAndANonPositivePrior) {
  auto map = WarehouseMap();
  DeviceConfig cfg;
  cfg.imu.P_diag(1) = -1e-12;
  EXPECT_EQ(EkfWifi::Create(map, cfg).status().code(), StatusCode::kInvalidArgument);
  cfg = DeviceConfig{};
  cfg.imu.Q_diag(4) = -1e-9;
  EXPECT_EQ(EkfWifi::Create(map, cfg).status().code(), StatusCode::kInvalidArgument);
  cfg = DeviceConfig{};
  cfg.imu.sigma0_diag(2) = kNaN;
  auto e = EkfWifi::Create(map, cfg);
  EXPECT_EQ(e.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(e.status().message().find("sigma0_diag[2]"), std::string::npos) << e.status().message();
  cfg = DeviceConfig{};
  cfg.imu.nominal_dt = 0;
  EXPECT_EQ(EkfWifi::Create(map, cfg).status().code(), StatusCode::kInvalidArgument);
  cfg = DeviceConfig{};
  auto ok = EkfWifi::Create(map, cfg);
  ASSERT_TRUE(ok.ok());
  EXPECT_EQ((*ok)->kind(), "ekf_wifi");
  EXPECT_EQ((*ok)->estimate().status, TrackStatus::kInitializing);
  EXPECT_TRUE((*ok)->estimate().has_velocity);
}

// ---------------------------------------------------------------------------------------
// Speed constraint

TEST(EkfWifi, ScalarConstraintMatchesMatrixForm) {
  std::mt19937 rng(42);
  std::normal_distribution<double> n(0, 3);
  for (ConstrainedVelocity axis : {ConstrainedVelocity::kVx, ConstrainedVelocity::kVy}) {
    for (int trial = 0; trial < 500; ++trial) {
      const StateCov S0 = RandomSpd(rng);
      State x0;
      x0 << n(rng), n(rng), n(rng), n(rng), n(rng);
      const double sigma2 = std::exp(n(rng) / 2);
      State xs = x0, xm = x0;
      StateCov Ss = S0, Sm = S0;
      EkfWifi::ConstrainScalar(axis, sigma2, &xs, &Ss);
      EkfWifi::ConstrainMatrix(axis, sigma2, &xm, &Sm);
      const double scale = 1 + S0.cwiseAbs().maxCoeff();
      EXPECT_LT((xs - xm).cwiseAbs().maxCoeff(), 1e-12 * (1 + x0.cwiseAbs().maxCoeff()));
      EXPECT_LT((Ss - Sm).cwiseAbs().maxCoeff(), 1e-12 * scale);
      // The constraint shrinks the constrained velocity and its variance (β < 1).
      const int c = axis == ConstrainedVelocity::kVx ? 2 : 3;
      EXPECT_NEAR(xs(c), x0(c) * sigma2 / (S0(c, c) + sigma2), 1e-12 * (1 + std::fabs(x0(c))));
      EXPECT_LT(Ss(c, c), S0(c, c));
      EXPECT_LT((Ss - Ss.transpose()).cwiseAbs().maxCoeff(), 1e-12 * scale);
    }
  }
}

TEST(EkfWifi, ThreeSigmaTestOfEq15) {
  const StorageArea a{"a", 0, 10, 0, 20, ConstrainedVelocity::kVx, 1.0};
  StateCov S = StateCov::Identity();  // 3σ = 3 m on both axes
  State x = State::Zero();
  x(0) = 5, x(1) = 10;
  EXPECT_TRUE(EkfWifi::InsideWith3Sigma(a, x, S));
  x(0) = 3.0;  // box touches xmin: eq. 15 is inclusive
  EXPECT_TRUE(EkfWifi::InsideWith3Sigma(a, x, S));
  x(0) = 2.99;
  EXPECT_FALSE(EkfWifi::InsideWith3Sigma(a, x, S));
  x(0) = 5, x(1) = 17.01;
  EXPECT_FALSE(EkfWifi::InsideWith3Sigma(a, x, S));
  // Near the border the position must be more certain than 1/3 of the margin.
  x(0) = 9.9, x(1) = 10;
  S(0, 0) = 0.1 * 0.1;
  EXPECT_FALSE(EkfWifi::InsideWith3Sigma(a, x, S));
  S(0, 0) = 0.03 * 0.03;
  EXPECT_TRUE(EkfWifi::InsideWith3Sigma(a, x, S));
  // Outside the area altogether.
  x(0) = -1;
  EXPECT_FALSE(EkfWifi::InsideWith3Sigma(a, x, S));
}

// SetPose at p with σ_pos, then one IMU increment that gives the device a site-frame
// velocity (1, 1) m/s (heading 0).
std::unique_ptr<EkfWifi> AfterOneStep(EkfWifi::Options o, const Vec2& p, double sigma_pos) {
  auto f = Make(WarehouseMap(), o);
  const double v = sigma_pos * sigma_pos;
  EXPECT_TRUE(f->SetPose(0.0, Vec3(p.x(), p.y(), 0.0), Vec3(v, v, 0.01).asDiagonal()).ok());
  EXPECT_TRUE(f->Apply(Imu(0.1, 1.0, 1.0, 0.0)).ok());
  return f;
}

// Expects c == u with the constraint of `axis` applied (scalar form), and that it moved
// the constrained velocity towards 0.
void ExpectConstrained(const EkfWifi& c, const EkfWifi& u, ConstrainedVelocity axis, double sigma) {
  State x = u.state();
  StateCov S = u.covariance();
  EkfWifi::ConstrainScalar(axis, sigma * sigma, &x, &S);
  EXPECT_LT((c.state() - x).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((c.covariance() - S).cwiseAbs().maxCoeff(), 1e-12);
  const int k = axis == ConstrainedVelocity::kVx ? 2 : 3;
  EXPECT_LT(std::fabs(c.state()(k)), std::fabs(u.state()(k)) - 1e-3);
  EXPECT_LT(c.covariance()(k, k), u.covariance()(k, k));
}

TEST(EkfWifi, ConstraintOnlyWhenThe3SigmaBoxIsInsideAnArea) {
  EkfWifi::Options on, off;
  off.speed_constraint = false;
  // Well inside a1 (σ = 1 m/s, V_x constrained) and a2 (σ = 0.5 m/s, V_y constrained).
  ExpectConstrained(*AfterOneStep(on, {20, 50}, 1.0), *AfterOneStep(off, {20, 50}, 1.0),
                    ConstrainedVelocity::kVx, 1.0);
  ExpectConstrained(*AfterOneStep(on, {49, 35}, 1.0), *AfterOneStep(off, {49, 35}, 1.0),
                    ConstrainedVelocity::kVy, 0.5);
  // Inside a1 but the 3σ box crosses its border (x = 11, 3σ = 3 m): no constraint.
  {
    auto c = AfterOneStep(on, {11, 50}, 1.0), u = AfterOneStep(off, {11, 50}, 1.0);
    EXPECT_EQ(c->state(), u->state());
    EXPECT_EQ(c->covariance(), u->covariance());
    ExpectSameEstimate(c->estimate(), u->estimate());
  }
  // Same point with a certain position (3σ = 0.6 m): constrained.
  ExpectConstrained(*AfterOneStep(on, {11, 50}, 0.2), *AfterOneStep(off, {11, 50}, 0.2),
                    ConstrainedVelocity::kVx, 1.0);
  // On the border of a2 and outside every area: no constraint.
  for (const Vec2& p : {Vec2(40, 35), Vec2(35, 90)}) {
    auto c = AfterOneStep(on, p, 0.2), u = AfterOneStep(off, p, 0.2);
    EXPECT_EQ(c->state(), u->state());
    EXPECT_EQ(c->covariance(), u->covariance());
  }
}

TEST(EkfWifi, AfterScanScheduleDoesNotConstrainPredictionOnlySteps) {
  EkfWifi::Options scan_only;
  scan_only.schedule = EkfWifi::ConstraintSchedule::kAfterScan;
  EkfWifi::Options off;
  off.speed_constraint = false;
  auto c = AfterOneStep(scan_only, {20, 50}, 1.0), u = AfterOneStep(off, {20, 50}, 1.0);
  EXPECT_EQ(c->state(), u->state());
  EXPECT_EQ(c->covariance(), u->covariance());
}

TEST(EkfWifi, ConstraintIsAppliedOncePerStep) {
  // kEveryStep: the constraint of step k is applied after all of the step's corrections,
  // once. Two empty scans (gamma = 0) between IMU samples change nothing.
  auto map = WarehouseMap();
  auto a = Make(map), b = Make(map);
  const Mat3 cov = Vec3(1.0, 1.0, 0.01).asDiagonal();
  ASSERT_TRUE(a->SetPose(0, Vec3(20, 50, 0), cov).ok());
  ASSERT_TRUE(b->SetPose(0, Vec3(20, 50, 0), cov).ok());
  ASSERT_TRUE(a->Apply(Imu(0.1, 1.0, 0.5, 0.0)).ok());
  ASSERT_TRUE(b->Apply(Imu(0.1, 1.0, 0.5, 0.0)).ok());
  ASSERT_TRUE(b->Apply(Scan(0.12, {})).ok());
  ASSERT_TRUE(b->Apply(Scan(0.15, {})).ok());
  ASSERT_TRUE(a->Apply(Imu(0.2, 0.0, 0.0, 0.0)).ok());
  ASSERT_TRUE(b->Apply(Imu(0.2, 0.0, 0.0, 0.0)).ok());
  EXPECT_EQ(a->state(), b->state());
  EXPECT_EQ(a->covariance(), b->covariance());
  // And equals the hand-made sequence predict -> constrain -> predict -> constrain.
  State x;
  x << 20, 50, 0, 0, 0;
  StateCov S = StateCov::Zero();
  S(0, 0) = S(1, 1) = 1.0;
  S(4, 4) = 0.01;
  S(2, 2) = S(3, 3) = 0.01;
  DeviceConfig cfg;
  for (const ImuIncrement& u : {ImuIncrement{1.0, 0.5, 0.0}, ImuIncrement{0, 0, 0}}) {
    const StateCov F = ImuModel::Fx(x, u, 0.1);
    const auto G = ImuModel::G(x);
    x = ImuModel::f(x, u, 0.1);
    S = F * S * F.transpose() + G * cfg.imu.P_diag.asDiagonal() * G.transpose();
    S.diagonal() += cfg.imu.Q_diag;
    EkfWifi::ConstrainScalar(ConstrainedVelocity::kVx, 1.0, &x, &S);
  }
  EXPECT_LT((a->state() - x).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((a->covariance() - S).cwiseAbs().maxCoeff(), 1e-12);
}

// ---------------------------------------------------------------------------------------
// Correction

TEST(EkfWifi, JosephCorrectionMatchesTheTextbookUpdateAndStaysSpd) {
  auto map = WarehouseMap();
  EkfWifi::Options off;
  off.speed_constraint = false;
  auto f = Make(map, off);
  ASSERT_TRUE(f->SetPose(0, Vec3(33, 41, 0.3), Vec3(4.0, 6.0, 0.5).asDiagonal()).ok());
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 1.0);
  double t = 0;
  for (int k = 0; k < 200; ++k) {
    t += 0.1;
    ASSERT_TRUE(f->Apply(Imu(t, 0.01 * noise(rng), 0.01 * noise(rng), 0.001 * noise(rng))).ok());
    if (k % 5 != 0) continue;
    const State x0 = f->state();
    const StateCov S0 = f->covariance();
    const double ll0 = f->log_likelihood();
    std::vector<WifiReading> rs;
    for (ApIndex i : {0u, 2u, 4u, 5u}) rs.push_back({i, RssiModel::h(map->access_point(i), {33, 41}) + noise(rng)});
    ASSERT_TRUE(f->Apply(Scan(t + 0.05, rs)).ok());
    // Textbook EKF update computed here independently.
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(4, 5);
    Eigen::VectorXd nu(4), R(4);
    for (int i = 0; i < 4; ++i) {
      const AccessPoint& ap = map->access_point(rs[i].ap);
      const Vec2 p(x0(0), x0(1));
      H.block<1, 2>(i, 0) = RssiModel::H(ap, p).transpose();
      nu(i) = rs[i].rssi_dbm - RssiModel::h(ap, p);
      R(i) = ap.r_db2;
    }
    const Eigen::MatrixXd S = H * S0 * H.transpose() + Eigen::MatrixXd(R.asDiagonal());
    const Eigen::MatrixXd K = S0 * H.transpose() * S.llt().solve(Eigen::MatrixXd::Identity(4, 4));
    const Eigen::VectorXd x1 = x0 + K * nu;
    const Eigen::MatrixXd S1 = S0 - K * S * K.transpose();
    EXPECT_LT((f->state() - x1).head<4>().cwiseAbs().maxCoeff(), 1e-9);
    EXPECT_NEAR(f->state()(4), WrapAngle(x1(4)), 1e-9);
    EXPECT_LT((f->covariance() - S1).cwiseAbs().maxCoeff(), 1e-9 * (1 + S0.cwiseAbs().maxCoeff()));
    EXPECT_TRUE(IsSpd(f->covariance()));
    EXPECT_EQ(f->estimate().status, TrackStatus::kTracking);
    // log N(ν; 0, S) of the correction.
    const double ll = -0.5 * (nu.dot(S.llt().solve(nu)) + std::log(S.determinant()) + 4 * std::log(2 * M_PI));
    EXPECT_NEAR(f->log_likelihood() - ll0, ll, 1e-9);
  }
}

TEST(EkfWifi, SecondOrderOptionInflatesRNearAnAccessPoint) {
  auto map = WarehouseMap();
  EkfWifi::Options so;
  so.second_order = true;
  so.speed_constraint = false;
  EkfWifi::Options plain;
  plain.speed_constraint = false;
  // Far from the AP with a tight prior: the same as the EKF up to tiny second-order terms.
  {
    auto a = Make(map, plain), b = Make(map, so);
    for (auto* f : {a.get(), b.get()}) {
      ASSERT_TRUE(f->SetPose(0, Vec3(35, 90, 0), Vec3(0.01, 0.01, 0.1).asDiagonal()).ok());
      ASSERT_TRUE(f->Apply(Scan(0.1, {{4, -75.0}})).ok());
    }
    EXPECT_LT((a->state() - b->state()).cwiseAbs().maxCoeff(), 1e-4);
  }
  // Wide prior 6 m from ap4 (30, 50): the EKF jumps and shrinks Σ; second order is cautious.
  {
    auto a = Make(map, plain), b = Make(map, so);
    const Vec2 truth(31, 51);
    for (auto* f : {a.get(), b.get()}) {
      ASSERT_TRUE(f->SetPose(0, Vec3(36, 50, 0), Vec3(25, 25, 0.1).asDiagonal()).ok());
      ASSERT_TRUE(f->Apply(Scan(0.1, Readings(*map, truth, {4}))).ok());
      EXPECT_TRUE(IsSpd(f->covariance()));
    }
    const double trace_so = b->covariance().block(0, 0, 2, 2).trace();
    const double trace_ekf = a->covariance().block(0, 0, 2, 2).trace();
    EXPECT_GT(trace_so, trace_ekf);
  }
}

TEST(EkfWifi, SetStateReplacesTheStateOfATrackingFilter) {
  auto f = Make(WarehouseMap());
  State x;
  x << 1, 2, 0.1, 0.2, 4.0;
  StateCov S = 0.5 * StateCov::Identity();
  EXPECT_EQ(f->SetState(x, S).code(), StatusCode::kFailedPrecondition);  // initializing
  ASSERT_TRUE(f->SetPose(0, Vec3(0, 0, 0), Mat3::Identity()).ok());
  ASSERT_TRUE(f->SetState(x, S).ok());
  EXPECT_NEAR(f->state()(4), WrapAngle(4.0), 1e-15);
  EXPECT_EQ(f->covariance(), S);
  S(0, 0) = -1;
  EXPECT_EQ(f->SetState(x, S).code(), StatusCode::kInvalidArgument);
  x(0) = kNaN;
  EXPECT_EQ(f->SetState(x, 0.5 * StateCov::Identity()).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(f->state()(0), 1.0);
}

TEST(EkfWifi, EmptyScanIsTheIdentity) {
  auto f = Make(WarehouseMap());
  ASSERT_TRUE(f->SetPose(0, Vec3(20, 50, 0.1), Vec3(1.0, 1.0, 0.1).asDiagonal()).ok());
  ASSERT_TRUE(f->Apply(Imu(0.1, 0.3, 0.1, 0.01)).ok());
  const State x = f->state();
  const StateCov S = f->covariance();
  ASSERT_TRUE(f->Apply(Scan(0.15, {})).ok());
  EXPECT_EQ(f->state(), x);
  EXPECT_EQ(f->covariance(), S);
}

TEST(EkfWifi, InnovationGateIsOffByDefaultAndDropsOutliersWhenOn) {
  auto map = WarehouseMap();
  EkfWifi::Options gated;
  gated.gate_chi2 = 9.0;
  auto plain = Make(map), g = Make(map, gated);
  EXPECT_EQ(plain->options().gate_chi2, 0.0);
  for (auto* f : {plain.get(), g.get()})
    ASSERT_TRUE(f->SetPose(0, Vec3(35, 90, 0), Vec3(0.25, 0.25, 0.1).asDiagonal()).ok());
  // A 40 dB outlier from ap0.
  std::vector<WifiReading> rs{{0, RssiModel::h(map->access_point(0), {35, 90}) + 40.0}};
  ASSERT_TRUE(plain->Apply(Scan(0.1, rs)).ok());
  ASSERT_TRUE(g->Apply(Scan(0.1, rs)).ok());
  EXPECT_GT((plain->state().head<2>() - Vec2(35, 90)).norm(), 0.3);
  EXPECT_LT((g->state().head<2>() - Vec2(35, 90)).norm(), 1e-12);
}

TEST(EkfWifi, LargeScanIsAppliedInBatches) {
  // More readings than kMaxBatch (a map with many APs): still converges, covariance SPD.
  SiteMapSpec spec;
  for (int i = 0; i < 40; ++i)
    spec.access_points.push_back({"ap" + std::to_string(i), {3.0 * i, (i % 2) * 50.0}, -40, 3.0, 1.0});
  auto map = *SiteMap::Create(spec);
  auto f = Make(map);
  ASSERT_TRUE(f->SetPose(0, Vec3(50, 20, 0), Vec3(9, 9, 1).asDiagonal()).ok());
  std::vector<ApIndex> all;
  for (ApIndex i = 0; i < 40; ++i) all.push_back(i);
  ASSERT_TRUE(f->Apply(Scan(0.1, Readings(*map, {52, 23}, all))).ok());
  EXPECT_LT((f->state().head<2>() - Vec2(52, 23)).norm(), 0.5);
  EXPECT_TRUE(IsSpd(f->covariance()));
}

TEST(EkfWifi, StaticDeviceConvergesFromAWrongPose) {
  auto map = WarehouseMap();
  auto f = Make(map);
  const Vec2 truth(22, 47);
  ASSERT_TRUE(f->SetPose(0, Vec3(25, 44, 0), Vec3(9, 9, 0.1).asDiagonal()).ok());
  std::mt19937 rng(9);
  std::normal_distribution<double> noise(0, 1.0);
  double t = 0;
  for (int k = 1; k <= 600; ++k) {
    t = 0.1 * k;
    ASSERT_TRUE(f->Apply(Imu(t, 0, 0, 0)).ok());
    if (k % 10 == 0) {
      std::vector<WifiReading> rs;
      for (ApIndex i = 0; i < 6; ++i)
        rs.push_back({i, RssiModel::h(map->access_point(i), truth) + std::sqrt(map->access_point(i).r_db2) * noise(rng)});
      ASSERT_TRUE(f->Apply(Scan(t + 0.01, rs)).ok());
    }
  }
  const Estimate e = f->estimate();
  EXPECT_LT((e.pose.head<2>() - truth).norm(), 1.0);
  EXPECT_EQ(e.status, TrackStatus::kTracking);
}

// ---------------------------------------------------------------------------------------
// Initialization

TEST(EkfWifi, InitializesFromScansOnNoiseFreeRssi) {
  auto map = WarehouseMap();
  const Vec2 truth(13.7, 22.1);
  auto f = Make(map);
  ASSERT_TRUE(f->Apply(Imu(0.1, 0.1, 0, 0)).ok());  // ignored while initializing
  EXPECT_EQ(f->estimate().status, TrackStatus::kInitializing);
  ASSERT_TRUE(f->Apply(Scan(0.5, Readings(*map, truth, {0, 4}))).ok());
  EXPECT_EQ(f->estimate().status, TrackStatus::kInitializing);
  EXPECT_NE(f->estimate().reason.find("heard 2"), std::string::npos) << f->estimate().reason;
  ASSERT_TRUE(f->Apply(Scan(1.5, Readings(*map, truth, {5}))).ok());
  const Estimate e = f->estimate();
  ASSERT_EQ(e.status, TrackStatus::kTracking) << e.reason;
  EXPECT_LT((e.pose.head<2>() - truth).norm(), 1e-6);
  // Position covariance (J^T R^-1 J)^-1: SPD, a few metres at most with 3 APs and R ~ 1.
  Eigen::SelfAdjointEigenSolver<Mat2> eig(e.cov.topLeftCorner<2, 2>());
  EXPECT_GT(eig.eigenvalues().minCoeff(), 0);
  EXPECT_LT(eig.eigenvalues().maxCoeff(), 25.0);
  // Heading unknown: Σ0's variance (25 rad²); velocity 0 with Σ0's variance.
  EXPECT_DOUBLE_EQ(e.cov(2, 2), 25.0);
  EXPECT_EQ(e.velocity, Vec2::Zero());
  EXPECT_DOUBLE_EQ(e.velocity_cov(0, 0), 1.0);  // Options::init_velocity_var: may be walking
  EXPECT_EQ(e.cov(0, 2), 0.0);
}

TEST(EkfWifi, InitialFixMatchesTheFiniteDifferenceInformation) {
  auto map = WarehouseMap();
  auto f = Make(map);
  const Vec2 truth(41, 63);
  auto fix = f->SolveFix(Readings(*map, truth, {0, 1, 2, 3, 4, 5}));
  ASSERT_TRUE(fix.ok()) << fix.status().ToString();
  EXPECT_LT((fix->p - truth).norm(), 1e-7);
  Mat2 N = Mat2::Zero();
  for (ApIndex i = 0; i < 6; ++i) {
    const AccessPoint& ap = map->access_point(i);
    const Vec2 J = RssiModel::H(ap, truth);
    N += J * J.transpose() / ap.r_db2;
  }
  EXPECT_TRUE((fix->cov * N).isApprox(Mat2::Identity(), 1e-6));
}

TEST(EkfWifi, InitializationNeedsReadingsWithinTheWindow) {
  auto map = WarehouseMap();
  const Vec2 truth(35, 70);
  auto f = Make(map);  // init_window 10 s
  ASSERT_TRUE(f->Apply(Scan(0, Readings(*map, truth, {0}))).ok());
  ASSERT_TRUE(f->Apply(Scan(3, Readings(*map, truth, {1}))).ok());
  ASSERT_TRUE(f->Apply(Scan(14, Readings(*map, truth, {2}))).ok());  // the first two are too old
  EXPECT_EQ(f->estimate().status, TrackStatus::kInitializing);
  ASSERT_TRUE(f->Apply(Scan(15, Readings(*map, truth, {3}))).ok());
  EXPECT_EQ(f->estimate().status, TrackStatus::kInitializing);
  ASSERT_TRUE(f->Apply(Scan(16, Readings(*map, truth, {4}))).ok());
  EXPECT_EQ(f->estimate().status, TrackStatus::kTracking);
  EXPECT_LT((f->estimate().pose.head<2>() - truth).norm(), 1e-6);
}

TEST(EkfWifi, CollinearAccessPointsAreRefused) {
  SiteMapSpec spec;
  for (int i = 0; i < 4; ++i) spec.access_points.push_back({"ap" + std::to_string(i), {10.0 * i, 0}, -40, 3.0, 1.0});
  auto map = *SiteMap::Create(spec);
  auto f = Make(map);
  // On the line of the APs both the position and its mirror image fit: J^T R^-1 J is singular.
  ASSERT_TRUE(f->Apply(Scan(1, Readings(*map, {15, 0}, {0, 1, 2, 3}))).ok());
  const Estimate e = f->estimate();
  EXPECT_EQ(e.status, TrackStatus::kInitializing);
  EXPECT_NE(e.reason.find("refused"), std::string::npos) << e.reason;
}

TEST(EkfWifi, SetPoseInitializesVelocityFromSigma0) {
  auto f = Make(WarehouseMap());
  Mat3 cov;
  cov << 2, 0.5, 0.1, 0.5, 3, 0.2, 0.1, 0.2, 0.4;
  ASSERT_TRUE(f->SetPose(2.0, Vec3(5, 6, 7.0), cov).ok());
  const Estimate e = f->estimate();
  EXPECT_EQ(e.status, TrackStatus::kTracking);
  EXPECT_NEAR(e.pose.z(), WrapAngle(7.0), 1e-12);
  EXPECT_TRUE(e.cov.isApprox(cov));
  EXPECT_EQ(e.velocity, Vec2::Zero());
  EXPECT_EQ(e.velocity_cov, Mat2(Vec2(0.01, 0.01).asDiagonal()));
  EXPECT_EQ(e.t, 2.0);
}

// ---------------------------------------------------------------------------------------
// Bad input, divergence, clone

TEST(EkfWifi, BadInputIsRejectedAndLeavesTheEstimateUnchanged) {
  auto map = WarehouseMap();
  auto f = Make(map);
  ASSERT_TRUE(f->SetPose(0, Vec3(20, 50, 0), Vec3(1, 1, 0.1).asDiagonal()).ok());
  ASSERT_TRUE(f->Apply(Imu(0.9, 0.2, 0, 0)).ok());
  ASSERT_TRUE(f->Apply(Scan(0.95, Readings(*map, {20, 50}, {0, 1}))).ok());
  ASSERT_TRUE(f->Apply(Imu(1.0, 0.1, 0, 0)).ok());  // the last event: an IMU sample
  const Estimate before = f->estimate();
  const State x = f->state();
  const StateCov S = f->covariance();

  struct Case {
    const char* what;
    ResolvedEvent e;
    StatusCode code;
  };
  const std::vector<Case> cases = {
      {"NaN dvx", Imu(1.1, kNaN, 0, 0), StatusCode::kInvalidArgument},
      {"Inf dvy", Imu(1.1, 0, kInf, 0), StatusCode::kInvalidArgument},
      {"NaN dtheta", Imu(1.1, 0, 0, kNaN), StatusCode::kInvalidArgument},
      {"zero dt", Imu(1.0, 0.1, 0, 0), StatusCode::kInvalidArgument},  // same time as the last IMU
      {"negative dt", Imu(0.9, 0.1, 0, 0), StatusCode::kInvalidArgument},
      {"NaN time", Imu(kNaN, 0.1, 0, 0), StatusCode::kInvalidArgument},
      {"unknown AP index", Scan(1.2, {{99, -60}}), StatusCode::kInvalidArgument},
      {"NaN RSSI", Scan(1.2, {{1, kNaN}}), StatusCode::kInvalidArgument},
      {"Inf RSSI", Scan(1.2, {{1, -kInf}}), StatusCode::kInvalidArgument},
      {"duplicate AP", Scan(1.2, {{1, -60}, {1, -61}}), StatusCode::kInvalidArgument},
      {"scan before last event", Scan(0.5, {{1, -60}}), StatusCode::kInvalidArgument},
  };
  for (const Case& c : cases) {
    const Status st = f->Apply(c.e);
    EXPECT_EQ(st.code(), c.code) << c.what << ": " << st.ToString();
    EXPECT_FALSE(st.message().empty()) << c.what;
    ExpectSameEstimate(f->estimate(), before);
    EXPECT_EQ(f->state(), x) << c.what;
    EXPECT_EQ(f->covariance(), S) << c.what;
  }
  const Status st = f->Apply(Scan(1.2, {{1, -60}, {7, -61}}));
  EXPECT_NE(st.message().find("wifi.readings[1].ap"), std::string::npos) << st.message();
  // Still works afterwards.
  EXPECT_TRUE(f->Apply(Imu(1.1, 0.0, 0, 0)).ok());
}

TEST(EkfWifi, BadInputWhileInitializingIsRejectedToo) {
  auto map = WarehouseMap();
  auto f = Make(map);
  const Estimate before = f->estimate();
  EXPECT_EQ(f->Apply(Scan(1, {{42, -60}})).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(f->Apply(Imu(1, kNaN, 0, 0)).code(), StatusCode::kInvalidArgument);
  ExpectSameEstimate(f->estimate(), before);
}

TEST(EkfWifi, NumericalFailureKeepsThePreviousStateAndMarksDiverged) {
  auto map = WarehouseMap();
  auto f = Make(map);
  ASSERT_TRUE(f->SetPose(0, Vec3(35, 90, 0), Vec3(1, 1, 0.1).asDiagonal()).ok());
  ASSERT_TRUE(f->Apply(Imu(0.1, 0.1, 0, 0)).ok());
  const State x = f->state();
  const StateCov S = f->covariance();
  // A finite but absurd increment (Resolve() would bound it; filters must survive anyway):
  // the covariance overflows.
  const Status st = f->Apply(Imu(0.2, 1e200, 1e200, 0));
  EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
  EXPECT_EQ(f->state(), x);
  EXPECT_EQ(f->covariance(), S);
  const Estimate e = f->estimate();
  EXPECT_EQ(e.status, TrackStatus::kDiverged);
  EXPECT_NE(e.reason.find("diverged"), std::string::npos) << e.reason;
  // IMU is ignored while diverged; scans from >= 3 APs re-initialize.
  EXPECT_TRUE(f->Apply(Imu(0.3, 0.1, 0, 0)).ok());
  EXPECT_EQ(f->state(), x);
  const Vec2 truth(30, 30);
  ASSERT_TRUE(f->Apply(Scan(0.4, Readings(*map, truth, {0, 1, 4}))).ok());
  EXPECT_EQ(f->estimate().status, TrackStatus::kTracking);
  EXPECT_LT((f->estimate().pose.head<2>() - truth).norm(), 1e-6);
}

TEST(EkfWifi, CloneIsIndependentAndEquivalent) {
  auto map = WarehouseMap();
  auto f = Make(map);
  ASSERT_TRUE(f->SetPose(0, Vec3(20, 50, 0.2), Vec3(1, 1, 0.1).asDiagonal()).ok());
  ASSERT_TRUE(f->Apply(Imu(0.1, 0.5, 0.2, 0.01)).ok());
  std::unique_ptr<Estimator> c = f->Clone();
  EXPECT_EQ(c->kind(), "ekf_wifi");
  ExpectSameEstimate(c->estimate(), f->estimate());
  for (auto* e : {static_cast<Estimator*>(f.get()), c.get()}) {
    ASSERT_TRUE(e->Apply(Imu(0.2, 0.1, 0.0, 0.0)).ok());
    ASSERT_TRUE(e->Apply(Scan(0.25, Readings(*map, {20.1, 50.1}, {0, 2, 4}))).ok());
  }
  ExpectSameEstimate(c->estimate(), f->estimate());
  ASSERT_TRUE(c->Apply(Imu(0.3, 1.0, 0.0, 0.0)).ok());
  EXPECT_NE(c->estimate().pose, f->estimate().pose);
  EXPECT_GE(f->MemoryBytes(), sizeof(EkfWifi));
  f->Reset();
  EXPECT_EQ(f->estimate().status, TrackStatus::kInitializing);
  EXPECT_EQ(c->estimate().status, TrackStatus::kTracking);
}

TEST(EkfWifi, FirstImuSampleUsesTheNominalTimeStep) {
  auto map = WarehouseMap();
  auto f = Make(map);
  ASSERT_TRUE(f->SetPose(0, Vec3(35, 90, 0), Vec3(1, 1, 0.1).asDiagonal()).ok());
  // First IMU sample at t = 1: Ts = nominal 0.1 s (not the 1 s since SetPose).
  ASSERT_TRUE(f->Apply(Imu(1.0, 1.0, 0, 0)).ok());
  DeviceConfig cfg;
  EXPECT_NEAR(f->covariance()(0, 0), 1.0 + 0.01 * 0.1 * 0.1 + cfg.imu.Q_diag(0), 1e-12);
  EXPECT_NEAR(f->state()(0), 35.0, 1e-12);  // position integrates the previous V = 0
  EXPECT_NEAR(f->state()(2), 1.0, 1e-12);
  // Next: Ts = 0.5 s from the timestamps; P and Q scale with Ts / nominal.
  const double var_vx = f->covariance()(2, 2);
  ASSERT_TRUE(f->Apply(Imu(1.5, 0, 0, 0)).ok());
  EXPECT_NEAR(f->state()(0), 35.5, 1e-9);
  EXPECT_NEAR(f->covariance()(2, 2), var_vx + 5 * (cfg.imu.P_diag(0) + cfg.imu.Q_diag(2)), 1e-12);
}

}  // namespace
}  // namespace locd

namespace locd {
namespace {

// Regression: Gauss-Newton with backtracking hit its 100-iteration cap ("did not converge") on
// about 1 in 20 ordinary 5-AP scans whose residuals are large (shadowing of a few dB): near
// the minimum it converges only linearly and the stop rule asked for a step below 1e-9 m.
// Every such scan must give a fix that is a stationary point of the weighted cost.
TEST(EkfWifi, FixConvergesOnNoisyFiveApScans) {
  auto map = WarehouseMap();
  auto f = Make(map);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ux(2, 58), uy(2, 98);
  std::normal_distribution<double> shadow(0, 4.0);  // dB
  int fixes = 0, not_converged = 0, max_iterations = 0;
  for (int k = 0; k < 400; ++k) {
    const Vec2 truth(ux(rng), uy(rng));
    std::vector<ApIndex> aps = {0, 1, 2, 3, 4, 5};
    aps.erase(aps.begin() + k % 6);  // 5 of the 6 APs
    std::vector<WifiReading> rs = Readings(*map, truth, aps);
    for (WifiReading& r : rs) r.rssi_dbm += shadow(rng);
    auto fix = f->SolveFix(rs);
    if (!fix.ok()) {
      if (fix.status().message().find("converge") != std::string::npos) ++not_converged;
      continue;
    }
    ++fixes;
    max_iterations = std::max(max_iterations, fix->iterations);
    // Stationary: the weighted gradient J^T R^-1 e vanishes relative to its terms.
    Vec2 g = Vec2::Zero();
    double scale = 0;
    for (const WifiReading& r : rs) {
      const AccessPoint& ap = map->access_point(r.ap);
      const Vec2 J = RssiModel::H(ap, fix->p);
      const double e = r.rssi_dbm - RssiModel::h(ap, fix->p);
      g += J * e / ap.r_db2;
      scale += J.norm() * std::fabs(e) / ap.r_db2;
    }
    EXPECT_LT(g.norm(), 1e-4 * (1.0 + scale)) << "scan " << k << " fix " << fix->p.transpose();
  }
  EXPECT_EQ(not_converged, 0) << fixes << " fixes";
  EXPECT_GT(fixes, 360);  // the rest: too uncertain (std above kMaxInitStd), not a solver failure
  EXPECT_LT(max_iterations, 100);
}

}  // namespace
}  // namespace locd
