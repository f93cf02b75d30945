// Scenario regression tests of the accuracy ordering (fixed seeds, few runs: CI has 2 cores).
// The figures over 100 runs are in docs/accuracy.md; the commands are in docs/scenarios.md.
//
// Tests named *Target* check the targets of issue 2. A target the filters do not meet yet is
// DISABLED_ with the measured numbers; the scenario is not weakened to make it pass.
#include <gtest/gtest.h>

#include <map>
#include <string>

#include "core/sim/evaluator.h"
#include "core/sim/scenario.h"

namespace locd::sim {
namespace {

std::string ScenarioPath(const std::string& name) {
  return std::string(LOCD_SOURCE_DIR) + "/tests/scenarios/" + name + ".json";
}

// Mean position RMSE (m) per filter spec over `runs` runs from seed 1.
std::map<std::string, FilterSummary> RunScenario(const std::string& name, const std::vector<std::string>& specs,
                                                 int runs) {
  auto sc = LoadScenarioFile(ScenarioPath(name));
  EXPECT_TRUE(sc.ok()) << sc.status().ToString();
  auto ev = Evaluate(*sc, specs, runs, 1, 2);
  EXPECT_TRUE(ev.ok()) << ev.status().ToString();
  std::map<std::string, FilterSummary> out;
  for (const FilterSummary& s : ev->summary) {
    EXPECT_EQ(s.initialized_runs, runs) << s.spec;
    out[s.spec] = s;
    std::printf("%s %-22s RMSE %.1f +- %.1f mm, NEES %.2f, in bound %.1f%%\n", name.c_str(), s.spec.c_str(),
                s.position_rmse.mean * 1e3, s.position_rmse.std * 1e3, s.mean_nees.mean, s.nees_in_bound.mean * 100);
  }
  return out;
}

double Rmse(const std::map<std::string, FilterSummary>& m, const std::string& spec) {
  return m.at(spec).position_rmse.mean;
}

class Paper1Reader2 : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    results_ = new std::map<std::string, FilterSummary>(
        RunScenario("paper1_reader2", {"odometry", "qekf", "cekf", "cekf_ht", "cekf_mh", "pf:100", "pf:1000"}, 4));
  }
  static void TearDownTestSuite() { delete results_; }
  static std::map<std::string, FilterSummary>* results_;
};
std::map<std::string, FilterSummary>* Paper1Reader2::results_ = nullptr;

// The ordering the filters achieve today (4 runs, seeds 1-4):
// odometry 358 mm >> PF100 117 > PF1000 75 > CEKF 44 > QEKF 38 > CEKF_HT 36 mm.
TEST_F(Paper1Reader2, AchievedOrdering) {
  const auto& r = *results_;
  // Odometry is dominated by the ~10 deg heading error of two-tag global localization.
  EXPECT_GT(Rmse(r, "odometry"), 0.30);
  EXPECT_LT(Rmse(r, "odometry"), 0.45);
  for (const char* f : {"qekf", "cekf", "pf:100", "pf:1000"}) EXPECT_LT(Rmse(r, f), 0.5 * Rmse(r, "odometry")) << f;
  EXPECT_LT(Rmse(r, "qekf"), 0.06);
  EXPECT_LT(Rmse(r, "cekf"), 0.08);
}

TEST_F(Paper1Reader2, TargetPf100WorseThanBothKalmanFilters) {
  const auto& r = *results_;
  EXPECT_GT(Rmse(r, "pf:100"), Rmse(r, "qekf"));
  EXPECT_GT(Rmse(r, "pf:100"), Rmse(r, "cekf"));
}

// Held only while the PF's particle set collapsed (PF1000 ~75 mm). With roughening in the PF
// (core/filters/particle_filter.h, rfid engineer, 2026-12-13) 4 runs give CEKF 43.7 mm vs
// PF1000 33.7 mm; the faithful CEKF misses this target (cekf_ht meets it, test below). Enable
// when it holds.
TEST_F(Paper1Reader2, DISABLED_TargetCekfWithinTenPercentOfPf1000) {
  const auto& r = *results_;
  EXPECT_LE(Rmse(r, "cekf"), 1.10 * Rmse(r, "pf:1000"));
}

// The improved CEKF variant (cekf_ht, core/filters/cekf_ht.h) against the same targets.
TEST_F(Paper1Reader2, TargetImprovedCekfBetterThanQekf) {
  const auto& r = *results_;
  EXPECT_LT(Rmse(r, "cekf_ht"), Rmse(r, "qekf"));
}

TEST_F(Paper1Reader2, TargetImprovedCekfWithinTenPercentOfPf1000) {
  const auto& r = *results_;
  EXPECT_LE(Rmse(r, "cekf_ht"), 1.10 * Rmse(r, "pf:1000"));
  EXPECT_GT(Rmse(r, "pf:100"), Rmse(r, "cekf_ht"));
}

// Issue 9 §2 on the heading-hypothesis bank: >= 90% of steps inside the 95% NEES bound and not
// worse than PF1000 in the same runs. The bank was at 81% over 100 runs (67.3% and 34.0 mm vs
// PF1000's 33.7 on seeds 1-4: both tests failed) until the chord update counted the odometry
// noise over the chord (core/filters/cekf_ht.h); seeds 1-4 now give 91.4% and 32.8 mm
// (docs/accuracy.md has the 100 runs).
TEST_F(Paper1Reader2, TargetHeadingBankConsistent) {
  EXPECT_GE(results_->at("cekf_mh").nees_in_bound.mean, 0.90);
}

TEST_F(Paper1Reader2, TargetHeadingBankNotWorseThanPf1000) {
  const auto& r = *results_;
  EXPECT_LE(Rmse(r, "cekf_mh"), Rmse(r, "pf:1000"));
}

// Measured with the filters of 2026-12-13: 4 runs (seeds 1-4) QEKF 38.3 +- 0.9 mm, CEKF
// 43.7 +- 4.3 mm; 100 runs QEKF 38.2 +- 1.4 mm, CEKF 45.9 +- 12.1 mm — the faithful CEKF is
// worse than the QEKF on this scenario (the improved cekf_ht meets it, test above). Enable
// when it holds.
TEST_F(Paper1Reader2, DISABLED_TargetCekfBetterThanQekf) {
  const auto& r = *results_;
  EXPECT_LT(Rmse(r, "cekf"), Rmse(r, "qekf"));
}

// Measured with the filters of 2026-12-13: 8 runs (seeds 1-8) unconstrained 4.09 m,
// constrained 3.83 m mean RMS (6% lower); 100 runs 3.04 m vs 2.54 m (16% lower; medians 1.67 m
// vs 1.40 m). The target is >= 19% lower (paper 2: 1.48 m vs 1.20 m). Enable when it holds.
TEST(Paper2Warehouse, DISABLED_TargetConstrainedAtLeast19PercentBetter) {
  const auto r = RunScenario("paper2_warehouse", {"ekf_wifi:unconstrained", "ekf_wifi"}, 8);
  EXPECT_LE(Rmse(r, "ekf_wifi"), 0.81 * Rmse(r, "ekf_wifi:unconstrained"));
}

TEST(Paper2Warehouse, AchievedOrdering) {
  const auto r = RunScenario("paper2_warehouse", {"ekf_wifi:unconstrained", "ekf_wifi"}, 8);
  EXPECT_LT(Rmse(r, "ekf_wifi"), Rmse(r, "ekf_wifi:unconstrained"));
}

// The heading-hypothesis bank (ekf_wifi_mh, core/filters/ekf_wifi_mh.h) exists because the
// faithful filter loses the heading in some runs from paper 2's 25 rad^2 initial heading
// variance; it must beat the faithful filter and keep its constraint gain.
TEST(Paper2Warehouse, HeadingBankBeatsFaithfulFilter) {
  const auto r = RunScenario("paper2_warehouse", {"ekf_wifi", "ekf_wifi_mh:unconstrained", "ekf_wifi_mh"}, 8);
  EXPECT_LT(Rmse(r, "ekf_wifi_mh"), Rmse(r, "ekf_wifi"));
  EXPECT_LT(Rmse(r, "ekf_wifi_mh"), Rmse(r, "ekf_wifi_mh:unconstrained"));
}

TEST(LabyrinthRfid, TagsBeatRealOdometry) {
  const auto r = RunScenario("labyrinth_rfid", {"odometry", "qekf", "cekf", "pf:1000"}, 4);
  for (const char* f : {"qekf", "cekf", "pf:1000"}) EXPECT_LT(Rmse(r, f), 0.5 * Rmse(r, "odometry")) << f;
}

}  // namespace
}  // namespace locd::sim

namespace locd::sim {
namespace {

// Issue 9 regressions on the robustness variants of reader 2 (10 runs, seeds 1-10; 100-run
// figures in docs/accuracy.md "Issue 9").
//
// With 20% missed reads, case 3 after one miss made the CEKF 3.1x worse (144 vs 46 mm over 100
// runs); miss_reads = 3 brings it to 58 mm. The QEKF ignores read cycles without tags.
TEST(Paper1Reader2Miss20, MissReadsKeepsTheCekfOnTheTags) {
  const auto r = RunScenario("paper1_reader2_miss20", {"qekf", "cekf", "cekf:miss_reads=3"}, 10);
  EXPECT_LT(Rmse(r, "cekf:miss_reads=3"), 0.5 * Rmse(r, "cekf"));
  EXPECT_LT(Rmse(r, "qekf"), 0.045);
}

// A pass of the once-per-pass chord filters ends only after the antenna has moved on since its
// tag stopped being read, so random missed reads inside a pass (20% here) no longer end it in
// the middle and start a new one mid-region: cekf_mh with the default miss_reads was 134 mm
// and 4.6% consistent on these runs (3 missed cycles in a row happen on most slow passes),
// now 33 mm and 89%, as without misses (32.8 mm).
TEST(Paper1Reader2Miss20, MissedReadsDoNotEndAPassOfTheChordFilters) {
  const auto missing = RunScenario("paper1_reader2_miss20", {"cekf_pass", "cekf_mh"}, 10);
  const auto clean = RunScenario("paper1_reader2", {"cekf_mh"}, 10);
  EXPECT_LT(Rmse(missing, "cekf_mh"), 1.1 * Rmse(clean, "cekf_mh"));
  EXPECT_LT(Rmse(missing, "cekf_pass"), 0.040);
  EXPECT_GT(missing.at("cekf_mh").nees_in_bound.mean, 0.85);
}

// With truth "planned" the odometry increments are noisy; cekf_ht's chord update used to be
// skipped on every pass there (cekf_ht identical to cekf). Over 100 runs: cekf 55.7 mm,
// cekf_ht 37.1, cekf_pass 33.9 (91.0% in the NEES bound).
TEST(Paper1Reader2Planned, ChordUpdatesImproveOnTheFaithfulCekf) {
  const auto r = RunScenario("paper1_reader2_planned", {"cekf", "cekf_ht", "cekf_pass"}, 10);
  EXPECT_LT(Rmse(r, "cekf_ht"), 0.85 * Rmse(r, "cekf"));
  EXPECT_LT(Rmse(r, "cekf_pass"), 0.85 * Rmse(r, "cekf"));
  EXPECT_GT(r.at("cekf_pass").nees_in_bound.mean, r.at("cekf_ht").nees_in_bound.mean);
}

}  // namespace
}  // namespace locd::sim
