// Cost of one motion update and one measurement update per RFID filter (paper 1, Table I
// "runtime": one motion plus measurement update), PF at 100/1000/10000 particles, and
// bytes per filter instance. Run: build/tests/filters_bench
//
// Setup: a 250 mm tag grid, reader 2 (r = 100 mm), a vehicle driving straight at 0.25 m/s
// 10 degrees across the grid. Odometry every 3 ms, one RFID read cycle per odometry step in
// the "step" benchmark (the paper's unit), with the tags the true pose detects (often none).
// The filter is globally localized before timing starts.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "core/filters/factory.h"
#include "core/map/site_map.h"
#include "core/models/odometry_model.h"

namespace locd {
namespace {

constexpr double kDt = 0.003;
constexpr double kSpeed = 0.25;
constexpr double kRadius = 0.1;

std::shared_ptr<const SiteMap> BenchMap() {
  SiteMapSpec spec;
  spec.tag_grids.push_back({"T", {0, 0}, 0.25, 200, 200, 0.0});
  return *SiteMap::Create(spec);
}

struct Drive {
  std::shared_ptr<const SiteMap> map = BenchMap();
  Vec3 truth{1.0, 1.0, 0.0};
  double t = 0;
  const double course = 10.0 * M_PI / 180.0;
  std::vector<TagIndex> near;

  OdometryIncrement Step() {
    OdometryIncrement u{kSpeed * kDt * std::cos(course), kSpeed * kDt * std::sin(course), 0, 0};
    truth = OdometryModel::f(truth, u);
    t += kDt;
    // Wrap around to stay on the grid.
    if (truth.x() > 45) truth.x() = 1.0;
    if (truth.y() > 45) truth.y() = 1.0;
    return u;
  }
  RfidScan Scan() {
    near.clear();
    map->TagsNear(truth.head<2>(), kRadius, &near);
    return RfidScan{near};
  }
};

std::unique_ptr<Estimator> Tracking(const std::string& spec, Drive* d) {
  DeviceConfig cfg;
  cfg.reader.radius = kRadius;
  cfg.filter.seed = 7;
  if (!ParseFilterSpec(spec, &cfg.filter).ok()) return nullptr;
  auto f = MakeEstimator(cfg, d->map);
  if (!f.ok()) return nullptr;
  std::unique_ptr<Estimator> e = std::move(f).value();
  for (int i = 0; i < 200000 && e->estimate().status != TrackStatus::kTracking; ++i) {
    (void)e->Apply({d->t + kDt, d->Step()});
    (void)e->Apply({d->t, d->Scan()});
  }
  return e->estimate().status == TrackStatus::kTracking ? std::move(e) : nullptr;
}

void SetLabel(benchmark::State& state, const Estimator& e) {
  state.counters["bytes"] = static_cast<double>(e.MemoryBytes());
}

// One motion + one measurement update (paper 1's unit of Table I).
void BM_Step(benchmark::State& state, const std::string& spec) {
  Drive d;
  auto e = Tracking(spec, &d);
  if (!e) return state.SkipWithError(("cannot initialize " + spec).c_str());
  for (auto _ : state) {
    const OdometryIncrement u = d.Step();
    benchmark::DoNotOptimize(e->Apply({d.t, u}));
    benchmark::DoNotOptimize(e->Apply({d.t, d.Scan()}));
  }
  SetLabel(state, *e);
}

// The same step from the moment tracking starts, restarted from that moment every 500 steps
// (1.5 s of driving): for cekf_mh, the cost while its heading hypotheses are alive (they live
// several seconds after a two-tag fix). `bytes` is the largest MemoryBytes() seen.
void BM_StepAfterFix(benchmark::State& state, const std::string& spec) {
  Drive d0;
  auto e0 = Tracking(spec, &d0);
  if (!e0) return state.SkipWithError(("cannot initialize " + spec).c_str());
  auto d = std::make_unique<Drive>(d0);
  std::unique_ptr<Estimator> e = e0->Clone();
  size_t bytes = e->MemoryBytes();
  int k = 0;
  for (auto _ : state) {
    if (++k == 500) {
      state.PauseTiming();
      bytes = std::max(bytes, e->MemoryBytes());
      k = 0;
      d = std::make_unique<Drive>(d0);
      e = e0->Clone();
      state.ResumeTiming();
    }
    const OdometryIncrement u = d->Step();
    benchmark::DoNotOptimize(e->Apply({d->t, u}));
    benchmark::DoNotOptimize(e->Apply({d->t, d->Scan()}));
  }
  state.counters["bytes"] = static_cast<double>(std::max(bytes, e->MemoryBytes()));
}

void BM_Motion(benchmark::State& state, const std::string& spec) {
  Drive d;
  auto e = Tracking(spec, &d);
  if (!e) return state.SkipWithError(("cannot initialize " + spec).c_str());
  for (auto _ : state) {
    const OdometryIncrement u = d.Step();
    benchmark::DoNotOptimize(e->Apply({d.t, u}));
  }
  SetLabel(state, *e);
}

// Measurement update of a read cycle that sees a tag (the expensive case), at a fixed pose
// over the tag: the estimate and the truth stay where they are.
void BM_MeasurementWithTag(benchmark::State& state, const std::string& spec) {
  Drive d;
  auto e = Tracking(spec, &d);
  if (!e) return state.SkipWithError(("cannot initialize " + spec).c_str());
  const Vec3 p = e->estimate().pose;
  std::vector<TagIndex> near;
  d.map->TagsNear(p.head<2>(), 0.2, &near);
  if (near.empty()) return state.SkipWithError("no tag near the estimate");
  const RfidScan scan{{near.front()}};
  double t = d.t;
  for (auto _ : state) {
    t += kDt;
    benchmark::DoNotOptimize(e->Apply({t, scan}));
  }
  SetLabel(state, *e);
}

void BM_MeasurementNothingSeen(benchmark::State& state, const std::string& spec) {
  Drive d;
  auto e = Tracking(spec, &d);
  if (!e) return state.SkipWithError(("cannot initialize " + spec).c_str());
  double t = d.t;
  const RfidScan nothing;
  for (auto _ : state) {
    t += kDt;
    benchmark::DoNotOptimize(e->Apply({t, nothing}));
  }
  SetLabel(state, *e);
}

const char* const kSpecs[] = {"odometry", "qekf", "cekf", "pf:100", "pf:1000", "pf:10000"};

int Register() {
  std::vector<std::string> specs(std::begin(kSpecs), std::end(kSpecs));
  for (const std::string& k : KnownFilterKinds())
    if (k != "odometry" && k != "qekf" && k != "cekf" && k != "pf" && k.rfind("ekf_wifi", 0) != 0)
      specs.push_back(k);  // improved variants
  for (const std::string& s : specs) {
    benchmark::RegisterBenchmark(("step/" + s).c_str(), BM_Step, s)->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark(("step_after_fix/" + s).c_str(), BM_StepAfterFix, s)->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark(("motion/" + s).c_str(), BM_Motion, s)->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark(("measure_tag/" + s).c_str(), BM_MeasurementWithTag, s)
        ->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark(("measure_none/" + s).c_str(), BM_MeasurementNothingSeen, s)
        ->Unit(benchmark::kMicrosecond);
  }
  return 0;
}
const int kRegistered = Register();

}  // namespace
}  // namespace locd

BENCHMARK_MAIN();
