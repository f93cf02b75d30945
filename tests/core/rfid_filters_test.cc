// Common behaviour of the RFID filters (odometry, cekf, qekf, pf): creation and config
// errors, bad input leaves the state unchanged, numerical failure -> diverged -> re-localized,
// SetPose, Clone, PF reproducibility, and a step-time print for the PF (not asserted).
#include <gtest/gtest.h>

#include <time.h>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <numbers>

#include "core/filters/cekf.h"
#include "core/filters/cekf_ht.h"
#include "core/filters/cekf_mh.h"
#include "core/filters/dead_reckoning.h"
#include "core/filters/particle_filter.h"
#include "core/filters/qekf.h"
#include "core/filters/rfid_kalman_filter.h"
#include "tests/core/rfid_test_util.h"

namespace locd {
namespace {

using CreateFn = std::function<StatusOr<std::unique_ptr<Estimator>>(std::shared_ptr<const SiteMap>, const DeviceConfig&)>;

struct Kind {
  const char* name;
  CreateFn create;
};

std::vector<Kind> Kinds() {
  return {{"odometry", DeadReckoning::Create},
          {"cekf", [](auto m, const auto& c) { return Cekf::Create(std::move(m), c); }},
          {"cekf_ht", [](auto m, const auto& c) { return CekfHt::Create(std::move(m), c); }},
          {"cekf_pass", CekfHt::CreateOncePerPass},
          {"cekf_mh", CekfMh::Create},
          {"qekf", Qekf::Create},
          {"pf", ParticleFilter::Create}};
}

constexpr double kDeg = std::numbers::pi / 180;

DeviceConfig Cfg(const char* kind) {
  DeviceConfig c = testing::Reader2Config(kind);
  c.filter.particles = 300;
  return c;
}

// A filter that has localized and tracked for a while on the paper's reader-2 start.
std::unique_ptr<Estimator> Tracking(const Kind& k, std::shared_ptr<const SiteMap> map, testing::DriveSim* sim) {
  auto e = k.create(map, Cfg(k.name));
  EXPECT_TRUE(e.ok()) << e.status().ToString();
  sim->Run(e->get(), 3.0);
  EXPECT_EQ((*e)->estimate().status, TrackStatus::kTracking) << k.name << ": " << (*e)->estimate().reason;
  return std::move(*e);
}

class RfidFilters : public ::testing::TestWithParam<Kind> {
 protected:
  std::shared_ptr<const SiteMap> map_ = testing::GridMap(30, 20);
  testing::DriveSim sim_{map_, Cfg("cekf").reader, Vec3(1.75, 4.5, 100 * kDeg)};
};

TEST_P(RfidFilters, CreateChecksMapAndConfig) {
  const Kind& k = GetParam();
  auto empty = k.create(testing::EmptyMap(), Cfg(k.name));
  ASSERT_FALSE(empty.ok());
  EXPECT_EQ(empty.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(empty.status().message(), "site map has no RFID tags");
  EXPECT_EQ(k.create(nullptr, Cfg(k.name)).status().code(), StatusCode::kFailedPrecondition);

  DeviceConfig c = Cfg(k.name);
  c.reader.radius = 0;
  EXPECT_EQ(k.create(map_, c).status().code(), StatusCode::kInvalidArgument);
  c = Cfg(k.name);
  c.reader.shape = DetectionShape::kRectangle;
  c.reader.width = -0.1;
  EXPECT_EQ(k.create(map_, c).status().code(), StatusCode::kInvalidArgument);
  c = Cfg(k.name);
  c.reader.R << 1e-4, 0, 0, -1e-4;  // not positive definite
  auto bad_r = k.create(map_, c);
  EXPECT_EQ(bad_r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad_r.status().message().find("rfid_reader.measurement_covariance"), std::string::npos);
  c = Cfg(k.name);
  c.reader.R << 1e-4, 1e-5, 0, 1e-4;  // not symmetric
  EXPECT_EQ(k.create(map_, c).status().code(), StatusCode::kInvalidArgument);
  c = Cfg(k.name);
  c.odometry.alpha(1, 2) = -0.01;
  auto bad_alpha = k.create(map_, c);
  EXPECT_EQ(bad_alpha.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad_alpha.status().message().find("alpha"), std::string::npos);
  EXPECT_TRUE(k.create(map_, Cfg(k.name)).ok());
}

TEST(RfidFiltersPf, ParticleCountIsChecked) {
  auto map = testing::GridMap(4, 4);
  DeviceConfig c = Cfg("pf");
  for (int n : {0, -5, ParticleFilter::kMaxParticles + 1}) {
    c.filter.particles = n;
    auto e = ParticleFilter::Create(map, c);
    EXPECT_EQ(e.status().code(), StatusCode::kInvalidArgument) << n;
  }
  c.filter.particles = 1;
  EXPECT_TRUE(ParticleFilter::Create(map, c).ok());
}

TEST_P(RfidFilters, KindAndInitialState) {
  auto e = GetParam().create(map_, Cfg(GetParam().name)).value();
  EXPECT_EQ(e->kind(), GetParam().name);
  EXPECT_EQ(e->estimate().status, TrackStatus::kInitializing);
  EXPECT_FALSE(e->estimate().reason.empty());
  EXPECT_GT(e->MemoryBytes(), sizeof(Estimator));
}

TEST_P(RfidFilters, BadInputIsRejectedAndLeavesTheStateUnchanged) {
  auto e = Tracking(GetParam(), map_, &sim_);
  const Estimate before = e->estimate();
  const double t = before.t;
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  struct Bad {
    ResolvedEvent ev;
    const char* what;
  };
  const std::vector<Bad> bad = {
      {testing::Odo(t + 0.003, nan, 0, 0), "odometry.dx"},
      {testing::Odo(t + 0.003, 0, inf, 0), "odometry.dy"},
      {testing::Odo(t + 0.003, 0, 0, -inf), "odometry.dtheta"},
      {ResolvedEvent{t + 0.003, OdometryIncrement{0, 0, 0, nan}}, "odometry.dphi_e"},
      {testing::Odo(t, 0.001, 0, 0), "zero or negative time step"},         // same t as the last odometry
      {testing::Odo(t - 0.010, 0.001, 0, 0), "before the last applied event"},
      {testing::Scan(t - 0.010, {}), "before the last applied event"},
      {testing::Odo(nan, 0.001, 0, 0), "t: not finite"},
      {testing::Scan(t + 0.003, {static_cast<TagIndex>(map_->tags().size())}), "out of range"},
      {testing::Scan(t + 0.003, {3, 3}), "duplicate"},
  };
  for (const Bad& b : bad) {
    const Status st = e->Apply(b.ev);
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << b.what << ": " << st.ToString();
    EXPECT_NE(st.message().find(b.what), std::string::npos) << st.message();
    testing::ExpectSameEstimate(before, e->estimate());
  }
  // SetPose validation (Estimator) leaves it unchanged too.
  EXPECT_FALSE(e->SetPose(t + 1, Vec3(nan, 0, 0), Mat3::Identity()).ok());
  EXPECT_FALSE(e->SetPose(t + 1, Vec3(0, 0, 0), -Mat3::Identity()).ok());
  testing::ExpectSameEstimate(before, e->estimate());
  // And the filter still works.
  sim_.Run(e.get(), 0.5);
  EXPECT_EQ(e->estimate().status, TrackStatus::kTracking);
}

TEST_P(RfidFilters, BadInputWhileInitializingIsRejected) {
  auto e = GetParam().create(map_, Cfg(GetParam().name)).value();
  ASSERT_TRUE(e->Apply(testing::Scan(0.02, {5})).ok());
  const Estimate before = e->estimate();
  EXPECT_EQ(e->Apply(testing::Odo(0.03, NAN, 0, 0)).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(e->Apply(testing::Scan(0.04, {100000})).code(), StatusCode::kInvalidArgument);
  testing::ExpectSameEstimate(before, e->estimate());
}

TEST_P(RfidFilters, InjectedNumericalFailureDivergesKeepsStateAndRelocalizes) {
  auto e = Tracking(GetParam(), map_, &sim_);
  const Estimate before = e->estimate();
  if (auto* k = dynamic_cast<RfidKalmanFilter*>(e.get())) k->InjectNumericalFailureForTest();
  if (auto* p = dynamic_cast<ParticleFilter*>(e.get())) p->InjectNumericalFailureForTest();
  if (auto* b = dynamic_cast<CekfMh*>(e.get())) b->InjectNumericalFailureForTest();
  const Status st = e->Apply(testing::Odo(before.t + 0.003, 0.0003, 0, 0));
  EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
  const Estimate after = e->estimate();
  EXPECT_EQ(after.status, TrackStatus::kDiverged);
  EXPECT_NE(after.reason.find("diverged: motion update"), std::string::npos) << after.reason;
  EXPECT_NE(after.reason.find("global localization"), std::string::npos) << after.reason;
  EXPECT_TRUE(after.pose == before.pose);
  EXPECT_TRUE(after.cov == before.cov);
  // Driving on over two more tags re-localizes.
  sim_.Run(e.get(), 6.0);
  EXPECT_EQ(e->estimate().status, TrackStatus::kTracking) << e->estimate().reason;
}

TEST_P(RfidFilters, HugeCovarianceOverflowIsANumericalFailure) {
  // Kalman filters: P near the largest double overflows in eq. 22. (The PF's covariance is
  // computed from particles; its failure path is covered by the injected failure test.)
  if (GetParam().name == std::string("pf")) GTEST_SKIP();
  auto e = GetParam().create(map_, Cfg(GetParam().name)).value();
  const double big = 1.7e308;
  ASSERT_TRUE(e->SetPose(1.0, Vec3(1, 1, 0.3), Mat3::Identity() * big).ok());
  const Estimate before = e->estimate();
  Status st;
  double t = 1.0;
  for (int k = 0; k < 5 && st.ok(); ++k) {
    t += 0.003;
    st = e->Apply(testing::Odo(t, 0.5, 0.5, 0.5));
  }
  EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
  EXPECT_EQ(e->estimate().status, TrackStatus::kDiverged);
  EXPECT_NE(e->estimate().reason.find("diverged"), std::string::npos);
  if (GetParam().name != std::string("pf")) {
    EXPECT_TRUE(e->estimate().cov.allFinite());
  }
  (void)before;
}

TEST_P(RfidFilters, SetPoseStartsTrackingFromThatPose) {
  auto e = GetParam().create(map_, Cfg(GetParam().name)).value();
  const Vec3 pose(2.0, 3.0, 0.5);
  const Mat3 cov = Eigen::Vector3d(1e-4, 2e-4, 1e-3).asDiagonal();
  ASSERT_TRUE(e->SetPose(0.5, pose, cov).ok());
  const Estimate s = e->estimate();
  EXPECT_EQ(s.status, TrackStatus::kTracking);
  EXPECT_EQ(s.t, 0.5);
  const double tol = GetParam().name == std::string("pf") ? 0.01 : 1e-12;
  EXPECT_LT((s.pose - pose).norm(), tol);
  EXPECT_LT((s.cov - cov).norm(), GetParam().name == std::string("pf") ? 3e-4 : 1e-15);
  // Moves with odometry.
  ASSERT_TRUE(e->Apply(testing::Odo(0.6, 0.1, 0, 0)).ok());
  EXPECT_NEAR(e->estimate().pose.x(), 2.0 + 0.1 * std::cos(0.5), 0.01);
  e->Reset();
  EXPECT_EQ(e->estimate().status, TrackStatus::kInitializing);
}

TEST_P(RfidFilters, CloneIsAnIndependentCopy) {
  auto e = Tracking(GetParam(), map_, &sim_);
  auto c = e->Clone();
  testing::ExpectSameEstimate(e->estimate(), c->estimate());
  EXPECT_EQ(c->kind(), e->kind());
  EXPECT_GE(c->MemoryBytes(), e->MemoryBytes() * 9 / 10);  // capacities may differ
  testing::DriveSim s2 = sim_;
  sim_.Run(e.get(), 1.0);
  s2.Run(c.get(), 1.0);
  testing::ExpectSameEstimate(e->estimate(), c->estimate());
}

TEST_P(RfidFilters, RunsThePaperStart) {
  // Smoke test of the whole chain: odometry noise as modelled, 8 s along the paper's start
  // (three tags). Accuracy is measured with locsim on the paper's scenario, not here; the
  // faithful CEKF can jump to the wrong side of a tag it leaves with ~9 cm lateral offset
  // and a PF may pick the wrong one of the two mirror-image headings the first tags allow, so
  // the bound is loose.
  auto e = GetParam().create(map_, Cfg(GetParam().name)).value();
  sim_.model = OdometryModel(testing::NoisyOdometry());
  sim_.noise_scale = 1.0;
  double sum2 = 0;
  int n = 0;
  sim_.Run(e.get(), 8.0, [&](const ResolvedEvent& ev, Status st) {
    ASSERT_TRUE(st.ok()) << st.ToString();
    const Estimate est = e->estimate();
    if (est.status != TrackStatus::kTracking) return;
    sum2 += (est.pose.head<2>() - sim_.truth.head<2>()).squaredNorm();
    ++n;
  });
  ASSERT_GT(n, 100);
  const double rmse = std::sqrt(sum2 / n);
  std::printf("[ %s ] RMSE on the first 8 s of the paper's start: %.1f mm\n", GetParam().name, rmse * 1e3);
  EXPECT_LT(rmse, 0.5);
}

// Regression (issue 9): a filter 0.5 m and 60 deg off with a tight covariance kept reporting
// `tracking`. The windowed NIS of the read tags must report `diverged`, and the filter must
// re-localize from the rolling two-tag fix and track again.
TEST_P(RfidFilters, DivergenceIsDetectedFromTheInnovationsAndRecovered) {
  const Kind& k = GetParam();
  auto e = Tracking(k, map_, &sim_);
  const Vec3 truth = sim_.truth;
  ASSERT_TRUE(e->SetPose(e->last_time(), truth + Vec3(0.3, -0.4, 60 * kDeg), Mat3::Identity() * 1e-6).ok());
  bool reported = false;
  sim_.Run(e.get(), 16.0, [&](const ResolvedEvent&, Status st) {
    ASSERT_TRUE(st.ok()) << st.ToString();
    const Estimate est = e->estimate();
    if (est.status == TrackStatus::kDiverged && est.reason.find("windowed NIS") != std::string::npos) reported = true;
  });
  const Estimate end = e->estimate();
  const double err = (end.pose.head<2>() - sim_.truth.head<2>()).norm();
  const double head_err = std::fabs(WrapAngle(end.pose.z() - sim_.truth.z()));
  const InnovationMonitor& mon = k.name == std::string("pf")        ? dynamic_cast<ParticleFilter*>(e.get())->monitor()
                                 : k.name == std::string("cekf_mh") ? dynamic_cast<CekfMh*>(e.get())->monitor()
                                                                    : dynamic_cast<RfidKalmanFilter*>(e.get())->monitor();
  const int64_t recoveries = mon.recoveries();
  if (k.name == std::string("odometry")) {  // reports, never re-localizes
    EXPECT_TRUE(reported);
    EXPECT_EQ(end.status, TrackStatus::kDiverged);
    EXPECT_EQ(recoveries, 0);
    return;
  }
  if (k.name != std::string("pf")) {  // the PF may get there by re-initializing in a region first
    // Detected at the first read of a second tag, which also completes the two-tag fix: the
    // filter re-localizes in the same read cycle, so `diverged` is reported only between a
    // detection and a fix (the odometry kind above shows it).
    EXPECT_GE(mon.detections(), 1) << k.name;
    EXPECT_GE(recoveries, 1) << k.name;
  }
  EXPECT_EQ(end.status, TrackStatus::kTracking) << k.name << ": " << end.reason;
  EXPECT_LT(err, 0.08) << k.name << " at " << end.pose.transpose() << ", truth " << sim_.truth.transpose();
  EXPECT_LT(head_err, 10 * kDeg) << k.name;
}

INSTANTIATE_TEST_SUITE_P(Kinds, RfidFilters, ::testing::ValuesIn(Kinds()),
                         [](const auto& info) { return std::string(info.param.name); });

// ---- PF specifics -----------------------------------------------------------------------

Estimate RunPf(uint64_t seed, int particles) {
  auto map = testing::GridMap(30, 20);
  DeviceConfig c = Cfg("pf");
  c.filter.seed = seed;
  c.filter.particles = particles;
  auto e = ParticleFilter::Create(map, c).value();
  testing::DriveSim sim(map, c.reader, Vec3(1.75, 4.5, 100 * kDeg));
  sim.model = OdometryModel(testing::NoisyOdometry());
  sim.noise_scale = 1.0;
  sim.Run(e.get(), 6.0);
  return e->estimate();
}

TEST(RfidFiltersPf, IdenticalSeedsGiveBitIdenticalResults) {
  const Estimate a = RunPf(7, 500), b = RunPf(7, 500);
  EXPECT_EQ(a.status, TrackStatus::kTracking);
  testing::ExpectSameEstimate(a, b);
}

TEST(RfidFiltersPf, DifferentSeedsGiveDifferentResults) {
  const Estimate a = RunPf(7, 500), b = RunPf(8, 500);
  EXPECT_FALSE(a.pose == b.pose);
}

TEST(RfidFiltersPf, ReinitializesInTheDetectionRegionWhenNoParticleSurvives) {
  auto map = testing::GridMap(10, 10);
  DeviceConfig c = Cfg("pf");
  auto e = ParticleFilter::Create(map, c).value();
  auto* pf = dynamic_cast<ParticleFilter*>(e.get());
  // Claim to be 1 m away from tag T5-5 (1.25, 1.25), then read it.
  ASSERT_TRUE(e->SetPose(0, Vec3(0.25, 0.25, 0.2), Mat3::Identity() * 1e-6).ok());
  const TagIndex t55 = *map->FindTag("T5-5");
  ASSERT_TRUE(e->Apply(testing::Scan(0.02, {t55})).ok());
  EXPECT_EQ(pf->stats().reinits, 1);
  const Estimate est = e->estimate();
  EXPECT_LT((est.pose.head<2>() - map->tag(t55).pos).norm(), 0.02);
  EXPECT_NEAR(est.pose.z(), 0.2, 0.01);  // headings kept: no two-tag fix since SetPose
  EXPECT_NEAR(est.cov(0, 0), 0.1 * 0.1 / 4, 0.1 * 0.1 / 4 * 0.25);  // uniform over the disk
}

// Regression (issue 9): a re-initialization kept each particle's heading, so a set that was
// 100 deg off stayed 100 deg off, held by the tags. Once two distinct tags gave a two-tag fix,
// re-initializations draw the headings from it.
TEST(RfidFiltersPf, ReinitializationDrawsHeadingsFromTheTwoTagFix) {
  auto map = testing::GridMap(30, 20);
  DeviceConfig c = Cfg("pf");
  auto e = ParticleFilter::Create(map, c).value();
  testing::DriveSim sim(map, c.reader, Vec3(1.75, 4.3, 100 * kDeg));
  ASSERT_TRUE(e->SetPose(0, Vec3(1.75, 4.3, 0.0), Mat3::Identity() * 1e-6).ok());  // heading 100 deg off
  sim.Run(e.get(), 16.0);
  auto* pf = dynamic_cast<ParticleFilter*>(e.get());
  EXPECT_GE(pf->stats().reinits, 2);
  const Estimate est = e->estimate();
  EXPECT_LT(std::fabs(WrapAngle(est.pose.z() - sim.truth.z())), 10 * kDeg)
      << est.pose.z() / kDeg << " deg, truth " << sim.truth.z() / kDeg;
  EXPECT_LT((est.pose.head<2>() - sim.truth.head<2>()).norm(), 0.08);
}

TEST(RfidFiltersPf, SeenNothingRemovesParticlesThatWouldReadATag) {
  auto map = testing::GridMap(10, 10);
  DeviceConfig c = Cfg("pf");
  auto e = ParticleFilter::Create(map, c).value();
  // A wide cloud around tag T5-5; an empty read cycle says the vehicle is not over it.
  ASSERT_TRUE(e->SetPose(0, Vec3(1.25, 1.25, 0), Mat3::Identity() * (0.08 * 0.08)).ok());
  ASSERT_TRUE(e->Apply(testing::Scan(0.02, {})).ok());
  const Estimate est = e->estimate();
  EXPECT_GT((est.pose.head<2>() - Vec2(1.25, 1.25)).norm() + std::sqrt(est.cov(0, 0) + est.cov(1, 1)), 0.1);
  EXPECT_GT(est.cov(0, 0) + est.cov(1, 1), 2 * 0.08 * 0.08);  // the hole in the middle widens the cloud
}

TEST(RfidFiltersPf, RegressionParticlesDeepInsideTheBorderBandWeighOne) {
  // Broke once: with isotropic R, particles between r - 8 sqrt(trace R) and r - 8 sigma indexed
  // the Phi table below 0 (non-finite weights, INTERNAL in the measurement update).
  auto map = testing::GridMap(10, 10);
  DeviceConfig c = Cfg("pf");  // R = (5 mm)^2 I, r = 0.1: band |z| in (0.043, 0.06)
  auto e = ParticleFilter::Create(map, c).value();
  const TagIndex tag = *map->FindTag("T5-5");
  const Vec2 t = map->tag(tag).pos;
  ASSERT_TRUE(e->SetPose(0, Vec3(t.x() + 0.05, t.y(), 0), Mat3::Identity() * 1e-8).ok());
  const Estimate before = e->estimate();
  ASSERT_TRUE(e->Apply(testing::Scan(0.02, {tag})).ok());
  const Estimate after = e->estimate();
  EXPECT_EQ(after.status, TrackStatus::kTracking);
  EXPECT_TRUE(after.pose.allFinite());
  EXPECT_LT((after.pose - before.pose).norm(), 1e-3);
}

TEST(RfidFiltersPf, PrintsStepTime) {
  // Per paper 1 Table I: one motion plus one measurement update (with a read tag). Printed,
  // not asserted (shared machines).
  auto map = testing::GridMap(30, 20);
  for (int n : {100, 1000}) {
    DeviceConfig c = Cfg("pf");
    c.filter.particles = n;
    auto e = ParticleFilter::Create(map, c).value();
    const TagIndex tag = *map->FindTag("T10-10");
    ASSERT_TRUE(e->SetPose(0, Vec3(2.5, 2.5, 0), Mat3::Identity() * 1e-3).ok());
    double t = 0;
    const int steps = 2000;
    // Thread CPU time, less sensitive than wall time to other processes on a shared machine.
    const auto cpu = [] {
      timespec ts;
      clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
      return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
    };
    const double t0 = cpu();
    for (int k = 0; k < steps; ++k) {
      t += 0.003;
      const double dir = (k / 50) % 2 ? -1 : 1;  // wiggle over the tag
      ASSERT_TRUE(e->Apply(testing::Odo(t, dir * 0.0003, 0, 0)).ok());
      ASSERT_TRUE(e->Apply(testing::Scan(t, {tag})).ok());
    }
    const double us = (cpu() - t0) / steps;
    std::printf("[ pf ] %d particles: %.1f us (thread CPU) per motion+measurement update\n", n, us);
  }
}

}  // namespace
}  // namespace locd
