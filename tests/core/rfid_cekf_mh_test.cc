// cekf_mh: the bank of cekf_pass filters over heading hypotheses after two-tag localization.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <vector>

#include "core/filters/cekf_ht.h"
#include "core/filters/cekf_mh.h"
#include "core/filters/factory.h"
#include "core/filters/filter_spec.h"
#include "tests/core/rfid_test_util.h"

namespace locd {
namespace {

constexpr double kDeg = std::numbers::pi / 180;

std::string Snapshot(const Estimator& e) {
  std::string s;
  e.SaveState(&s);
  return s;
}

// The paper's reader-2 start: heading 100 deg, first tags (1.75, 4.5) and (1.75, 4.75); the
// two-tag fix says ~90 deg.
struct Drive {
  std::shared_ptr<const SiteMap> map = testing::GridMap(30, 20);
  DeviceConfig cfg = testing::Reader2Config("cekf_mh");
  std::unique_ptr<Estimator> est = MakeEstimator(cfg, map).value();
  CekfMh* mh = dynamic_cast<CekfMh*>(est.get());
  testing::DriveSim sim{map, cfg.reader, Vec3(1.75, 4.5, 100 * kDeg)};

  // Runs until the filter tracks (at most `max_s`); returns false if it never does.
  bool RunUntilTracking(double max_s = 10.0) {
    const double end = sim.t + max_s;
    while (sim.t < end) {
      sim.Run(est.get(), 0.003);
      if (est->estimate().status == TrackStatus::kTracking) return true;
    }
    return false;
  }
};

TEST(CekfMh, FactoryCreatesTheKind) {
  Drive d;
  ASSERT_NE(d.mh, nullptr);
  EXPECT_EQ(d.est->kind(), "cekf_mh");
  EXPECT_TRUE(IsKnownFilterKind("cekf_mh"));
  auto spec = ParseFilterSpec("cekf_mh:miss_reads=3");
  ASSERT_TRUE(spec.ok()) << spec.status().ToString();
  EXPECT_EQ(spec->kind, "cekf_mh");
  EXPECT_EQ(d.mh->hypotheses(), 1);
  EXPECT_EQ(d.est->estimate().status, TrackStatus::kInitializing);
}

// Right after the two-tag fix the bank holds 2M+1 hypotheses spaced 2 sigma_theta / M around
// the fix's heading, sigma_theta from the fix's covariance (the same fix as cekf_pass's).
TEST(CekfMh, SplitsAfterTheTwoTagFix) {
  Drive d;
  auto pass = CekfHt::CreateOncePerPass(d.map, testing::Reader2Config("cekf_pass")).value();
  testing::DriveSim sim2{d.map, d.cfg.reader, Vec3(1.75, 4.5, 100 * kDeg)};
  ASSERT_TRUE(d.RunUntilTracking());
  while (pass->estimate().status != TrackStatus::kTracking && sim2.t < 10) sim2.Run(pass.get(), 0.003);
  ASSERT_EQ(pass->estimate().status, TrackStatus::kTracking);
  ASSERT_EQ(pass->last_time(), d.est->last_time());  // the same events
  ASSERT_EQ(d.mh->hypotheses(), CekfMh::kHypotheses);
  const double sigma = std::sqrt(pass->estimate().cov(2, 2));
  ASSERT_GT(sigma, CekfMh::kMinSplitStd);
  const double delta = 2 * sigma / CekfMh::kSide;
  const std::vector<Vec3> m = d.mh->means();
  const std::vector<double> w = d.mh->weights();
  double sum = 0;
  for (int j = 0; j < CekfMh::kHypotheses; ++j) {
    EXPECT_NEAR(WrapAngle(m[j].z() - pass->estimate().pose.z()), (j - CekfMh::kSide) * delta, 1e-9) << j;
    sum += w[j];
  }
  EXPECT_NEAR(sum, 1.0, 1e-12);
  // The prior weights are symmetric and peak at the fix's heading.
  EXPECT_NEAR(w[0], w[CekfMh::kHypotheses - 1], 1e-12);
  EXPECT_GT(w[CekfMh::kSide], w[0]);
  // The mixture's heading is the fix's; its heading variance is close to the fix's.
  const Estimate e = d.est->estimate();
  EXPECT_NEAR(WrapAngle(e.pose.z() - pass->estimate().pose.z()), 0.0, 1e-9);
  EXPECT_GT(e.cov(2, 2), 0.8 * sigma * sigma);
  EXPECT_LT(e.cov(2, 2), 1.05 * sigma * sigma);
}

// While the bank is split the mixture covariance is at least the best component's in the
// heading, and right after the split (all components share one covariance) it exceeds it by
// a positive semi-definite spread-of-means term. The hypotheses far from the truth lose
// weight and are pruned; the bank collapses to one filter near the true heading.
TEST(CekfMh, WrongHeadingsLoseWeightAndTheBankCollapses) {
  Drive d;
  ASSERT_TRUE(d.RunUntilTracking());
  ASSERT_EQ(d.mh->hypotheses(), CekfMh::kHypotheses);
  {
    const Estimate e = d.est->estimate();
    const Mat3 Pc = d.mh->covariances()[CekfMh::kSide];
    const Eigen::SelfAdjointEigenSolver<Mat3> es(e.cov - Pc);
    EXPECT_GT(es.eigenvalues().minCoeff(), -1e-12);
    EXPECT_GT(e.cov(2, 2), Pc(2, 2));
  }
  // Index of the hypothesis furthest from the true heading (100 deg; the fix is ~90).
  const std::vector<Vec3> m0 = d.mh->means();
  int far = 0;
  for (int j = 0; j < CekfMh::kHypotheses; ++j)
    if (std::fabs(WrapAngle(m0[j].z() - d.sim.truth.z())) > std::fabs(WrapAngle(m0[far].z() - d.sim.truth.z())))
      far = j;
  const double w_far0 = d.mh->weights()[far];
  EXPECT_GT(w_far0, 0.0);
  // Total weight of the hypotheses more than 30 deg off the true heading.
  auto far_weight = [&] {
    const std::vector<Vec3> m = d.mh->means();
    const std::vector<double> w = d.mh->weights();
    double s = 0;
    for (size_t j = 0; j < m.size(); ++j)
      if (std::fabs(WrapAngle(m[j].z() - d.sim.truth.z())) > 30 * kDeg) s += w[j];
    return s;
  };
  const double far0 = far_weight();
  EXPECT_GT(far0, 0.05);
  double far_min = far0;
  double error_at_collapse = NAN;
  double collapsed_at = -1;
  int steps_split = 0;
  const double t0 = d.sim.t;
  while (d.sim.t < t0 + 25.0) {
    d.sim.Run(d.est.get(), 0.02);
    if (d.mh->hypotheses() > 1) {
      ++steps_split;
      const Estimate e = d.est->estimate();
      const std::vector<double> w = d.mh->weights();
      const size_t best = std::max_element(w.begin(), w.end()) - w.begin();
      ASSERT_GE(e.cov(2, 2), d.mh->covariances()[best](2, 2) * (1 - 1e-12)) << "t " << d.sim.t;
      far_min = std::min(far_min, far_weight());
    } else if (collapsed_at < 0) {
      collapsed_at = d.sim.t - t0;
      error_at_collapse = std::fabs(WrapAngle(d.est->estimate().pose.z() - d.sim.truth.z()));
    }
  }
  EXPECT_GT(steps_split, 10);
  EXPECT_LT(far_min, 0.01) << "prior weight more than 30 deg off " << far0;
  EXPECT_LT(error_at_collapse, 5 * kDeg);
  ASSERT_GE(collapsed_at, 0) << "the bank never collapsed";
  EXPECT_EQ(d.mh->hypotheses(), 1);
  EXPECT_EQ(d.est->estimate().status, TrackStatus::kTracking);
  EXPECT_LT(std::fabs(WrapAngle(d.est->estimate().pose.z() - d.sim.truth.z())), 3 * kDeg)
      << d.est->estimate().pose.z() / kDeg << " vs " << d.sim.truth.z() / kDeg;
  std::printf("[ cekf_mh  ] collapsed %.2f s after the fix, %.2f deg off; weight > 30 deg off %.3f -> %.4f; "
              "furthest hypothesis %d, prior weight %.3f\n",
              collapsed_at, error_at_collapse / kDeg, far0, far_min, far, w_far0);
}

// Bad input while the bank is split changes nothing (same snapshot bytes).
TEST(CekfMh, BadInputLeavesTheBankUnchanged) {
  Drive d;
  ASSERT_TRUE(d.RunUntilTracking());
  d.sim.Run(d.est.get(), 0.5);
  ASSERT_GT(d.mh->hypotheses(), 1);
  const std::string before = Snapshot(*d.est);
  const double t = d.est->last_time();
  const TagIndex n = static_cast<TagIndex>(d.map->tags().size());
  EXPECT_EQ(d.est->Apply(testing::Odo(t + 0.003, NAN, 0, 0)).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(d.est->Apply(testing::Odo(t + 0.003, 0, INFINITY, 0)).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(d.est->Apply(testing::Scan(t + 0.02, {n})).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(d.est->Apply(testing::Scan(t + 0.02, {3, 3})).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(d.est->Apply(testing::Odo(t - 1.0, 0.001, 0, 0)).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(Snapshot(*d.est), before);
  // And it still runs.
  d.sim.Run(d.est.get(), 0.1, [](const ResolvedEvent&, Status st) { ASSERT_TRUE(st.ok()) << st.ToString(); });
}

// SaveState -> LoadState into a new instance -> continue gives exactly the estimates of the
// uninterrupted run (snapshots taken while split, and after the collapse).
TEST(CekfMh, RestoredBankContinuesBitForBit) {
  for (const double cut : {0.5, 20.0}) {
    Drive d;
    ASSERT_TRUE(d.RunUntilTracking());
    d.sim.Run(d.est.get(), cut);
    const int hyps = d.mh->hypotheses();
    if (cut < 1) {
      ASSERT_GT(hyps, 1);
    }
    std::unique_ptr<Estimator> copy = MakeEstimator(d.cfg, d.map).value();
    ASSERT_TRUE(copy->LoadState(Snapshot(*d.est)).ok());
    EXPECT_EQ(Snapshot(*copy), Snapshot(*d.est));
    // A split bank is restored in the lean shape (its hypotheses differ only in their heads).
    EXPECT_EQ(dynamic_cast<CekfMh*>(copy.get())->lean_for_test(), d.mh->lean_for_test());
    if (cut < 1) {
      EXPECT_TRUE(d.mh->lean_for_test());
    }
    int events = 0;
    d.sim.Run(d.est.get(), 15.0, [&](const ResolvedEvent& e, Status st) {
      ASSERT_TRUE(st.ok()) << st.ToString();
      ASSERT_TRUE(copy->Apply(e).ok());
      testing::ExpectSameEstimate(d.est->estimate(), copy->estimate());
      ++events;
    });
    EXPECT_GT(events, 1000);
    EXPECT_EQ(Snapshot(*copy), Snapshot(*d.est)) << "cut at " << cut << " s, " << hyps << " hypotheses";
  }
}

// A numerical failure of every component: INTERNAL, diverged, and the bank re-localizes (and
// splits again) from the next two-tag fix.
TEST(CekfMh, FailureOfTheLastComponentDivergesAndRelocalizes) {
  Drive d;
  ASSERT_TRUE(d.RunUntilTracking());
  d.sim.Run(d.est.get(), 0.3);
  ASSERT_GT(d.mh->hypotheses(), 1);
  d.mh->InjectNumericalFailureForTest();
  const Status st = d.est->Apply(testing::Odo(d.est->last_time() + 0.003, 0.0003, 0, 0));
  d.sim.t = d.est->last_time();
  EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
  EXPECT_EQ(d.mh->hypotheses(), 1);
  EXPECT_EQ(d.est->estimate().status, TrackStatus::kDiverged) << d.est->estimate().reason;
  bool split_again = false;
  d.sim.Run(d.est.get(), 10.0, [&](const ResolvedEvent&, Status) { split_again = split_again || d.mh->hypotheses() > 1; });
  EXPECT_TRUE(split_again);
  EXPECT_EQ(d.est->estimate().status, TrackStatus::kTracking) << d.est->estimate().reason;
}


// The lean shape (one lead filter, a head per hypothesis) gives bit for bit what a bank of
// complete cekf_pass filters gives (the full shape, the bank's code before the lean one), at
// every event: splits after the two-tag fix and after SetPose, collapses and re-splits on noisy
// turning odometry, a pose fix while split, reads of a tag far from every hypothesis (their
// monitors find them inconsistent: the lean bank falls back to the full shape), and a numerical
// failure of every hypothesis.
TEST(CekfMh, LeanBankIsBitForBitTheBankOfCompleteFilters) {
  const std::shared_ptr<const SiteMap> map = testing::GridMap(80, 80);
  const DeviceConfig cfg = testing::Reader2Config("cekf_mh");
  std::unique_ptr<Estimator> lean_est = MakeEstimator(cfg, map).value(), full_est = MakeEstimator(cfg, map).value();
  CekfMh* lean = dynamic_cast<CekfMh*>(lean_est.get());
  CekfMh* full = dynamic_cast<CekfMh*>(full_est.get());
  full->DisableLeanForTest();
  testing::DriveSim sim{map, cfg.reader, Vec3(1.0, 1.2, 10 * kDeg)};
  sim.vx = 0.2;
  sim.omega = 0.02;
  sim.noise_scale = 3.0;
  int events = 0, lean_split = 0, full_split = 0, fallback_split = 0;
  auto apply_both = [&](const ResolvedEvent& e, Status st) {
    const Status st2 = full->Apply(e);
    ASSERT_EQ(st.code(), st2.code()) << st.ToString() << " vs " << st2.ToString();
    testing::ExpectSameEstimate(lean->estimate(), full->estimate());
    ASSERT_EQ(lean->weights(), full->weights());
    ASSERT_FALSE(full->lean_for_test());
    if (lean->hypotheses() > 1) (lean->lean_for_test() ? lean_split : fallback_split)++;
    if (full->hypotheses() > 1) ++full_split;
    if (++events % 500 == 0) {
      ASSERT_EQ(Snapshot(*lean), Snapshot(*full)) << "event " << events;
    }
  };
  auto event = [&](const ResolvedEvent& e) { apply_both(e, lean->Apply(e)); };
  auto run = [&](double s) {
    sim.t = std::max(sim.t, lean->last_time());  // after the events applied here
    sim.next_rfid = std::max(sim.next_rfid, sim.t);
    sim.Run(lean, s, apply_both);
  };
  auto set_pose = [&] {  // heading std 0.2 rad: a split at once
    const Vec3 p = sim.truth + Vec3(0.01, -0.01, 0.05);
    const Mat3 cov = Vec3(1e-4, 1e-4, 0.04).asDiagonal();
    const double t = lean->last_time() + 0.001;
    ASSERT_TRUE(lean->SetPose(t, p, cov).ok());
    ASSERT_TRUE(full->SetPose(t, p, cov).ok());
    ASSERT_TRUE(lean->lean_for_test());
    ASSERT_GT(full->hypotheses(), 1);
    testing::ExpectSameEstimate(lean->estimate(), full->estimate());
  };
  run(8.0);
  ASSERT_GT(lean_split, 10) << "never split after the fix: " << lean->estimate().reason;
  // A pose fix without a heading while split: every hypothesis's Kalman update and likelihood.
  set_pose();
  PoseFix fix;
  fix.x = sim.truth.x() + 0.01;
  fix.y = sim.truth.y() - 0.01;
  fix.cov = {4e-4, 0, 0, 0, 4e-4, 0, 0, 0, 0};
  event(ResolvedEvent{lean->last_time(), fix});
  run(15.0);
  // Reads of a tag far from the vehicle while split: inconsistent innovations everywhere.
  set_pose();
  // Two distinct tags (the monitor needs both), metres away.
  ASSERT_GT((map->tag(1).pos - sim.truth.head<2>()).norm(), 1.0);
  // A detection of the monitor happens only in the full shape (the lean step refuses it).
  const int64_t detections = lean->monitor().detections();
  for (int k = 0; k < 40; ++k) event(testing::Scan(lean->last_time() + 0.02, {static_cast<TagIndex>(k % 2)}));
  EXPECT_GT(lean->monitor().detections(), detections) << "no fallback to the full shape";
  run(10.0);
  // A numerical failure of every hypothesis while split.
  set_pose();
  const size_t lean_bytes = lean->MemoryBytes(), full_bytes = full->MemoryBytes();
  EXPECT_LT(lean_bytes, full_bytes / 2) << lean_bytes << " vs " << full_bytes;
  lean->InjectNumericalFailureForTest();
  full->InjectNumericalFailureForTest();
  run(15.0);
  EXPECT_EQ(Snapshot(*lean), Snapshot(*full));
  EXPECT_GT(lean_split, 1000);
  EXPECT_EQ(lean_split + fallback_split, full_split);
  std::printf("[ cekf_mh  ] %d events, %d split (%d of them in the full shape after a fallback); split bank %zu "
              "bytes lean, %zu full\n",
              events, full_split, fallback_split, lean_bytes, full_bytes);
}

}  // namespace
}  // namespace locd
