// Static-device evaluation (`locsim static`, issue 9 §3 goal): a device that stands still for
// `duration_s` at a random point of the survey area, against WKNN fingerprinting on the same
// survey. Each case (run r, seed S + r) is what a user does on a site:
//   1. survey the site (SimulateSurvey: the run's spatial shadowing field, its own noise);
//   2. calibrate A_i, n, R_i from the survey (CalibrateRssi, shared n, per-AP R_i; paper 2) and
//      fit the shadowing correlation of its residuals (FitShadowing: fraction, L) into the
//      filters' DeviceConfig — the filters never see the simulator's parameters;
//   3. build the radio map of the survey (RadioMap) for WKNN;
//   4. put the device at a uniformly drawn point (stream "static_position", 1 m inside the
//      area), simulate duration_s of IMU and scans with the scenario's sensors, run every
//      filter from initialization by scans (no initial pose) and WKNN on the mean RSSI of all
//      scans of the period ("wknn") and on the last scan alone ("wknn_1scan");
//   5. score at the end: position error; for the filters whether the truth lies in the 95%
//      ellipse of the position covariance, eᵀ Σ_p⁻¹ e <= χ²₂(0.95) = 5.991.
// A filter that is not tracking at the end counts as an error (not contained, not scored).
//
// Thread safety: free functions.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/status.h"
#include "core/sim/scenario.h"

namespace locd::sim {

struct StaticEvalOptions {
  std::vector<std::string> specs;  // filter specs
  int runs = 100;
  uint64_t seed = 1;
  double duration_s = 60;
  int wknn_k = 4;
  int threads = 1;
};

struct StaticMethodSummary {
  std::string name;               // filter spec, "wknn" or "wknn_1scan"
  int cases = 0, scored = 0;      // scored: tracking at the end (WKNN: always)
  double mean_m = 0, median_m = 0, p90_m = 0, rms_m = 0;
  double contained = -1;          // fraction with the truth in the 95% ellipse (filters; -1 WKNN)
  double gated_per_case = 0;      // readings the filter's gate dropped, mean per case
};

struct StaticEvaluation {
  std::string scenario;
  int runs = 0;
  uint64_t seed = 0;
  double duration_s = 0;
  double ignored_per_case = 0;  // foreign-AP readings ignored (Resolve), mean per case
  double fit_fraction = 0, fit_corr_m = 0;  // mean of the shadowing fits
  std::vector<StaticMethodSummary> methods;
};

StatusOr<StaticEvaluation> EvaluateStatic(const Scenario& scenario, const StaticEvalOptions& opts);

nlohmann::ordered_json StaticEvaluationToJson(const StaticEvaluation& e);
std::string StaticEvaluationTable(const StaticEvaluation& e);

}  // namespace locd::sim
