// cekf_ht: the chord update at the exit of a detection region.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/filters/cekf_ht.h"
#include "tests/core/rfid_test_util.h"

namespace locd {
namespace {

struct Pass {
  std::shared_ptr<const SiteMap> map = testing::SingleTagMap(Vec2(0, 0.25));
  DeviceConfig cfg = testing::Reader2Config("cekf_ht");
  std::unique_ptr<Estimator> est = CekfHt::Create(map, cfg).value();
  CekfHt* ht = dynamic_cast<CekfHt*>(est.get());

  // Truth drives along +y at x = truth_x; the estimate starts at x = est_x, both at y = 0.
  Estimate Drive(double truth_x, double est_x) {
    const Mat3 P0 = Eigen::Vector3d(0.03 * 0.03, 0.01 * 0.01, 1e-6).asDiagonal();
    EXPECT_TRUE(est->SetPose(0, Vec3(est_x, 0, std::numbers::pi / 2), P0).ok());
    testing::DriveSim sim(map, cfg.reader, Vec3(truth_x, 0, std::numbers::pi / 2));
    sim.Run(est.get(), 4.5, [](const ResolvedEvent&, Status st) { ASSERT_TRUE(st.ok()) << st.ToString(); });
    truth = sim.truth;
    return est->estimate();
  }
  Vec3 truth;
};

TEST(CekfHt, ChordUpdateRecoversTheLateralOffset) {
  Pass p;
  const Estimate e = p.Drive(0.06, 0.03);
  EXPECT_EQ(p.est->kind(), "cekf_ht");
  EXPECT_EQ(p.ht->ht_stats().chord_updates, 1);
  EXPECT_EQ(p.ht->ht_stats().along_updates, 0);
  EXPECT_LT(std::fabs(e.pose.x() - p.truth.x()), 0.01) << e.pose.transpose() << " vs " << p.truth.transpose();
  EXPECT_LT(std::fabs(e.pose.y() - p.truth.y()), 0.01);
  EXPECT_EQ(p.ht->stats().case3_rows, 0);  // the chord update replaced case 3
}

TEST(CekfHt, AmbiguousSideUsesOnlyTheAlongTrackComponent) {
  Pass p;
  const Estimate e = p.Drive(0.06, 0.0);  // estimate on the centre line: both sides equally likely
  EXPECT_EQ(p.ht->ht_stats().chord_updates, 0);
  EXPECT_EQ(p.ht->ht_stats().along_updates, 1);
  EXPECT_LT(std::fabs(e.pose.x()), 0.005);                  // no lateral guess
  EXPECT_LT(std::fabs(e.pose.y() - p.truth.y()), 0.01);     // along-track fixed
}

TEST(CekfHt, CloneAndBadInputFollowTheBaseContract) {
  Pass p;
  p.Drive(0.06, 0.03);
  const Estimate before = p.est->estimate();
  EXPECT_EQ(p.est->Apply(testing::Scan(before.t + 0.02, {7})).code(), StatusCode::kInvalidArgument);
  testing::ExpectSameEstimate(before, p.est->estimate());
  auto c = p.est->Clone();
  EXPECT_EQ(c->kind(), "cekf_ht");
  testing::ExpectSameEstimate(before, c->estimate());
}

}  // namespace
}  // namespace locd

namespace locd {
namespace {

// Regression (issue 9): with noise on every 3 ms odometry increment the summed odometry path
// over a pass is ~1.18 x the chord, and the old straightness gate (path <= 1.02 chord + 1 mm)
// skipped every chord update: cekf_ht was identical to cekf on noisy odometry.
TEST(CekfHt, ChordUpdateFiresWithNoisyOdometryIncrements) {
  Pass p;
  const Mat3 P0 = Eigen::Vector3d(0.03 * 0.03, 0.01 * 0.01, 1e-6).asDiagonal();
  ASSERT_TRUE(p.est->SetPose(0, Vec3(0.03, 0, std::numbers::pi / 2), P0).ok());
  testing::DriveSim sim(p.map, p.cfg.reader, Vec3(0.06, 0, std::numbers::pi / 2));
  sim.model = OdometryModel(p.cfg.odometry);  // the noise the filter models
  sim.noise_scale = 1.0;
  sim.Run(p.est.get(), 4.5, [](const ResolvedEvent&, Status st) { ASSERT_TRUE(st.ok()) << st.ToString(); });
  EXPECT_EQ(p.ht->ht_stats().chord_updates + p.ht->ht_stats().along_updates, 1);
  EXPECT_EQ(p.ht->ht_stats().chord_skipped, 0);
  EXPECT_LT(std::fabs(p.est->estimate().pose.x() - sim.truth.x()), 0.015);
}

// A curved pass (the heading turns by more than 5 deg over the tag) gets no chord update.
TEST(CekfHt, CurvedPassIsLeftToCase3) {
  Pass p;
  const Mat3 P0 = Eigen::Vector3d(0.03 * 0.03, 0.01 * 0.01, 1e-6).asDiagonal();
  ASSERT_TRUE(p.est->SetPose(0, Vec3(0.03, 0, std::numbers::pi / 2), P0).ok());
  testing::DriveSim sim(p.map, p.cfg.reader, Vec3(0.06, 0, std::numbers::pi / 2));
  sim.omega = 0.1;  // rad/s: ~11 deg over the 2 s pass
  sim.Run(p.est.get(), 4.5);
  EXPECT_EQ(p.ht->ht_stats().chord_updates + p.ht->ht_stats().along_updates, 0);
  EXPECT_EQ(p.ht->ht_stats().chord_skipped, 1);
}

// miss_reads: a pass interrupted by one missed read cycle is one pass when miss_reads = 2 (one
// chord update at the real exit), two passes when miss_reads = 1.
TEST(CekfHt, MissReadsKeepsAPassAcrossAMissedRead) {
  for (int miss_reads : {1, 2}) {
    Pass p;
    p.cfg.filter.miss_reads = miss_reads;
    p.est = CekfHt::Create(p.map, p.cfg).value();
    p.ht = dynamic_cast<CekfHt*>(p.est.get());
    const Mat3 P0 = Eigen::Vector3d(0.03 * 0.03, 0.01 * 0.01, 1e-6).asDiagonal();
    ASSERT_TRUE(p.est->SetPose(0, Vec3(0.03, 0, std::numbers::pi / 2), P0).ok());
    testing::DriveSim sim(p.map, p.cfg.reader, Vec3(0.06, 0, std::numbers::pi / 2));
    int reads = 0;
    bool dropped = false;
    // Drive by hand: the read cycle after the 40th read of the tag is lost.
    const double dt = sim.dt_odo;
    for (double t = dt; t < 4.5; t += dt) {
      const OdometryIncrement u{sim.vx * dt, 0, 0, 0};
      sim.truth = OdometryModel::f(sim.truth, u);
      ASSERT_TRUE(p.est->Apply(ResolvedEvent{QuantizeTime(t), u}).ok());
      if (std::fmod(t + 1e-9, sim.dt_rfid) < dt) {
        std::vector<TagIndex> seen = sim.TrueScan();
        if (!seen.empty() && ++reads == 41 && !dropped) {
          dropped = true;
          seen.clear();
        }
        ASSERT_TRUE(p.est->Apply(ResolvedEvent{QuantizeTime(t), RfidScan{seen}}).ok());
      }
    }
    ASSERT_TRUE(dropped);
    const auto& s = p.ht->ht_stats();
    if (miss_reads == 2) {
      EXPECT_EQ(s.chord_updates + s.along_updates, 1);
      EXPECT_EQ(p.ht->stats().case3_rows, 0);
      EXPECT_LT(std::fabs(p.est->estimate().pose.x() - sim.truth.x()), 0.015);
    } else {
      // The miss ends the first pass (a chord from a short chord, or skipped), and the rest is a
      // pass without an observed entry.
      EXPECT_GE(s.chord_updates + s.along_updates + s.chord_skipped, 2);
    }
  }
}

}  // namespace
}  // namespace locd

namespace locd {
namespace {

// cekf_pass: one constraint row per pass at most (besides the chord update), where cekf_ht
// repeats case 2 in every read cycle while the estimate violates it.
TEST(CekfPass, UsesEachPassOnce) {
  for (const bool once : {false, true}) {
    auto map = testing::SingleTagMap(Vec2(0, 0.25));
    DeviceConfig cfg = testing::Reader2Config(once ? "cekf_pass" : "cekf_ht");
    auto est = (once ? CekfHt::CreateOncePerPass(map, cfg) : CekfHt::Create(map, cfg)).value();
    auto* ht = dynamic_cast<CekfHt*>(est.get());
    EXPECT_EQ(est->kind(), once ? "cekf_pass" : "cekf_ht");
    // The estimate 7 cm further out than a truth that passes 6 cm beside the tag: the reads
    // are outside the estimated region (case 2).
    const Mat3 P0 = Eigen::Vector3d(0.03 * 0.03, 0.01 * 0.01, 1e-6).asDiagonal();
    ASSERT_TRUE(est->SetPose(0, Vec3(0.13, 0, std::numbers::pi / 2), P0).ok());
    testing::DriveSim sim(map, cfg.reader, Vec3(0.06, 0, std::numbers::pi / 2));
    sim.Run(est.get(), 4.5, [](const ResolvedEvent&, Status st) { ASSERT_TRUE(st.ok()) << st.ToString(); });
    const int64_t rows = ht->stats().case2_rows + ht->stats().case3_rows;
    if (once) {
      EXPECT_LE(rows, 2);
      EXPECT_EQ(ht->stats().case2_rows, 1);
    } else {
      EXPECT_GT(rows, 2);
    }
    EXPECT_EQ(ht->ht_stats().chord_updates + ht->ht_stats().along_updates, 1);
    EXPECT_LT(std::fabs(est->estimate().pose.x() - sim.truth.x()), 0.02) << (once ? "cekf_pass" : "cekf_ht");
  }
}

}  // namespace
}  // namespace locd
