// Shared helpers of the simulator tests: shipped scenarios by name, a log as its bytes.
#pragma once

#include <gtest/gtest.h>

#include <sstream>
#include <string>

#include "core/sim/event_log.h"
#include "core/sim/scenario.h"
#include "core/sim/simulation.h"

namespace locd::sim::testing {

inline std::string ScenarioPath(const std::string& name) {
  return std::string(LOCD_SOURCE_DIR) + "/tests/scenarios/" + name + ".json";
}

// The shipped scenario `name` (tests/scenarios/NAME.json); a test failure if it does not load.
inline Scenario Load(const std::string& name) {
  auto sc = LoadScenarioFile(ScenarioPath(name));
  EXPECT_TRUE(sc.ok()) << sc.status().ToString();
  return sc.ok() ? *sc : Scenario{};
}

// The event log of run `seed` as written by `locsim record`.
inline std::string Record(const Scenario& sc, uint64_t seed) {
  auto log = Simulate(sc, seed);
  EXPECT_TRUE(log.ok()) << log.status().ToString();
  std::ostringstream out;
  if (!log.ok()) return out.str();
  EventLogWriter w(&out);
  w.WriteHeader(log->header);
  for (const auto& r : log->records) w.Write(r);
  return out.str();
}

}  // namespace locd::sim::testing
