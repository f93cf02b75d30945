// Evaluator: runs filters over event logs and scores them against the logs' ground truth
// (`locsim run` and `locsim replay`). Each run's events are simulated once, resolved once,
// and fed to every filter; runs may be spread over threads, and the results do not depend on
// the thread count (only the measured update costs do).
//
// Scored steps: every truth line from the first one at which the filter reports `tracking`
// (status after all events up to and including that time) to the end of the log, whatever
// the status later (a filter that diverges keeps being scored). The time from the first event
// to that first scored step is the initialization time.
//
// Update cost: wall time of Estimator::Apply per event (steady_clock, minus the clock's own
// cost measured at start-up), averaged separately over motion events (odometry, imu) and
// measurement events (rfid, wifi scans, including empty ones); the cost of "one motion +
// measurement update" is the sum of the two means.
//
// Thread safety: free functions; each call owns its data.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/status.h"
#include "core/events/events.h"
#include "core/filters/device_config.h"
#include "core/map/site_map.h"
#include "core/sim/event_log.h"
#include "core/sim/metrics.h"
#include "core/sim/scenario.h"

namespace locd::sim {

struct ReplayStep {
  bool is_truth = false;
  double t = 0;
  uint64_t seq = 0;      // events
  ResolvedEvent event;   // events
  Pose2 truth;           // truth lines
};

// Resolves the records of `device` against `map` (Resolve(): unknown ids and bad values are
// rejected here, never passed to a filter). Errors name the log line: "<name>:17: ...".
StatusOr<std::vector<ReplayStep>> PrepareReplay(const EventLog& log, const SiteMap& map,
                                                const std::string& device, const std::string& name);

struct FilterRunResult {
  std::string spec;
  bool initialized = false;
  double init_time = 0;  // s
  RunMetrics metrics;
  size_t motion_events = 0, measurement_events = 0;
  double motion_us = 0, measurement_us = 0;  // mean per event
  size_t apply_errors = 0;
  std::string first_error;
  size_t not_tracking_steps = 0;  // scored steps whose status was not `tracking`
  // Longest stretch (s) of scored steps with a position error above kSilentError while the
  // filter reported `tracking`: a silent divergence (issue 9: 39 s more than 0.5 m off).
  double longest_silent_error_s = 0;
  uint64_t gated_readings = 0;   // Estimator::gated_readings() at the end of the run
  uint64_t ignored_readings = 0;  // Wi-Fi readings of APs not in the map (WifiScan::ignored_readings)
};

// Position error above which a step that reports `tracking` counts as silently diverged (RFID
// scale; the Wi-Fi filters' errors are metres by design, their figure is not meaningful).
inline constexpr double kSilentError = 0.5;  // m

// Called after every event with the step and the estimate after it (locsim replay --poses).
using PoseCallback = std::function<void(const ReplayStep&, const Estimate&)>;

struct FilterSetup {
  std::shared_ptr<const SiteMap> map;
  DeviceConfig device;                      // filter part overwritten from the spec
  std::optional<InitialPose> initial_pose;  // SetPose at t = 0 before the first event
  bool score_heading = true;
};

// Runs the filter `spec` ("cekf", "pf:1000", ...) with PF seed `filter_seed`.
StatusOr<FilterRunResult> RunFilter(const std::vector<ReplayStep>& steps, const FilterSetup& setup,
                                    const std::string& spec, uint64_t filter_seed,
                                    const PoseCallback& poses = nullptr);

struct FilterSummary {
  std::string spec;
  int runs = 0;
  int initialized_runs = 0;
  Spread init_time, steps, position_rmse, position_median, position_p95, heading_rmse, mean_nees,
      nees_in_bound, motion_us, measurement_us, step_us;
  Spread diverged_fraction;       // of scored steps reporting `diverged` (or initializing again)
  Spread longest_silent_error_s;  // FilterRunResult::longest_silent_error_s
  size_t apply_errors = 0;
  std::string first_error;
  uint64_t gated_readings = 0, ignored_readings = 0;  // sums over the runs
};

struct Evaluation {
  std::string scenario;
  int runs = 0;
  uint64_t seed = 0;
  bool score_heading = true;
  std::vector<std::string> specs;
  std::vector<std::vector<FilterRunResult>> per_run;  // [run][filter]
  std::vector<FilterSummary> summary;                 // [filter]
};

// Summarizes per-run results (one vector per run, filters in the same order).
std::vector<FilterSummary> Summarize(const std::vector<std::string>& specs,
                                     const std::vector<std::vector<FilterRunResult>>& per_run);

// `runs` runs of the scenario; run r simulates with seed + r (= `locsim record --seed
// seed+r`) and seeds the particle filters with the same number.
StatusOr<Evaluation> Evaluate(const Scenario& scenario, const std::vector<std::string>& specs, int runs,
                              uint64_t seed, int threads);

// Calls run(0) .. run(runs - 1) on up to `threads` threads; returns the first error (a
// worker stops at its first error, the others finish their runs).
Status ParallelRuns(int runs, int threads, const std::function<Status(int)>& run);

nlohmann::ordered_json EvaluationToJson(const Evaluation& e);
// The human table (errors in mm, heading in degrees, costs in us).
std::string EvaluationTable(const Evaluation& e);

}  // namespace locd::sim
