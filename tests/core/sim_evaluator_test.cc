// Evaluator, metrics and filter-spec parsing; `locsim run` and `locsim replay` agree.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>

#include "core/filters/factory.h"
#include "core/models/detection_region.h"
#include "core/sim/rfid_simulator.h"
#include "core/sim/rng.h"
#include "core/sim/evaluator.h"
#include "core/sim/event_log.h"
#include "core/sim/metrics.h"
#include "core/sim/scenario.h"
#include "core/sim/simulation.h"

namespace locd::sim {
namespace {

std::string ScenarioPath(const std::string& name) {
  return std::string(LOCD_SOURCE_DIR) + "/tests/scenarios/" + name + ".json";
}

TEST(Metrics, QuantileAndSpread) {
  EXPECT_EQ(Quantile({}, 0.5), 0.0);
  EXPECT_DOUBLE_EQ(Quantile({3, 1, 2}, 0.5), 2.0);
  EXPECT_DOUBLE_EQ(Quantile({1, 2, 3, 4}, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(Quantile({0, 10}, 0.95), 9.5);
  const Spread s = Summarize({1, 2, 3, 4});
  EXPECT_DOUBLE_EQ(s.mean, 2.5);
  EXPECT_DOUBLE_EQ(s.std, std::sqrt(5.0 / 3.0));
  EXPECT_EQ(s.min, 1);
  EXPECT_EQ(s.max, 4);
}

TEST(Metrics, NeesWrapsTheHeadingAndUsesTheCovariance) {
  Estimate e;
  e.pose = Vec3(1.1, 2.0, std::numbers::pi - 0.05);
  e.cov = Vec3(0.01, 0.04, 0.01).asDiagonal();
  const Pose2 truth{1.0, 2.2, -std::numbers::pi + 0.05};
  // e = (0.1, -0.2, -0.1): 1 + 1 + 1.
  EXPECT_NEAR(Nees(e, truth, true), 3.0, 1e-9);
  EXPECT_NEAR(Nees(e, truth, false), 2.0, 1e-9);
  e.cov(2, 2) = 0;
  EXPECT_TRUE(std::isinf(Nees(e, truth, true)));
  Scorer sc(true);
  e.cov(2, 2) = 0.01;
  sc.Add(e, truth);
  e.pose = Vec3(1.0, 2.2, truth.theta);
  sc.Add(e, truth);
  const RunMetrics m = sc.Finish();
  EXPECT_EQ(m.steps, 2u);
  EXPECT_NEAR(m.position_rmse, std::sqrt(0.05 / 2), 1e-12);
  EXPECT_NEAR(m.heading_rmse, std::sqrt(0.01 / 2), 1e-12);
  EXPECT_NEAR(m.mean_nees, 1.5, 1e-9);
  EXPECT_DOUBLE_EQ(m.nees_in_bound, 1.0);
}

TEST(FilterSpec, Parse) {
  FilterConfig c;
  c.seed = 9;
  ASSERT_TRUE(ParseFilterSpec("pf:250", &c).ok());
  EXPECT_EQ(c.kind, "pf");
  EXPECT_EQ(c.particles, 250);
  EXPECT_EQ(c.seed, 9u);
  ASSERT_TRUE(ParseFilterSpec("ekf_wifi:unconstrained", &c).ok());
  EXPECT_EQ(c.kind, "ekf_wifi");
  EXPECT_FALSE(c.speed_constraint);
  ASSERT_TRUE(ParseFilterSpec("ekf_wifi", &c).ok());
  EXPECT_EQ(c.kind, "ekf_wifi");
  EXPECT_FALSE(ParseFilterSpec("pf:0", &c).ok());
  EXPECT_FALSE(ParseFilterSpec("pf:12x", &c).ok());
  EXPECT_FALSE(ParseFilterSpec("cekf:3", &c).ok());
  const Status st = ParseFilterSpec("kalman", &c);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("unknown kind 'kalman'"), std::string::npos);
  for (const std::string& k : KnownFilterKinds()) {
    FilterConfig d;
    EXPECT_TRUE(ParseFilterSpec(k, &d).ok()) << k;
  }
}

TEST(Factory, MapMustFitTheFilter) {
  auto empty = SiteMap::Create({});
  ASSERT_TRUE(empty.ok());
  DeviceConfig cfg;
  for (const char* k : {"odometry", "cekf", "qekf", "pf", "ekf_wifi"}) {
    cfg.filter.kind = k;
    EXPECT_EQ(MakeEstimator(cfg, *empty).status().code(), StatusCode::kFailedPrecondition) << k;
  }
  cfg.filter.kind = "nope";
  EXPECT_EQ(MakeEstimator(cfg, *empty).status().code(), StatusCode::kInvalidArgument);
}

// A recorded log, read back and replayed, gives exactly the run's figures (same events, same
// doubles, same PF seed).
TEST(Evaluator, ReplayOfARecordedLogMatchesRun) {
  auto sc = LoadScenarioFile(ScenarioPath("labyrinth_rfid"));
  ASSERT_TRUE(sc.ok()) << sc.status().ToString();
  const std::vector<std::string> specs = {"odometry", "cekf", "qekf", "pf:100"};
  auto ev = Evaluate(*sc, specs, 2, 5, 2);
  ASSERT_TRUE(ev.ok()) << ev.status().ToString();
  auto log = Simulate(*sc, 6);  // run 1 of seed 5
  ASSERT_TRUE(log.ok());
  const std::string path = std::string(LOCD_BINARY_DIR) + "/sim_evaluator_test.jsonl";
  ASSERT_TRUE(WriteEventLogFile(path, *log).ok());
  auto back = ReadEventLogFile(path);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  auto map = SiteMap::Create(sc->map);
  ASSERT_TRUE(map.ok());
  auto steps = PrepareReplay(*back, **map, sc->device_id, path);
  ASSERT_TRUE(steps.ok()) << steps.status().ToString();
  FilterSetup setup{*map, sc->device, sc->initial_pose, sc->scoring.heading};
  for (size_t f = 0; f < specs.size(); ++f) {
    auto r = RunFilter(*steps, setup, specs[f], back->header.seed);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    const FilterRunResult& a = ev->per_run[1][f];
    EXPECT_EQ(r->initialized, a.initialized) << specs[f];
    EXPECT_EQ(r->init_time, a.init_time) << specs[f];
    EXPECT_EQ(r->metrics.steps, a.metrics.steps) << specs[f];
    EXPECT_EQ(r->metrics.position_rmse, a.metrics.position_rmse) << specs[f];
    EXPECT_EQ(r->metrics.mean_nees, a.metrics.mean_nees) << specs[f];
  }
}

TEST(Evaluator, ResultsDoNotDependOnThreads) {
  auto sc = LoadScenarioFile(ScenarioPath("labyrinth_rfid"));
  ASSERT_TRUE(sc.ok());
  auto a = Evaluate(*sc, {"cekf", "pf:100"}, 3, 1, 1);
  auto b = Evaluate(*sc, {"cekf", "pf:100"}, 3, 1, 2);
  ASSERT_TRUE(a.ok() && b.ok());
  for (int r = 0; r < 3; ++r)
    for (int f = 0; f < 2; ++f)
      EXPECT_EQ(a->per_run[r][f].metrics.position_rmse, b->per_run[r][f].metrics.position_rmse);
}

TEST(Evaluator, BadInputIsReportedWithTheLine) {
  auto sc = LoadScenarioFile(ScenarioPath("labyrinth_rfid"));
  ASSERT_TRUE(sc.ok());
  auto map = SiteMap::Create(sc->map);
  ASSERT_TRUE(map.ok());
  EventLog log;
  LogRecord r;
  r.device = sc->device_id;
  r.seq = 1;
  r.line = 17;
  r.t = r.event.t = 1.0;
  r.event.payload = RfidScanEvent{{"T99-99"}};
  log.records.push_back(r);
  auto steps = PrepareReplay(log, **map, sc->device_id, "log.jsonl");
  ASSERT_FALSE(steps.ok());
  EXPECT_EQ(steps.status().message(), "log.jsonl:17: rfid.tag_ids[0]: unknown RFID tag id 'T99-99'");
  EXPECT_FALSE(Evaluate(*sc, {"bogus"}, 1, 1, 1).ok());
}

// The simulated reader and the filters' measurement model agree on what "inside the detection
// area" means (the simulator cannot link the RFID filters' library, so it has its own 3-line
// test; this keeps the two the same).
TEST(RfidSimulator, DetectionAreaAgreesWithTheFiltersModel) {
  SimRng rng(3);
  for (int shape = 0; shape < 2; ++shape) {
    RfidReaderConfig cfg;
    cfg.shape = shape == 0 ? DetectionShape::kCircle : DetectionShape::kRectangle;
    cfg.radius = 0.1;
    cfg.width = 0.12;
    cfg.height = 0.05;
    cfg.antenna = {0.15, -0.05, 0.4};
    auto region = DetectionRegion::Create(cfg);
    ASSERT_TRUE(region.ok()) << region.status().ToString();
    int inside = 0;
    for (int i = 0; i < 100000; ++i) {
      const Pose2 pose{rng.Uniform(-1, 1), rng.Uniform(-1, 1), rng.Uniform(-4, 4)};
      const Vec2 t(rng.Uniform(-1.3, 1.3), rng.Uniform(-1.3, 1.3));
      const bool a = RfidSimulator::InDetectionArea(cfg, pose, t);
      const Vec2 z = region->h(pose.vec(), t);
      if (std::fabs(region->g(z)) < 1e-12) continue;  // on the border: either answer is right
      ASSERT_EQ(a, region->Contains(z)) << i;
      inside += a;
    }
    EXPECT_GT(inside, 30);
  }
}

}  // namespace
}  // namespace locd::sim

namespace locd::sim {
namespace {

// Regression: `locsim replay --json` printed an RMSE of 0.0 (a perfect score) for a filter that
// never initialized; the figures of such a filter are null.
TEST(EvaluationJson, RunThatNeverInitializedHasNullFigures) {
  Evaluation ev;
  ev.scenario = "s";
  ev.runs = 1;
  ev.score_heading = true;
  ev.specs = {"cekf", "qekf"};
  FilterRunResult never;  // initialized = false
  FilterRunResult ok;
  ok.initialized = true;
  ok.metrics.steps = 3;
  ok.metrics.position_rmse = 0.02;
  ev.per_run = {{never, ok}};
  ev.summary = Summarize(ev.specs, ev.per_run);
  const nlohmann::ordered_json j = EvaluationToJson(ev);
  const auto& f = j["filters"]["cekf"];
  EXPECT_EQ(f["initialized_runs"], 0);
  EXPECT_TRUE(f["position_rmse_m"].is_null()) << f.dump();
  EXPECT_TRUE(f["heading_rmse_rad"].is_null());
  EXPECT_TRUE(f["nees_in_bound"].is_null());
  EXPECT_FALSE(f["step_us"].is_null());  // measured whether or not the filter initialized
  EXPECT_DOUBLE_EQ(j["filters"]["qekf"]["position_rmse_m"]["mean"].get<double>(), 0.02);
  EXPECT_NE(EvaluationTable(ev).find("no run initialized"), std::string::npos);
}

}  // namespace
}  // namespace locd::sim
