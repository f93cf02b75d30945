// Simulate: one run of a scenario — ground truth, sensor events and truth lines — as an event
// log in time order. Deterministic: the same scenario and seed give the same log, byte for
// byte. Each simulator draws from its own random stream (SimRng::ForStream(seed, name)).
//
// Order of records at equal times: motion event (odometry/imu), then scans (rfid, wifi), then
// the truth line. Truth lines are written at every motion sample (or every
// scoring.truth_period_s), after the events of that time; they are the scored steps.
//
// Thread safety: free function; safe to call concurrently.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/common/status.h"
#include "core/sim/event_log.h"
#include "core/sim/scenario.h"

namespace locd::sim {

StatusOr<EventLog> Simulate(const Scenario& scenario, uint64_t seed);

// One reading of a survey: where, which AP, what RSSI.
struct SurveyReading {
  Vec2 pos;
  std::string ap_id;
  double rssi_dbm = 0;
};

// The survey area of `scenario` (SurveySpec::area or the bounding box of its APs):
// xmin, ymin, xmax, ymax. INVALID_ARGUMENT for a degenerate box.
StatusOr<std::array<double, 4>> SurveyArea(const Scenario& scenario);

// The survey of run `seed` (SurveySpec; WifiSimulator::ForSurvey: the same spatial field as
// Simulate(scenario, seed)), readings in scan order; readings closer to their AP than
// RssiModel::kMinDistance are left out. RESOURCE_EXHAUSTED above 1e6 scans.
StatusOr<std::vector<SurveyReading>> SimulateSurvey(const Scenario& scenario, uint64_t seed);

}  // namespace locd::sim
