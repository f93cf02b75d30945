// One simulated, resolved run of a shipped scenario per filter kind, for the tests that run
// every filter kind (estimator_state_test, pose_fix_test): the RFID scenario, or the Wi-Fi one
// for a kind that needs access points, so a kind added to KnownFilterKinds() is covered without
// editing the tests.
#pragma once

#include <gtest/gtest.h>

#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/filters/factory.h"
#include "core/filters/filter_spec.h"
#include "core/sim/evaluator.h"
#include "core/sim/scenario.h"
#include "core/sim/simulation.h"

namespace locd::testing {

inline std::string ScenarioPath(const std::string& name) {
  return std::string(LOCD_SOURCE_DIR) + "/tests/scenarios/" + name + ".json";
}

// One simulated run of a scenario, resolved for its device.
struct ScenarioRun {
  std::string name;
  std::shared_ptr<const SiteMap> map;
  DeviceConfig device;
  std::optional<sim::InitialPose> initial_pose;
  std::vector<ResolvedEvent> events;
};

inline const ScenarioRun& LoadRun(const std::string& scenario) {
  static std::map<std::string, ScenarioRun> cache;
  auto it = cache.find(scenario);
  if (it != cache.end()) return it->second;
  ScenarioRun run;
  run.name = scenario;
  auto sc = sim::LoadScenarioFile(ScenarioPath(scenario));
  EXPECT_TRUE(sc.ok()) << sc.status().ToString();
  auto log = sim::Simulate(*sc, 3);
  EXPECT_TRUE(log.ok()) << log.status().ToString();
  auto map = SiteMap::Create(sc->map);
  EXPECT_TRUE(map.ok()) << map.status().ToString();
  run.map = *map;
  run.device = sc->device;
  run.initial_pose = sc->initial_pose;
  auto steps = sim::PrepareReplay(*log, **map, sc->device_id, scenario);
  EXPECT_TRUE(steps.ok()) << steps.status().ToString();
  for (const sim::ReplayStep& s : *steps)
    if (!s.is_truth) run.events.push_back(s.event);
  return cache.emplace(scenario, std::move(run)).first->second;
}

inline const ScenarioRun& RfidRun() { return LoadRun("paper1_reader2"); }
inline const ScenarioRun& WifiRun() { return LoadRun("paper2_warehouse"); }

// The scenario a kind runs on: the RFID one, or the Wi-Fi one for a kind that needs access
// points (so a kind added to KnownFilterKinds() is covered without editing this test).
inline const ScenarioRun& RunFor(const std::string& kind) {
  DeviceConfig cfg = RfidRun().device;
  EXPECT_TRUE(ParseFilterSpec(kind, &cfg.filter).ok());
  return MakeEstimator(cfg, RfidRun().map).ok() ? RfidRun() : WifiRun();
}

inline bool IsWifi(const std::string& kind) { return &RunFor(kind) == &WifiRun(); }

inline DeviceConfig ConfigFor(const std::string& kind, const ScenarioRun& run, int particles = 1000) {
  DeviceConfig cfg = run.device;
  EXPECT_TRUE(ParseFilterSpec(kind, &cfg.filter).ok()) << kind;
  cfg.filter.particles = particles;
  cfg.filter.seed = 11;
  return cfg;
}

inline std::unique_ptr<Estimator> Make(const DeviceConfig& cfg, const ScenarioRun& run) {
  auto e = MakeEstimator(cfg, run.map);
  EXPECT_TRUE(e.ok()) << e.status().ToString();
  return e.ok() ? std::move(e).value() : nullptr;
}

}  // namespace locd::testing
