#include "core/sim/static_eval.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "core/calib/fingerprint.h"
#include "core/calib/rssi_calibration.h"
#include "core/calib/shadowing_fit.h"
#include "core/filters/factory.h"
#include "core/models/radio_map_model.h"
#include "core/sim/evaluator.h"
#include "core/sim/metrics.h"
#include "core/sim/rng.h"
#include "core/sim/simulation.h"

namespace locd::sim {
namespace {

constexpr double kChi2_2_95 = 5.991;  // χ²₂(0.95)

struct CaseResult {
  std::vector<double> err;        // per method; NaN: not scored
  std::vector<int> contained;     // per filter
  std::vector<uint64_t> gated;    // per filter
  uint64_t ignored = 0;
  double fraction = 0, corr_m = 0;
};

// Mean RSSI per map AP over the scans of `steps` up to time t_end (NaN: never heard); and the
// last scan's values alone.
void ScanMeans(const std::vector<ReplayStep>& steps, size_t n_aps, double t_end, std::vector<double>* mean,
               std::vector<double>* last) {
  std::vector<double> sum(n_aps, 0.0);
  std::vector<int> cnt(n_aps, 0);
  last->assign(n_aps, RadioMap::kNotHeard);
  for (const ReplayStep& s : steps) {
    if (s.is_truth || s.t > t_end) continue;
    const auto* w = std::get_if<WifiScan>(&s.event.payload);
    if (w == nullptr || w->readings.empty()) continue;
    last->assign(n_aps, RadioMap::kNotHeard);
    for (const WifiReading& r : w->readings) {
      sum[r.ap] += r.rssi_dbm;
      ++cnt[r.ap];
      (*last)[r.ap] = r.rssi_dbm;
    }
  }
  mean->assign(n_aps, RadioMap::kNotHeard);
  for (size_t i = 0; i < n_aps; ++i)
    if (cnt[i] > 0) (*mean)[i] = sum[i] / cnt[i];
}

StatusOr<CaseResult> RunCase(const Scenario& sc, const StaticEvalOptions& o, uint64_t seed) {
  CaseResult res;
  // 1. Survey.
  LOCD_ASSIGN_OR_RETURN(std::vector<SurveyReading> survey, SimulateSurvey(sc, seed));
  // 2. Calibration of the filters' map and shadowing model from the survey.
  LOCD_ASSIGN_OR_RETURN(std::shared_ptr<const SiteMap> true_map, SiteMap::Create(sc.map));
  std::vector<RssiSample> samples;
  samples.reserve(survey.size());
  for (const SurveyReading& r : survey) samples.push_back({r.pos, r.ap_id, r.rssi_dbm});
  LOCD_ASSIGN_OR_RETURN(RssiCalibrationResult cal, CalibrateRssi(*true_map, samples, PathLossMode::kSharedN));
  SiteMapSpec spec = sc.map;
  LOCD_RETURN_IF_ERROR(ApplyCalibration(cal, /*use_pooled_r=*/false, &spec));
  std::shared_ptr<const SiteMap> map;
  LOCD_ASSIGN_OR_RETURN(map, SiteMap::Create(spec));
  LOCD_ASSIGN_OR_RETURN(ShadowingFit fit, FitShadowing(*map, samples));
  res.fraction = std::min(fit.fraction, 0.95);
  res.corr_m = fit.corr_m;
  DeviceConfig device = sc.device;
  device.filter.wifi_bias_fraction = res.fraction;
  device.filter.wifi_bias_corr_m = std::max(fit.corr_m, 0.1);
  // 3. Radio map (WKNN's fingerprints and the filters' fingerprint model).
  //    The filters' map carries the radio map, as a site map in the daemon does.
  LOCD_ASSIGN_OR_RETURN(RadioMap radio, RadioMap::FromSamples(*map, samples));
  spec.radio_map = radio.ToSpec(*map, sc.survey.pitch_m);
  LOCD_ASSIGN_OR_RETURN(map, SiteMap::Create(std::move(spec)));
  // 4. The static device.
  LOCD_ASSIGN_OR_RETURN(const auto area, SurveyArea(sc));
  SimRng pos_rng = SimRng::ForStream(seed, "static_position");
  const Vec2 truth(pos_rng.Uniform(area[0] + 1, area[2] - 1), pos_rng.Uniform(area[1] + 1, area[3] - 1));
  Scenario st = sc;
  st.initial_pose.reset();
  st.trajectory.start = truth;
  st.trajectory.waypoints = {truth + Vec2(1e-3, 0)};  // a trajectory needs a leg: 1 mm at the end
  st.trajectory.laps = 1;
  st.trajectory.start_dwell = o.duration_s;
  st.trajectory.corner_dwell = 0;
  st.trajectory.end_dwell = 0;
  LOCD_ASSIGN_OR_RETURN(EventLog log, Simulate(st, seed));
  LOCD_ASSIGN_OR_RETURN(std::vector<ReplayStep> steps, PrepareReplay(log, *map, st.device_id, st.name));
  for (const ReplayStep& s : steps)
    if (const auto* w = std::get_if<WifiScan>(&s.event.payload); w && !s.is_truth) res.ignored += w->ignored_readings;
  FilterSetup setup{map, device, std::nullopt, false};
  for (const std::string& spec_s : o.specs) {
    Estimate last;
    bool any = false;
    auto cb = [&](const ReplayStep& s, const Estimate& e) {
      if (s.t <= o.duration_s) {
        last = e;
        any = true;
      }
    };
    LOCD_ASSIGN_OR_RETURN(FilterRunResult fr, RunFilter(steps, setup, spec_s, seed, cb));
    res.gated.push_back(fr.gated_readings);
    if (!any || last.status != TrackStatus::kTracking) {
      res.err.push_back(std::numeric_limits<double>::quiet_NaN());
      res.contained.push_back(0);
      continue;
    }
    const Vec2 e(last.pose.x() - truth.x(), last.pose.y() - truth.y());
    res.err.push_back(e.norm());
    res.contained.push_back(Nees(last, Pose2{truth.x(), truth.y(), 0.0}, false) <= kChi2_2_95 ? 1 : 0);
  }
  // WKNN on the same scans.
  std::vector<double> mean, last1;
  ScanMeans(steps, map->access_points().size(), o.duration_s, &mean, &last1);
  for (const std::vector<double>* q : {&mean, &last1}) {
    auto p = radio.Wknn(*q, o.wknn_k);
    res.err.push_back(p.ok() ? (*p - truth).norm() : std::numeric_limits<double>::quiet_NaN());
  }
  return res;
}

}  // namespace

StatusOr<StaticEvaluation> EvaluateStatic(const Scenario& sc, const StaticEvalOptions& o) {
  if (o.runs < 1) return Status::InvalidArgument("runs must be >= 1");
  if (!(o.duration_s > 0)) return Status::InvalidArgument("duration must be > 0");
  if (!sc.wifi.enabled || !sc.imu.enabled)
    return Status::InvalidArgument("static evaluation needs sensors.wifi and sensors.imu");
  std::vector<CaseResult> cases(o.runs);
  LOCD_RETURN_IF_ERROR(ParallelRuns(o.runs, o.threads, [&](int r) -> Status {
    const uint64_t seed = o.seed + static_cast<uint64_t>(r);
    auto c = RunCase(sc, o, seed);
    if (!c.ok()) return c.status().WithPrefix("case " + std::to_string(r) + " (seed " + std::to_string(seed) + ")");
    cases[r] = std::move(c).value();
    return Status::Ok();
  }));
  StaticEvaluation ev;
  ev.scenario = sc.name;
  ev.runs = o.runs;
  ev.seed = o.seed;
  ev.duration_s = o.duration_s;
  std::vector<std::string> names = o.specs;
  names.push_back("wknn");
  names.push_back("wknn_1scan");
  for (const CaseResult& c : cases) {
    ev.ignored_per_case += static_cast<double>(c.ignored) / o.runs;
    ev.fit_fraction += c.fraction / o.runs;
    ev.fit_corr_m += c.corr_m / o.runs;
  }
  for (size_t m = 0; m < names.size(); ++m) {
    StaticMethodSummary s;
    s.name = names[m];
    s.cases = o.runs;
    std::vector<double> errs;
    int contained = 0;
    double gated = 0;
    for (const CaseResult& c : cases) {
      if (std::isfinite(c.err[m])) errs.push_back(c.err[m]);
      if (m < o.specs.size()) {
        contained += c.contained[m];
        gated += static_cast<double>(c.gated[m]);
      }
    }
    s.scored = static_cast<int>(errs.size());
    double sum = 0, sum2 = 0;
    for (double e : errs) {
      sum += e;
      sum2 += e * e;
    }
    s.mean_m = errs.empty() ? std::numeric_limits<double>::quiet_NaN() : sum / errs.size();
    s.rms_m = errs.empty() ? std::numeric_limits<double>::quiet_NaN() : std::sqrt(sum2 / errs.size());
    s.median_m = errs.empty() ? std::numeric_limits<double>::quiet_NaN() : Quantile(errs, 0.5);
    s.p90_m = errs.empty() ? std::numeric_limits<double>::quiet_NaN() : Quantile(errs, 0.9);
    if (m < o.specs.size()) {
      s.contained = static_cast<double>(contained) / o.runs;
      s.gated_per_case = gated / o.runs;
    }
    ev.methods.push_back(s);
  }
  return ev;
}

nlohmann::ordered_json StaticEvaluationToJson(const StaticEvaluation& e) {
  auto num = [](double v) -> nlohmann::ordered_json {
    if (!std::isfinite(v)) return nullptr;
    return v;
  };
  nlohmann::ordered_json j;
  j["scenario"] = e.scenario;
  j["runs"] = e.runs;
  j["seed"] = e.seed;
  j["duration_s"] = e.duration_s;
  j["ignored_readings_per_case"] = e.ignored_per_case;
  j["shadowing_fit"] = {{"fraction", e.fit_fraction}, {"corr_m", e.fit_corr_m}};
  nlohmann::ordered_json ms = nlohmann::ordered_json::array();
  for (const StaticMethodSummary& s : e.methods) {
    nlohmann::ordered_json m;
    m["method"] = s.name;
    m["cases"] = s.cases;
    m["scored"] = s.scored;
    m["mean_m"] = num(s.mean_m);
    m["median_m"] = num(s.median_m);
    m["p90_m"] = num(s.p90_m);
    m["rms_m"] = num(s.rms_m);
    m["in_95_ellipse"] = s.contained < 0 ? nlohmann::ordered_json(nullptr) : nlohmann::ordered_json(s.contained);
    m["gated_readings_per_case"] = s.gated_per_case;
    ms.push_back(std::move(m));
  }
  j["methods"] = std::move(ms);
  return j;
}

std::string StaticEvaluationTable(const StaticEvaluation& e) {
  std::string out;
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "scenario %s, static device, %d case(s), seeds %llu..%llu, error after %.0f s\n"
                "survey shadowing fit (mean): correlated fraction %.2f, L %.1f m; foreign readings ignored per case %.1f\n",
                e.scenario.c_str(), e.runs, static_cast<unsigned long long>(e.seed),
                static_cast<unsigned long long>(e.seed + e.runs - 1), e.duration_s, e.fit_fraction, e.fit_corr_m,
                e.ignored_per_case);
  out += buf;
  std::snprintf(buf, sizeof buf, "%-36s %7s %8s %9s %7s %7s %9s %8s\n", "method", "scored", "mean_m", "median_m",
                "p90_m", "rms_m", "in95ell", "gated");
  out += buf;
  for (const StaticMethodSummary& s : e.methods) {
    char cont[16] = "-";
    if (s.contained >= 0) std::snprintf(cont, sizeof cont, "%.1f%%", 100 * s.contained);
    std::snprintf(buf, sizeof buf, "%-36s %3d/%-3d %8.2f %9.2f %7.2f %7.2f %9s %8.1f\n", s.name.c_str(), s.scored,
                  s.cases, s.mean_m, s.median_m, s.p90_m, s.rms_m, cont, s.gated_per_case);
    out += buf;
  }
  out += "in95ell: cases whose truth lies in the filter's 95% position ellipse (chi2_2(0.95) = 5.991); a filter\n"
         "  not tracking at the end counts as outside. wknn: WKNN (k nearest survey points) on the mean RSSI of\n"
         "  all scans of the period; wknn_1scan: on the last scan.\n";
  return out;
}

}  // namespace locd::sim
