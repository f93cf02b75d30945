// Cost of the Wi-Fi filter (paper 2): one prediction (eqs. 7-8), one correction (eqs. 9-11)
// with 1, 3 and 6 APs heard, the speed-constraint update in scalar form (eqs. 19-21) vs
// matrix form (eqs. 16-18), and bytes per filter instance. Run: build/tests/wifi_bench
//
// Setup: paper 2's noise (P, Q, Σ0 of eqs. 22-25), a 60 x 100 m floor with six APs and two
// storage areas; the filter is tracking (SetPose) before timing starts. Events go through
// Estimator::Apply, so the figures include the base class bookkeeping.
#include <benchmark/benchmark.h>

#include <memory>
#include <random>
#include <vector>

#include "core/filters/ekf_wifi.h"
#include "core/filters/ekf_wifi_bias.h"
#include "core/filters/ekf_wifi_mh.h"
#include "core/filters/factory.h"
#include "core/models/rssi_model.h"

namespace locd {
namespace {

std::shared_ptr<const SiteMap> BenchMap() {
  SiteMapSpec spec;
  spec.access_points = {
      {"ap0", {0, 0}, -38, 3.6885, 1.0},   {"ap1", {60, 0}, -41, 3.6885, 1.0},
      {"ap2", {0, 100}, -36, 3.6885, 1.0}, {"ap3", {60, 100}, -40, 3.6885, 1.0},
      {"ap4", {30, 50}, -39, 3.6885, 1.0}, {"ap5", {5, 60}, -42, 3.6885, 1.0},
  };
  spec.storage_areas = {
      {"a1", 10, 30, 20, 80, ConstrainedVelocity::kVx, 1.0},
      {"a2", 40, 58, 20, 50, ConstrainedVelocity::kVy, 1.0},
  };
  return *SiteMap::Create(spec);
}

std::unique_ptr<Estimator> Tracking(const Vec2& p, bool constrained) {
  DeviceConfig cfg;
  cfg.filter.kind = "ekf_wifi";
  cfg.filter.speed_constraint = constrained;
  auto e = EkfWifi::Create(BenchMap(), cfg);
  if (!e.ok()) return nullptr;
  std::unique_ptr<Estimator> f = std::move(e).value();
  if (!f->SetPose(0.0, Vec3(p.x(), p.y(), 0.3), Vec3(1.0, 1.0, 0.1).asDiagonal()).ok()) return nullptr;
  return f;
}

// One IMU prediction. Outside the storage areas (prediction only) and inside one (the
// previous step's constraint is applied at the start of the prediction, eqs. 15-21).
void BM_Predict(benchmark::State& state) {
  const bool inside = state.range(0) != 0;
  auto f = Tracking(inside ? Vec2(20, 50) : Vec2(35, 90), true);
  double t = 0;
  for (auto _ : state) {
    t += 0.1;
    Status st = f->Apply({t, ImuIncrement{0.001, -0.0005, 0.0001}});
    benchmark::DoNotOptimize(st);
  }
  state.SetLabel(inside ? "inside area (+constraint)" : "outside areas");
}
BENCHMARK(BM_Predict)->Arg(0)->Arg(1);

// One Wi-Fi correction with m APs heard (Joseph form, LDLT of the m x m innovation covariance).
void BM_Correct(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  auto map = BenchMap();
  auto f = Tracking({35, 90}, false);
  std::vector<WifiReading> rs;
  for (int i = 0; i < m; ++i)
    rs.push_back({static_cast<ApIndex>(i), RssiModel::h(map->access_point(i), {35.5, 89.5})});
  double t = 0;
  for (auto _ : state) {
    t += 0.1;
    Status st = f->Apply({t, WifiScan{rs}});
    benchmark::DoNotOptimize(st);
  }
  state.SetLabel(std::to_string(m) + " APs");
}
BENCHMARK(BM_Correct)->Arg(1)->Arg(3)->Arg(6);

// ekf_wifi_mh while its 12 heading hypotheses are alive (heading unknown): one prediction
// and one 3-AP correction per iteration. After the collapse it costs what ekf_wifi does.
void BM_MhStep(benchmark::State& state) {
  auto map = BenchMap();
  DeviceConfig cfg;
  auto f = std::move(EkfWifiMh::Create(map, cfg).value());
  (void)f->SetPose(0.0, Vec3(35, 90, 0.3), Vec3(1.0, 1.0, 25.0).asDiagonal());
  std::vector<WifiReading> rs;
  for (int i = 0; i < 3; ++i) rs.push_back({static_cast<ApIndex>(i), RssiModel::h(map->access_point(i), {35, 90})});
  double t = 0;
  for (auto _ : state) {
    t += 0.1;
    Status a = f->Apply({t, ImuIncrement{0.0, 0.0, 0.0}});
    Status b = f->Apply({t + 0.01, WifiScan{rs}});
    benchmark::DoNotOptimize(a);
    benchmark::DoNotOptimize(b);
  }
  state.counters["hypotheses"] = static_cast<double>(static_cast<EkfWifiMh*>(f.get())->hypotheses());
  state.counters["bytes"] = static_cast<double>(f->MemoryBytes());
}
BENCHMARK(BM_MhStep);

// One IMU prediction + one 6-AP correction per iteration, inside a storage area: ekf_wifi
// (arg 0), ekf_wifi_bias (arg 1, 5 + 16 states: per-AP shadowing bias slots) and pf_wifi
// with 1000 particles (arg 2), same inputs — an increment of a device at rest (3 and 1.6 σ of
// the accelerometer noise), so pf_wifi's particles stand (M1); arg 3: pf_wifi on increments
// of ±0.05 m/s (0.5 m/s², alternating), every step accelerating, every particle walking.
void BM_Step(benchmark::State& state) {
  auto map = BenchMap();
  DeviceConfig cfg;
  const char* kinds[] = {"ekf_wifi", "ekf_wifi_bias", "pf_wifi", "pf_wifi"};
  const bool walking = state.range(0) == 3;
  cfg.filter.kind = kinds[state.range(0)];
  cfg.filter.particles = 1000;
  auto f = std::move(MakeEstimator(cfg, map).value());
  (void)f->SetPose(0.0, Vec3(20, 50, 0.3), Vec3(1.0, 1.0, 0.1).asDiagonal());
  std::vector<WifiReading> rs;
  for (int i = 0; i < 6; ++i) rs.push_back({static_cast<ApIndex>(i), RssiModel::h(map->access_point(i), {20.5, 50.5})});
  double t = 0, dv = 0.05;
  for (auto _ : state) {
    t += 0.1;
    dv = -dv;
    Status a = f->Apply({t, walking ? ImuIncrement{dv, 0.0, 0.0001} : ImuIncrement{0.001, -0.0005, 0.0001}});
    Status b = f->Apply({t + 0.01, WifiScan{rs}});
    benchmark::DoNotOptimize(a);
    benchmark::DoNotOptimize(b);
  }
  state.SetLabel(walking ? "pf_wifi walking" : cfg.filter.kind);
  state.counters["bytes"] = static_cast<double>(f->MemoryBytes());
}
BENCHMARK(BM_Step)->Arg(0)->Arg(1)->Arg(2)->Arg(3);

// The constraint update alone, on a fixed SPD Σ^+ (restored each iteration in both).
EkfWifi::StateCov BenchCov() {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  EkfWifi::StateCov A;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j) A(i, j) = n(rng);
  return A * A.transpose() + 0.1 * EkfWifi::StateCov::Identity();
}

void BM_ConstrainScalar(benchmark::State& state) {
  const EkfWifi::StateCov S0 = BenchCov();
  const EkfWifi::State x0 = (EkfWifi::State() << 20, 50, 0.4, 0.9, 0.3).finished();
  for (auto _ : state) {
    EkfWifi::State x = x0;
    EkfWifi::StateCov S = S0;
    EkfWifi::ConstrainScalar(ConstrainedVelocity::kVx, 1.0, &x, &S);
    benchmark::DoNotOptimize(x.data());
    benchmark::DoNotOptimize(S.data());
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_ConstrainScalar);

void BM_ConstrainMatrix(benchmark::State& state) {
  const EkfWifi::StateCov S0 = BenchCov();
  const EkfWifi::State x0 = (EkfWifi::State() << 20, 50, 0.4, 0.9, 0.3).finished();
  for (auto _ : state) {
    EkfWifi::State x = x0;
    EkfWifi::StateCov S = S0;
    EkfWifi::ConstrainMatrix(ConstrainedVelocity::kVx, 1.0, &x, &S);
    benchmark::DoNotOptimize(x.data());
    benchmark::DoNotOptimize(S.data());
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_ConstrainMatrix);

// Bytes per instance (MemoryBytes: sizeof plus heap), tracking and initializing with a
// full fix buffer; the timed loop is a Clone (what a snapshot costs).
void BM_BytesPerInstance(benchmark::State& state) {
  auto f = Tracking({35, 90}, true);
  for (auto _ : state) {
    auto c = f->Clone();
    benchmark::DoNotOptimize(c.get());
  }
  state.counters["bytes_tracking"] = static_cast<double>(f->MemoryBytes());
  state.counters["sizeof"] = static_cast<double>(sizeof(EkfWifi));
  // Initializing with readings buffered (2 distinct APs, so no fix yet).
  DeviceConfig cfg;
  auto g = std::move(EkfWifi::Create(BenchMap(), cfg).value());
  double t = 0;
  for (int k = 0; k < 300; ++k) {
    t += 0.01;
    (void)g->Apply({t, WifiScan{{{0, -70}, {1, -71}}}});
  }
  state.counters["bytes_initializing"] = static_cast<double>(g->MemoryBytes());
}
BENCHMARK(BM_BytesPerInstance);

}  // namespace
}  // namespace locd

BENCHMARK_MAIN();
