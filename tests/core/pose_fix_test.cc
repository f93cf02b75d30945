// The absolute pose fix (core/events/pose_fix.h, core/models/pose_fix_model.h): its
// validation, the Kalman update's arithmetic, and that every filter kind fuses it — pulled to
// a precise fix while tracking, started by a fix with a heading, Wi-Fi kinds also by one
// without, bad fixes refused with the state unchanged, and snapshots that continue bit for bit
// after fixes.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <numbers>
#include <string>

#include "core/events/events.h"
#include "core/filters/cekf_mh.h"
#include "core/models/pose_fix_model.h"
#include "tests/core/scenario_run.h"

namespace locd {
namespace {

using namespace locd::testing;  // NOLINT: the scenario runs

PoseFix Fix(double x, double y, std::optional<double> theta, double sxy, double sth = 0.02) {
  PoseFix f;
  f.x = x;
  f.y = y;
  f.has_theta = theta.has_value();
  f.theta = theta.value_or(0.0);
  f.cov[0] = f.cov[4] = sxy * sxy;
  if (f.has_theta) f.cov[8] = sth * sth;
  return f;
}

Status ApplyFix(Estimator& e, double t, const PoseFix& f) { return e.Apply(ResolvedEvent{t, f}); }

// ---- validation ----------------------------------------------------------------------------

TEST(PoseFixValidation, WireCovarianceHasFourOrNineEntriesAndIsAValidCovariance) {
  const double c2[4] = {0.01, 0, 0, 0.01};
  const double theta = 0.5;
  auto ok = MakePoseFix(1, 2, nullptr, c2, 4);
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_FALSE(ok->has_theta);
  EXPECT_EQ(ok->Cov(1, 1), 0.01);
  auto wrong = MakePoseFix(1, 2, &theta, c2, 4);
  EXPECT_EQ(wrong.status().message(), "pose_fix.covariance: 4 entries, 9 expected (3x3 of x, y, theta, row-major)");
  const double c3[9] = {0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.001};
  EXPECT_TRUE(MakePoseFix(1, 2, &theta, c3, 9).ok());
  const double not_pd[4] = {0.01, 0.02, 0.02, 0.01};
  EXPECT_EQ(MakePoseFix(1, 2, nullptr, not_pd, 4).status().message(), "pose_fix.covariance: not positive definite");
  const double asym[4] = {0.01, 0.001, 0, 0.01};
  EXPECT_EQ(MakePoseFix(1, 2, nullptr, asym, 4).status().message(), "pose_fix.covariance: not symmetric");
  const double tiny[4] = {1e-12, 0, 0, 0.01};
  EXPECT_NE(MakePoseFix(1, 2, nullptr, tiny, 4).status().message().find("variance 1e-12 of x outside"),
            std::string::npos);
  const double nan_c[4] = {NAN, 0, 0, 0.01};
  EXPECT_EQ(MakePoseFix(1, 2, nullptr, nan_c, 4).status().message(), "pose_fix.covariance: not finite");
  EXPECT_NE(MakePoseFix(2e6, 2, nullptr, c2, 4).status().message().find("pose_fix.x: |value| 2e+06 exceeds 1e+06 m"),
            std::string::npos);
  const double far_theta = 11;
  EXPECT_NE(MakePoseFix(1, 2, &far_theta, c3, 9).status().message().find("pose_fix.theta"), std::string::npos);
  // The raw event path validates it too (ValidateEvent, Resolve).
  PoseFix bad = *ok;
  bad.cov[1] = bad.cov[3] = 0.5;
  EXPECT_EQ(ValidateEvent(Event{1.0, bad}).message(), "pose_fix.covariance: not positive definite");
}

// ---- the update's arithmetic ----------------------------------------------------------------

TEST(PoseFixModelTest, KalmanUpdateOfAUnitPriorByAUnitFix) {
  // x = 0, P = I, z = (1, 0) with R = I: the gain is 1/2 on x and y, theta untouched.
  const Vec3 x = Vec3::Zero();
  const Mat3 P = Mat3::Identity();
  const PoseFix z = Fix(1, 0, std::nullopt, 1.0);
  auto r = PoseFixModel::Update<3>(x, P, PoseIndices{}, z);
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR(r->x(0), 0.5, 1e-15);
  EXPECT_NEAR(r->x(1), 0.0, 1e-15);
  EXPECT_NEAR(r->x(2), 0.0, 1e-15);
  EXPECT_NEAR(r->P(0, 0), 0.5, 1e-15);
  EXPECT_NEAR(r->P(1, 1), 0.5, 1e-15);
  EXPECT_NEAR(r->P(2, 2), 1.0, 1e-15);
  EXPECT_NEAR(r->nis, 0.5, 1e-15);  // nu^T S^-1 nu = 1 / 2
  EXPECT_NEAR(r->log_likelihood, -0.5 * (0.5 + std::log(std::pow(2 * std::numbers::pi * 2, 2))), 1e-12);
  // The heading residual is wrapped: theta^ = 3.1, z = -3.1 is 0.083 rad away, not 6.2.
  const PoseFix zt = Fix(0, 0, -3.1, 1.0, 1.0);
  auto rt = PoseFixModel::Update<3>(Vec3(0, 0, 3.1), P, PoseIndices{}, zt);
  ASSERT_TRUE(rt.ok());
  EXPECT_NEAR(rt->x(2), 3.1 + 0.5 * (2 * std::numbers::pi - 6.2), 1e-12);
  // Indices of a larger state: (0, 1, 4) of a 5-state, velocity correlated through P.
  Eigen::Matrix<double, 5, 1> x5 = Eigen::Matrix<double, 5, 1>::Zero();
  Eigen::Matrix<double, 5, 5> P5 = Eigen::Matrix<double, 5, 5>::Identity();
  P5(0, 2) = P5(2, 0) = 0.5;
  auto r5 = PoseFixModel::Update<5>(x5, P5, PoseIndices{0, 1, 4}, z);
  ASSERT_TRUE(r5.ok());
  EXPECT_NEAR(r5->x(0), 0.5, 1e-15);
  EXPECT_NEAR(r5->x(2), 0.25, 1e-15);  // K(2,0) = P(2,0) / S = 0.5 / 2
}

// ---- every filter kind ------------------------------------------------------------------------

class EveryKind : public ::testing::TestWithParam<std::string> {
 protected:
  std::unique_ptr<Estimator> Fresh() {
    const ScenarioRun& run = RunFor(GetParam());
    return Make(ConfigFor(GetParam(), run, 500), run);
  }
  // A filter tracking from SetPose at (x0, y0, th0) with std 0.5 m / 0.2 rad, at t0.
  std::unique_ptr<Estimator> Tracking() {
    auto e = Fresh();
    Mat3 cov = Mat3::Zero();
    cov.diagonal() << 0.25, 0.25, 0.04;
    EXPECT_TRUE(e->SetPose(t0, Vec3(x0, y0, th0), cov).ok());
    return e;
  }
  static double PosStd(const Estimate& e) { return std::sqrt(e.cov(0, 0) + e.cov(1, 1)); }
  const double t0 = 10.0, x0 = 5.0, y0 = 5.0, th0 = 0.3;
};

TEST_P(EveryKind, IsPulledToAPreciseFixWhileTracking) {
  auto e = Tracking();
  const Estimate before = e->estimate();
  ASSERT_EQ(before.status, TrackStatus::kTracking);
  const PoseFix z = Fix(5.4, 4.8, 0.4, 0.01);
  ASSERT_TRUE(ApplyFix(*e, t0 + 0.01, z).ok());
  const Estimate after = e->estimate();
  EXPECT_EQ(after.status, TrackStatus::kTracking) << after.reason;
  EXPECT_TRUE(after.pose.allFinite() && after.cov.allFinite());
  EXPECT_LT(std::hypot(after.pose.x() - z.x, after.pose.y() - z.y), 0.05)
      << "from " << before.pose.transpose() << " to " << after.pose.transpose();
  EXPECT_LT(std::fabs(WrapAngle(after.pose.z() - 0.4)), 0.1);
  EXPECT_LT(PosStd(after), 0.1 * PosStd(before));
  EXPECT_DOUBLE_EQ(after.t, t0 + 0.01);
  // A fix without a heading moves the position only (the heading stays near the fix's 0.4).
  const PoseFix z2 = Fix(5.5, 4.8, std::nullopt, 0.01);
  ASSERT_TRUE(ApplyFix(*e, t0 + 0.02, z2).ok());
  const Estimate after2 = e->estimate();
  EXPECT_LT(std::hypot(after2.pose.x() - 5.45, after2.pose.y() - 4.8), 0.05) << after2.pose.transpose();
  EXPECT_LT(std::fabs(WrapAngle(after2.pose.z() - 0.4)), 0.1);
}

TEST_P(EveryKind, AFixWithAHeadingStartsTracking) {
  auto e = Fresh();
  ASSERT_NE(e->estimate().status, TrackStatus::kTracking);
  const PoseFix z = Fix(3.0, 4.0, -1.0, 0.05, 0.05);
  ASSERT_TRUE(ApplyFix(*e, t0, z).ok());
  const Estimate s = e->estimate();
  EXPECT_EQ(s.status, TrackStatus::kTracking) << s.reason;
  EXPECT_LT(std::hypot(s.pose.x() - 3.0, s.pose.y() - 4.0), 0.05);
  EXPECT_LT(std::fabs(WrapAngle(s.pose.z() + 1.0)), 0.05);
  EXPECT_GT(PosStd(s), 0.03);  // the fix's own uncertainty, not less
  EXPECT_LT(PosStd(s), 0.1);
}

TEST_P(EveryKind, AFixWithoutAHeadingStartsOnlyTheWifiKinds) {
  auto e = Fresh();
  ASSERT_TRUE(ApplyFix(*e, t0, Fix(3.0, 4.0, std::nullopt, 0.05)).ok());
  const Estimate s = e->estimate();
  if (IsWifi(GetParam())) {
    EXPECT_EQ(s.status, TrackStatus::kTracking) << s.reason;
    EXPECT_LT(std::hypot(s.pose.x() - 3.0, s.pose.y() - 4.0), 1e-9);
  } else {
    EXPECT_EQ(s.status, TrackStatus::kInitializing) << "a vehicle's heading cannot come from a position";
  }
}

TEST_P(EveryKind, ABadFixIsRefusedAndChangesNothing) {
  auto e = Tracking();
  std::string before;
  e->SaveState(&before);
  PoseFix bad = Fix(5.4, 4.8, 0.4, 0.01);
  bad.cov[1] = bad.cov[3] = 1.0;  // not positive definite
  const Status st = ApplyFix(*e, t0 + 0.01, bad);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("pose_fix.covariance"), std::string::npos) << st.message();
  std::string after;
  e->SaveState(&after);
  EXPECT_EQ(before, after);
}

TEST_P(EveryKind, ASnapshotAfterFixesContinuesBitForBit) {
  auto a = Tracking();
  ASSERT_TRUE(ApplyFix(*a, t0 + 0.01, Fix(5.4, 4.8, 0.4, 0.05)).ok());
  std::string snap;
  a->SaveState(&snap);
  auto b = Fresh();
  ASSERT_TRUE(b->LoadState(snap).ok());
  for (int k = 2; k < 6; ++k) {
    const PoseFix z = Fix(5.4 + 0.01 * k, 4.8, k % 2 ? std::optional<double>(0.4) : std::nullopt, 0.05);
    ASSERT_TRUE(ApplyFix(*a, t0 + 0.01 * k, z).ok());
    ASSERT_TRUE(ApplyFix(*b, t0 + 0.01 * k, z).ok());
    const Estimate ea = a->estimate(), eb = b->estimate();
    EXPECT_EQ(0, std::memcmp(ea.pose.data(), eb.pose.data(), sizeof(double) * 3));
    EXPECT_EQ(0, std::memcmp(ea.cov.data(), eb.cov.data(), sizeof(double) * 9));
  }
}

INSTANTIATE_TEST_SUITE_P(Kinds, EveryKind, ::testing::ValuesIn(KnownFilterKinds()),
                         [](const auto& info) { return info.param; });

TEST(PoseFixBank, AFixWithAHeadingSettlesCekfMhsHeadingHypotheses) {
  const ScenarioRun& run = RfidRun();
  auto e = Make(ConfigFor("cekf_mh", run), run);
  Mat3 cov = Mat3::Zero();
  cov.diagonal() << 0.01, 0.01, 0.09;  // heading std 0.3 rad: the bank splits
  ASSERT_TRUE(e->SetPose(1.0, Vec3(5, 5, 0.3), cov).ok());
  auto& bank = static_cast<CekfMh&>(*e);
  ASSERT_GT(bank.weights().size(), 1u);
  ASSERT_TRUE(ApplyFix(*e, 1.01, Fix(5, 5, 0.5, 0.01, 0.01)).ok());
  EXPECT_EQ(bank.weights().size(), 1u);
  EXPECT_LT(std::fabs(WrapAngle(e->estimate().pose.z() - 0.5)), 0.02);
}

}  // namespace
}  // namespace locd
