#include "core/sim/evaluator.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <numbers>
#include <thread>

#include "core/filters/factory.h"
#include "core/sim/simulation.h"

namespace locd::sim {
namespace {

using Clock = std::chrono::steady_clock;

// Cost of one Clock::now() pair, ns (minimum over many trials).
double ClockOverheadNs() {
  static const double overhead = [] {
    double best = 1e9;
    for (int trial = 0; trial < 20; ++trial) {
      const auto a = Clock::now();
      Clock::time_point b;
      for (int i = 0; i < 100; ++i) b = Clock::now();
      best = std::min(best, std::chrono::duration<double, std::nano>(b - a).count() / 100.0);
    }
    return best;
  }();
  return overhead;
}

bool IsMotion(const ResolvedEvent& e) { return locd::IsMotion(e.payload); }

}  // namespace

StatusOr<std::vector<ReplayStep>> PrepareReplay(const EventLog& log, const SiteMap& map,
                                                const std::string& device, const std::string& name) {
  std::vector<ReplayStep> steps;
  steps.reserve(log.records.size());
  for (const LogRecord& r : log.records) {
    if (r.device != device) continue;
    ReplayStep s;
    s.t = r.t;
    if (r.kind == LogRecord::Kind::kTruth) {
      s.is_truth = true;
      s.truth = r.truth;
    } else {
      auto ev = Resolve(r.event, map);
      if (!ev.ok()) {
        const std::string where = r.line > 0 ? name + ":" + std::to_string(r.line) : name + ": seq " + std::to_string(r.seq);
        return ev.status().WithPrefix(where);
      }
      s.seq = r.seq;
      s.event = std::move(ev).value();
    }
    steps.push_back(std::move(s));
  }
  return steps;
}

StatusOr<FilterRunResult> RunFilter(const std::vector<ReplayStep>& steps, const FilterSetup& setup,
                                    const std::string& spec, uint64_t filter_seed, const PoseCallback& poses) {
  DeviceConfig cfg = setup.device;
  cfg.filter.seed = filter_seed;
  LOCD_RETURN_IF_ERROR(ParseFilterSpec(spec, &cfg.filter));
  auto est_or = MakeEstimator(cfg, setup.map);
  if (!est_or.ok()) return est_or.status().WithPrefix("filter '" + spec + "'");
  std::unique_ptr<Estimator> est = std::move(est_or).value();
  if (setup.initial_pose)
    LOCD_RETURN_IF_ERROR(est->SetPose(0.0, setup.initial_pose->pose, setup.initial_pose->cov)
                             .WithPrefix("filter '" + spec + "': initial_pose"));
  FilterRunResult res;
  res.spec = spec;
  Scorer scorer(setup.score_heading);
  double motion_ns = 0, meas_ns = 0;
  double first_t = -1;
  double silent_since = -1;  // start of the current stretch > kSilentError while tracking
  for (const ReplayStep& s : steps) {
    if (s.is_truth) {
      const Estimate e = est->estimate();
      if (!res.initialized && e.status == TrackStatus::kTracking) {
        res.initialized = true;
        res.init_time = s.t - std::max(first_t, 0.0);
      }
      if (res.initialized) {
        scorer.Add(e, s.truth);
        if (e.status != TrackStatus::kTracking) ++res.not_tracking_steps;
        const double err = std::hypot(e.pose.x() - s.truth.x, e.pose.y() - s.truth.y);
        if (e.status == TrackStatus::kTracking && err > kSilentError) {
          if (silent_since < 0) silent_since = s.t;
          res.longest_silent_error_s = std::max(res.longest_silent_error_s, s.t - silent_since);
        } else {
          silent_since = -1;
        }
      }
      continue;
    }
    if (first_t < 0) first_t = s.t;
    const auto a = Clock::now();
    const Status st = est->Apply(s.event);
    const auto b = Clock::now();
    const double ns = std::chrono::duration<double, std::nano>(b - a).count();
    if (IsMotion(s.event)) {
      motion_ns += ns;
      ++res.motion_events;
    } else {
      meas_ns += ns;
      ++res.measurement_events;
    }
    if (!st.ok()) {
      if (res.apply_errors++ == 0) res.first_error = "seq " + std::to_string(s.seq) + ": " + st.ToString();
    }
    if (poses) poses(s, est->estimate());
  }
  const double oh = ClockOverheadNs();
  if (res.motion_events)
    res.motion_us = std::max(0.0, motion_ns / static_cast<double>(res.motion_events) - oh) * 1e-3;
  if (res.measurement_events)
    res.measurement_us = std::max(0.0, meas_ns / static_cast<double>(res.measurement_events) - oh) * 1e-3;
  res.metrics = scorer.Finish();
  res.gated_readings = est->gated_readings();
  for (const ReplayStep& s : steps)
    if (const auto* w = std::get_if<WifiScan>(&s.event.payload); w && !s.is_truth) res.ignored_readings += w->ignored_readings;
  return res;
}

std::vector<FilterSummary> Summarize(const std::vector<std::string>& specs,
                                     const std::vector<std::vector<FilterRunResult>>& per_run) {
  std::vector<FilterSummary> out;
  for (size_t f = 0; f < specs.size(); ++f) {
    FilterSummary s;
    s.spec = specs[f];
    std::vector<double> init, steps, rmse, med, p95, head, nees, inb, mot, meas, step, div, silent;
    for (const auto& run : per_run) {
      const FilterRunResult& r = run[f];
      ++s.runs;
      s.apply_errors += r.apply_errors;
      s.gated_readings += r.gated_readings;
      s.ignored_readings += r.ignored_readings;
      if (s.first_error.empty()) s.first_error = r.first_error;
      mot.push_back(r.motion_us);
      meas.push_back(r.measurement_us);
      step.push_back(r.motion_us + r.measurement_us);
      if (!r.initialized || r.metrics.steps == 0) continue;
      ++s.initialized_runs;
      init.push_back(r.init_time);
      steps.push_back(static_cast<double>(r.metrics.steps));
      rmse.push_back(r.metrics.position_rmse);
      med.push_back(r.metrics.position_median);
      p95.push_back(r.metrics.position_p95);
      head.push_back(r.metrics.heading_rmse);
      nees.push_back(r.metrics.mean_nees);
      inb.push_back(r.metrics.nees_in_bound);
      div.push_back(static_cast<double>(r.not_tracking_steps) / static_cast<double>(r.metrics.steps));
      silent.push_back(r.longest_silent_error_s);
    }
    s.init_time = sim::Summarize(init);
    s.steps = sim::Summarize(steps);
    s.position_rmse = sim::Summarize(rmse);
    s.position_median = sim::Summarize(med);
    s.position_p95 = sim::Summarize(p95);
    s.heading_rmse = sim::Summarize(head);
    s.mean_nees = sim::Summarize(nees);
    s.nees_in_bound = sim::Summarize(inb);
    s.motion_us = sim::Summarize(mot);
    s.measurement_us = sim::Summarize(meas);
    s.step_us = sim::Summarize(step);
    s.diverged_fraction = sim::Summarize(div);
    s.longest_silent_error_s = sim::Summarize(silent);
    out.push_back(std::move(s));
  }
  return out;
}

Status ParallelRuns(int runs, int threads, const std::function<Status(int)>& run) {
  std::atomic<int> next{0};
  std::mutex mu;
  Status first_error;  // protected by mu
  auto worker = [&] {
    while (true) {
      const int r = next.fetch_add(1);
      if (r >= runs) return;
      const Status st = run(r);
      if (!st.ok()) {
        std::lock_guard<std::mutex> l(mu);
        if (first_error.ok()) first_error = st;
        return;
      }
    }
  };
  const int n = std::clamp(threads, 1, std::max(runs, 1));
  std::vector<std::thread> pool;
  for (int i = 1; i < n; ++i) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  return first_error;
}

StatusOr<Evaluation> Evaluate(const Scenario& sc, const std::vector<std::string>& specs, int runs,
                              uint64_t seed, int threads) {
  if (runs < 1) return Status::InvalidArgument("runs must be >= 1");
  if (specs.empty()) return Status::InvalidArgument("no filters given");
  auto map_or = SiteMap::Create(sc.map);
  if (!map_or.ok()) return map_or.status().WithPrefix("map");
  FilterSetup setup{*map_or, sc.device, sc.initial_pose, sc.scoring.heading};
  // Fail early on a bad filter list.
  for (const std::string& spec : specs) {
    DeviceConfig cfg = sc.device;
    LOCD_RETURN_IF_ERROR(ParseFilterSpec(spec, &cfg.filter));
    auto e = MakeEstimator(cfg, setup.map);
    if (!e.ok()) return e.status().WithPrefix("filter '" + spec + "'");
  }
  Evaluation ev;
  ev.scenario = sc.name;
  ev.runs = runs;
  ev.seed = seed;
  ev.score_heading = sc.scoring.heading;
  ev.specs = specs;
  ev.per_run.resize(runs);
  LOCD_RETURN_IF_ERROR(ParallelRuns(runs, threads, [&](int r) -> Status {
    const uint64_t run_seed = seed + static_cast<uint64_t>(r);
    const std::string what = "run " + std::to_string(r) + " (seed " + std::to_string(run_seed) + ")";
    auto log = Simulate(sc, run_seed);
    if (!log.ok()) return log.status().WithPrefix(what);
    auto steps = PrepareReplay(*log, *setup.map, sc.device_id, sc.name);
    if (!steps.ok()) return steps.status().WithPrefix(what);
    std::vector<FilterRunResult> results;
    for (const std::string& spec : specs) {
      auto res = RunFilter(*steps, setup, spec, run_seed);
      if (!res.ok()) return res.status().WithPrefix(what);
      results.push_back(std::move(res).value());
    }
    ev.per_run[r] = std::move(results);
    return Status::Ok();
  }));
  ev.summary = Summarize(specs, ev.per_run);
  return ev;
}

namespace {

// null for a spread over no values (e.g. the RMSE of a filter that never initialized): 0.0
// would read as a perfect score.
nlohmann::ordered_json SpreadJson(const Spread& s) {
  if (s.n == 0) return nullptr;
  nlohmann::ordered_json j;
  j["mean"] = s.mean;
  j["std"] = s.std;
  j["min"] = s.min;
  j["max"] = s.max;
  return j;
}

}  // namespace

nlohmann::ordered_json EvaluationToJson(const Evaluation& e) {
  nlohmann::ordered_json j;
  j["scenario"] = e.scenario;
  j["runs"] = e.runs;
  j["seed"] = e.seed;
  j["nees_dof"] = e.score_heading ? 3 : 2;
  j["nees_bound"] = e.score_heading ? kChi2_3_95 : kChi2_2_95;
  nlohmann::ordered_json filters = nlohmann::ordered_json::object();
  for (const FilterSummary& s : e.summary) {
    nlohmann::ordered_json f;
    f["runs"] = s.runs;
    f["initialized_runs"] = s.initialized_runs;
    f["init_time_s"] = SpreadJson(s.init_time);
    f["scored_steps"] = SpreadJson(s.steps);
    f["position_rmse_m"] = SpreadJson(s.position_rmse);
    f["position_median_m"] = SpreadJson(s.position_median);
    f["position_p95_m"] = SpreadJson(s.position_p95);
    if (e.score_heading) f["heading_rmse_rad"] = SpreadJson(s.heading_rmse);  // null if no run initialized
    else f["heading_rmse_rad"] = nullptr;
    f["mean_nees"] = SpreadJson(s.mean_nees);
    f["nees_in_bound"] = SpreadJson(s.nees_in_bound);
    f["motion_update_us"] = SpreadJson(s.motion_us);
    f["measurement_update_us"] = SpreadJson(s.measurement_us);
    f["step_us"] = SpreadJson(s.step_us);
    f["diverged_steps_fraction"] = SpreadJson(s.diverged_fraction);
    f["longest_silent_error_s"] = SpreadJson(s.longest_silent_error_s);  // error > 0.5 m while `tracking`
    f["apply_errors"] = s.apply_errors;
    f["gated_readings"] = s.gated_readings;
    f["ignored_readings"] = s.ignored_readings;
    if (!s.first_error.empty()) f["first_error"] = s.first_error;
    filters[s.spec] = std::move(f);
  }
  j["filters"] = std::move(filters);
  return j;
}

std::string EvaluationTable(const Evaluation& e) {
  std::string out;
  char buf[512];
  std::snprintf(buf, sizeof buf, "scenario %s, %d run(s), seeds %llu..%llu (mean +- std [min, max] across runs)\n",
                e.scenario.c_str(), e.runs, static_cast<unsigned long long>(e.seed),
                static_cast<unsigned long long>(e.seed + e.runs - 1));
  out += buf;
  std::snprintf(buf, sizeof buf, "%-24s %7s %7s  %-30s %9s %8s %9s %9s %7s %9s %6s %9s\n", "filter", "init", "init_s",
                "position RMSE mm", "median_mm", "p95_mm", "head_deg", "NEES", "in95%", "step_us", "div%", "silent_s");
  out += buf;
  const double deg = 180.0 / std::numbers::pi;
  for (const FilterSummary& s : e.summary) {
    char rmse[64], init[16], head[16];
    if (s.initialized_runs == 0) {
      std::snprintf(buf, sizeof buf, "%-24s %3d/%-3d %7s  %-30s\n", s.spec.c_str(), 0, s.runs, "-",
                    "- (no run initialized)");
      out += buf;
    } else {
      std::snprintf(rmse, sizeof rmse, "%.1f +- %.1f [%.1f, %.1f]", s.position_rmse.mean * 1e3,
                    s.position_rmse.std * 1e3, s.position_rmse.min * 1e3, s.position_rmse.max * 1e3);
      std::snprintf(init, sizeof init, "%d/%d", s.initialized_runs, s.runs);
      if (e.score_heading) std::snprintf(head, sizeof head, "%.2f", s.heading_rmse.mean * deg);
      else std::snprintf(head, sizeof head, "-");
      std::snprintf(buf, sizeof buf, "%-24s %7s %7.2f  %-30s %9.1f %8.1f %9s %9.2f %7.1f %9.2f %6.2f %9.1f\n",
                    s.spec.c_str(), init, s.init_time.mean, rmse, s.position_median.mean * 1e3,
                    s.position_p95.mean * 1e3, head, s.mean_nees.mean, s.nees_in_bound.mean * 100, s.step_us.mean,
                    s.diverged_fraction.mean * 100, s.longest_silent_error_s.max);
      out += buf;
    }
    if (s.apply_errors) {
      std::snprintf(buf, sizeof buf, "  %zu apply error(s); first: %s\n", s.apply_errors, s.first_error.c_str());
      out += buf;
    }
  }
  out += e.score_heading ? "NEES: 3-DOF pose (x, y, wrapped heading), mean over scored steps; in95%: steps with NEES <= chi2_3(0.95) = 7.815\n"
                         : "NEES: 2-DOF position (truth heading not scored); in95%: steps with NEES <= chi2_2(0.95) = 5.991\n";
  out += "step_us: mean cost of one motion update + one measurement update (Estimator::Apply), microseconds\n";
  out += "div%: scored steps whose status was not `tracking` (diverged), mean over runs; silent_s: longest stretch\n"
         "  with a position error > 0.5 m while reporting `tracking`, max over runs (RFID scale)\n";
  return out;
}

}  // namespace locd::sim
