// locsim: offline simulator and evaluator (docs/formats.md).
//   locsim run SCENARIO [--filters odometry,qekf,cekf,pf:100,pf:1000] [--runs N] [--seed S]
//                       [--threads T] [--json]
//   locsim record SCENARIO --seed S --out LOG
//   locsim replay LOG --scenario SCENARIO --filter F [--json] [--poses OUT]
//   locsim calibrate SAMPLES --scenario SCENARIO [--per-ap-n] [--radio-map-pitch P --radio-map-out OUT]
//   locsim survey SCENARIO --seed S --out SAMPLES
//   locsim static SCENARIO [--filters ...] [--runs N] [--seed S] [--duration 60] [--threads T] [--json]
#include <CLI/CLI.hpp>

#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/calib/fingerprint.h"
#include "core/calib/rssi_calibration.h"
#include "core/calib/shadowing_fit.h"
#include "core/sim/evaluator.h"
#include "core/sim/event_log.h"
#include "core/sim/scenario.h"
#include "core/sim/simulation.h"
#include "core/sim/static_eval.h"

namespace {

using namespace locd;
using namespace locd::sim;

// Exit status 2 for an error, 3 for a file that cannot be opened (docs/formats.md).
int Fail(const Status& s) {
  std::cerr << "locsim: " << s.message() << "\n";
  return 2;
}
// For the status of opening and reading an input file: NOT_FOUND there means a missing file.
int FailFile(const Status& s) {
  Fail(s);
  return s.code() == StatusCode::kNotFound ? 3 : 2;
}

std::vector<std::string> SplitList(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

int Run(const std::string& scenario_path, const std::string& filters, int runs, uint64_t seed, int threads,
        bool json) {
  auto sc = LoadScenarioFile(scenario_path);
  if (!sc.ok()) return FailFile(sc.status());
  std::vector<std::string> specs = filters.empty() ? sc->filters : SplitList(filters);
  if (specs.empty()) return Fail(Status::InvalidArgument("no filters: give --filters or list them in the scenario"));
  auto ev = Evaluate(*sc, specs, runs, seed, threads);
  if (!ev.ok()) return Fail(ev.status());
  if (json) std::cout << EvaluationToJson(*ev).dump(2) << "\n";
  else std::cout << EvaluationTable(*ev);
  return 0;
}

int Record(const std::string& scenario_path, uint64_t seed, const std::string& out) {
  auto sc = LoadScenarioFile(scenario_path);
  if (!sc.ok()) return FailFile(sc.status());
  auto log = Simulate(*sc, seed);
  if (!log.ok()) return Fail(log.status());
  const Status st = WriteEventLogFile(out, *log);
  if (!st.ok()) return Fail(st);
  size_t events = 0;
  for (const auto& r : log->records) events += r.kind == LogRecord::Kind::kEvent;
  std::cerr << "locsim: wrote " << out << ": " << events << " events, " << log->records.size() - events
            << " truth lines\n";
  return 0;
}

int Replay(const std::string& log_path, const std::string& scenario_path, const std::string& filter, bool json,
           const std::string& poses_path) {
  auto sc = LoadScenarioFile(scenario_path);
  if (!sc.ok()) return FailFile(sc.status());
  auto log = ReadEventLogFile(log_path);
  if (!log.ok()) return FailFile(log.status());
  auto map = SiteMap::Create(sc->map);
  if (!map.ok()) return Fail(map.status().WithPrefix("map"));
  std::string device = sc->device_id;
  if (!log->header.devices.empty() && log->header.devices.size() == 1) device = log->header.devices[0];
  auto steps = PrepareReplay(*log, **map, device, log_path);
  if (!steps.ok()) return Fail(steps.status());
  size_t ignored = 0;
  for (const ReplayStep& s : *steps)
    if (const auto* w = std::get_if<WifiScan>(&s.event.payload)) ignored += w->ignored_readings;
  if (ignored > 0)
    std::cerr << "locsim: ignored " << ignored << " Wi-Fi reading(s) of access points not in the map\n";
  std::ofstream poses;
  PoseCallback cb;
  if (!poses_path.empty()) {
    poses.open(poses_path, std::ios::binary | std::ios::trunc);
    if (!poses) return Fail(Status::Unavailable(poses_path + ": cannot create"));
    cb = [&](const ReplayStep& s, const Estimate& e) {
      nlohmann::ordered_json j;
      j["t"] = s.t;
      j["seq"] = s.seq;
      j["x"] = e.pose.x();
      j["y"] = e.pose.y();
      j["theta"] = e.pose.z();
      nlohmann::ordered_json cov = nlohmann::ordered_json::array();
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) cov.push_back(e.cov(r, c));
      j["covariance"] = std::move(cov);
      j["status"] = TrackStatusName(e.status);
      poses << j.dump() << '\n';
    };
  }
  FilterSetup setup{*map, sc->device, sc->initial_pose, sc->scoring.heading};
  auto res = RunFilter(*steps, setup, filter, log->header.seed, cb);
  if (!res.ok()) return Fail(res.status());
  if (poses.is_open()) {
    poses.flush();
    if (!poses) return Fail(Status::Unavailable(poses_path + ": write failed"));
  }
  Evaluation ev;
  ev.scenario = sc->name;
  ev.runs = 1;
  ev.seed = log->header.seed;
  ev.score_heading = sc->scoring.heading;
  ev.specs = {filter};
  ev.per_run = {{*res}};
  ev.summary = Summarize(ev.specs, ev.per_run);
  if (json) std::cout << EvaluationToJson(ev).dump(2) << "\n";
  else std::cout << EvaluationTable(ev);
  return 0;
}

int Calibrate(const std::string& samples_path, const std::string& scenario_path, bool per_ap_n, double radio_pitch,
              const std::string& radio_out) {
  auto sc = LoadScenarioFile(scenario_path);
  if (!sc.ok()) return FailFile(sc.status());
  auto map = SiteMap::Create(sc->map);
  if (!map.ok()) return Fail(map.status().WithPrefix("map"));
  auto samples = ReadRssiSamplesFile(samples_path);
  if (!samples.ok()) return FailFile(samples.status().WithPrefix(samples_path));
  auto res = CalibrateRssi(**map, *samples, per_ap_n ? PathLossMode::kPerApN : PathLossMode::kSharedN);
  if (!res.ok()) return Fail(res.status().WithPrefix(samples_path));
  std::cout << CalibrationToJson(*res) << "\n";
  // The spatial correlation of the residuals under the calibrated model (for ekf_wifi_bias:
  // device.wifi_filter.bias_fraction / bias_corr_m), on stderr so that stdout stays the
  // calibration document.
  SiteMapSpec spec = sc->map;
  if (ApplyCalibration(*res, false, &spec).ok()) {
    auto cal_map = SiteMap::Create(spec);
    auto fit = cal_map.ok() ? FitShadowing(**cal_map, *samples) : StatusOr<ShadowingFit>(cal_map.status());
    if (fit.ok())
      std::cerr << "locsim: residual shadowing: nugget " << fit->nugget_db2 << " dB2, correlated " << fit->sill_db2
                << " dB2 (fraction " << fit->fraction << "), correlation length " << fit->corr_m << " m, "
                << fit->pairs << " pairs\n";
    else
      std::cerr << "locsim: no shadowing fit: " << fit.status().message() << "\n";
  }
  if (radio_pitch > 0) {  // the radio map over the calibrated access points, as CalibrateRssi builds it
    if (Status st = ApplyCalibration(*res, false, &spec); !st.ok()) return Fail(st);
    size_t skipped = 0;
    if (Status st = AddRadioMap(*samples, radio_pitch, &spec, &skipped); !st.ok()) return Fail(st.WithPrefix(samples_path));
    auto check = SiteMap::Create(spec);
    if (!check.ok()) return Fail(check.status().WithPrefix(samples_path + ": map"));
    std::ofstream out(radio_out, std::ios::binary | std::ios::trunc);
    if (!out) return Fail(Status::Unavailable(radio_out + ": cannot create"));
    out << RadioMapToJson(*spec.radio_map).dump() << "\n";
    out.flush();
    if (!out) return Fail(Status::Unavailable(radio_out + ": write failed"));
    std::cerr << "locsim: wrote " << radio_out << ": radio map of " << spec.radio_map->nodes.size() << " nodes, "
              << spec.radio_map->ReadingCount() << " readings (" << skipped
              << " samples of unknown access points skipped)\n";
  }
  return 0;
}

int Survey(const std::string& scenario_path, uint64_t seed, const std::string& out_path) {
  auto sc = LoadScenarioFile(scenario_path);
  if (!sc.ok()) return FailFile(sc.status());
  auto survey = SimulateSurvey(*sc, seed);
  if (!survey.ok()) return Fail(survey.status());
  std::ofstream out(out_path, std::ios::binary | std::ios::trunc);
  if (!out) return Fail(Status::Unavailable(out_path + ": cannot create"));
  for (const SurveyReading& r : *survey) {
    nlohmann::ordered_json j;
    j["x"] = r.pos.x();
    j["y"] = r.pos.y();
    j["ap_id"] = r.ap_id;
    j["rssi_dbm"] = r.rssi_dbm;
    out << j.dump() << '\n';
  }
  out.flush();
  if (!out) return Fail(Status::Unavailable(out_path + ": write failed"));
  std::cerr << "locsim: wrote " << out_path << ": " << survey->size() << " survey readings\n";
  return 0;
}

int Static(const std::string& scenario_path, const std::string& filters, int runs, uint64_t seed, int threads,
           double duration, bool json) {
  auto sc = LoadScenarioFile(scenario_path);
  if (!sc.ok()) return FailFile(sc.status());
  StaticEvalOptions o;
  o.specs = filters.empty() ? sc->filters : SplitList(filters);
  if (o.specs.empty()) return Fail(Status::InvalidArgument("no filters: give --filters or list them in the scenario"));
  o.runs = runs;
  o.seed = seed;
  o.threads = threads;
  o.duration_s = duration;
  auto ev = EvaluateStatic(*sc, o);
  if (!ev.ok()) return Fail(ev.status());
  if (json) std::cout << StaticEvaluationToJson(*ev).dump(2) << "\n";
  else std::cout << StaticEvaluationTable(*ev);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"locsim: deterministic simulator and offline evaluator of the locd filters"};
  app.require_subcommand(1);

  std::string scenario, filters, out, log, filter, poses, samples;
  int runs = 1;
  uint64_t seed = 1;
  int threads = std::min(2u, std::max(1u, std::thread::hardware_concurrency()));
  bool json = false, per_ap_n = false;

  auto* run = app.add_subcommand("run", "simulate N runs and score each filter (mean and spread across runs)");
  run->add_option("scenario", scenario, "scenario file (.json, .yaml)")->required();
  run->add_option("--filters", filters, "comma-separated filter specs (default: the scenario's list)");
  run->add_option("--runs", runs, "number of runs (seeds S, S+1, ...)")->check(CLI::Range(1, 100000));
  run->add_option("--seed", seed, "seed of the first run");
  run->add_option("--threads", threads, "worker threads across runs")->check(CLI::Range(1, 64));
  run->add_flag("--json", json, "print one JSON object");

  auto* rec = app.add_subcommand("record", "simulate one run and write its event log");
  rec->add_option("scenario", scenario, "scenario file")->required();
  rec->add_option("--seed", seed, "seed");
  rec->add_option("--out", out, "output event log (JSON Lines)")->required();

  auto* rep = app.add_subcommand("replay", "run one filter over a recorded log and score it against its truth");
  rep->add_option("log", log, "event log (JSON Lines)")->required();
  rep->add_option("--scenario", scenario, "scenario file (map and device configuration)")->required();
  rep->add_option("--filter", filter, "filter spec, e.g. cekf or pf:1000")->required();
  rep->add_flag("--json", json, "print one JSON object");
  rep->add_option("--poses", poses, "write the estimate after every event (JSON Lines)");

  auto* cal = app.add_subcommand("calibrate", "least-squares A_i, n and R per access point from RSSI samples");
  cal->add_option("samples", samples, "samples file (JSON Lines: x, y, ap_id, rssi_dbm)")->required();
  cal->add_option("--scenario", scenario, "scenario file whose map holds the access point positions")->required();
  cal->add_flag("--per-ap-n", per_ap_n, "fit n per access point instead of one shared n");
  double radio_pitch = 0;
  std::string radio_out;
  auto* rp = cal->add_option("--radio-map-pitch", radio_pitch, "also build the radio map on a grid of this pitch, m")
                 ->check(CLI::Range(1e-3, 1000.0));
  cal->add_option("--radio-map-out", radio_out,
                  "write the radio map (the map.radio_map document of a scenario or a locctl apply file)")
      ->needs(rp);
  rp->needs(cal->get_option("--radio-map-out"));

  auto* sur = app.add_subcommand("survey", "simulate the radio survey of a seed (samples for calibrate)");
  sur->add_option("scenario", scenario, "scenario file")->required();
  sur->add_option("--seed", seed, "seed (the same spatial shadowing as `record --seed`)");
  sur->add_option("--out", out, "output samples (JSON Lines: x, y, ap_id, rssi_dbm)")->required();

  double duration = 60;
  auto* sta = app.add_subcommand("static", "static device after a period vs WKNN on the same survey (N cases)");
  sta->add_option("scenario", scenario, "scenario file (with sensors.imu and sensors.wifi)")->required();
  sta->add_option("--filters", filters, "comma-separated filter specs (default: the scenario's list)");
  sta->add_option("--runs", runs, "number of cases (seeds S, S+1, ...)")->check(CLI::Range(1, 100000));
  sta->add_option("--seed", seed, "seed of the first case");
  sta->add_option("--duration", duration, "seconds standing still before the position is scored")
      ->check(CLI::Range(0.1, 86400.0));
  sta->add_option("--threads", threads, "worker threads across cases")->check(CLI::Range(1, 64));
  sta->add_flag("--json", json, "print one JSON object");

  CLI11_PARSE(app, argc, argv);
  if (*sur) return Survey(scenario, seed, out);
  if (*sta) return Static(scenario, filters, runs, seed, threads, duration, json);
  if (*run) return Run(scenario, filters, runs, seed, threads, json);
  if (*rec) return Record(scenario, seed, out);
  if (*rep) return Replay(log, scenario, filter, json, poses);
  if (*cal) return Calibrate(samples, scenario, per_ap_n, radio_pitch, radio_out);
  return 1;
}
