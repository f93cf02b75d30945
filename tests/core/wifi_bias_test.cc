// ekf_wifi_bias (per-AP shadowing bias states, χ² gate), the fingerprint model (RadioMap,
// WKNN, RadioMapModel), the shadowing fit and the static-device evaluation (issue 9 §3).
#include <gtest/gtest.h>

#include <functional>

#include "tests/core/sim_test_util.h"

#include <cmath>
#include <string>

#include "core/calib/fingerprint.h"
#include "core/calib/shadowing_fit.h"
#include "core/filters/ekf_wifi.h"
#include "core/filters/ekf_wifi_bias.h"
#include "core/filters/factory.h"
#include "core/filters/filter_spec.h"
#include "core/models/radio_map_model.h"
#include "core/models/rssi_model.h"
#include "core/sim/evaluator.h"
#include "core/sim/scenario.h"
#include "core/sim/simulation.h"
#include "core/sim/static_eval.h"

namespace locd {
namespace {

using sim::Scenario;

using sim::testing::Load;

std::shared_ptr<const SiteMap> SquareMap(double r_db2 = 16.0) {
  SiteMapSpec spec;
  spec.access_points = {{"a", {0, 0}, -40, 3.0, r_db2}, {"b", {20, 0}, -40, 3.0, r_db2},
                        {"c", {20, 20}, -40, 3.0, r_db2}, {"d", {0, 20}, -40, 3.0, r_db2}};
  auto m = SiteMap::Create(spec);
  EXPECT_TRUE(m.ok());
  return *m;
}

std::unique_ptr<Estimator> MakeBias(std::shared_ptr<const SiteMap> map, FilterConfig f = {}) {
  DeviceConfig cfg;
  cfg.filter = f;
  cfg.filter.kind = "ekf_wifi_bias";
  auto e = MakeEstimator(cfg, std::move(map));
  EXPECT_TRUE(e.ok()) << e.status().ToString();
  return std::move(e).value();
}

ResolvedEvent Scan(double t, std::vector<WifiReading> r) { return {t, WifiScan{std::move(r)}}; }
ResolvedEvent Imu(double t) { return {t, ImuIncrement{0, 0, 0}}; }

// Readings at p, AP i off by offset (first half of the APs) or -offset (second half).
std::vector<WifiReading> Readings(const SiteMap& map, const Vec2& p, double offset = 0) {
  std::vector<WifiReading> out;
  const size_t n = map.access_points().size();
  for (ApIndex i = 0; i < n; ++i)
    out.push_back({i, RssiModel::h(map.access_point(i), p) + offset * (2 * i < n ? 1 : -1)});
  return out;
}

// With (almost) no correlated share the bias states carry nothing and the filter is paper 2's
// EKF: the same positions as ekf_wifi over a whole paper2_warehouse run.
TEST(EkfWifiBias, WithoutCorrelatedShadowingItIsThePapersFilter) {
  Scenario sc = Load("paper2_warehouse");
  sc.device.filter.wifi_bias_fraction = 1e-9;
  sc.device.filter.wifi_gate_chi2 = 0;
  auto log = sim::Simulate(sc, 4);
  ASSERT_TRUE(log.ok());
  auto map = SiteMap::Create(sc.map);
  ASSERT_TRUE(map.ok());
  auto steps = sim::PrepareReplay(*log, **map, sc.device_id, "log");
  ASSERT_TRUE(steps.ok());
  sim::FilterSetup setup{*map, sc.device, sc.initial_pose, true};
  std::vector<Estimate> a, b;
  ASSERT_TRUE(sim::RunFilter(*steps, setup, "ekf_wifi", 4, [&](const sim::ReplayStep&, const Estimate& e) {
                a.push_back(e);
              }).ok());
  ASSERT_TRUE(sim::RunFilter(*steps, setup, "ekf_wifi_bias", 4, [&](const sim::ReplayStep&, const Estimate& e) {
                b.push_back(e);
              }).ok());
  ASSERT_EQ(a.size(), b.size());
  double worst = 0;
  for (size_t i = 0; i < a.size(); ++i) worst = std::max(worst, (a[i].pose - b[i].pose).head<2>().norm());
  EXPECT_LT(worst, 1e-4);
}

// A static device under a constant shadowing error: ekf_wifi's covariance shrinks with every
// scan (it treats them as independent) until the truth is far outside its ellipse; the bias
// states keep the position covariance at the level of one scan's correlated error.
TEST(EkfWifiBias, StaticDeviceUnderConstantShadowingStaysConsistent) {
  auto map = SquareMap();
  const Vec2 truth(8, 11);
  DeviceConfig cfg;
  cfg.filter.kind = "ekf_wifi";
  auto faithful = MakeEstimator(cfg, map);
  ASSERT_TRUE(faithful.ok());
  auto bias = MakeBias(map);
  const Mat3 cov = Vec3(4, 4, 0.01).asDiagonal();
  ASSERT_TRUE((*faithful)->SetPose(0, Vec3(truth.x(), truth.y(), 0), cov).ok());
  ASSERT_TRUE(bias->SetPose(0, Vec3(truth.x(), truth.y(), 0), cov).ok());
  for (int k = 1; k <= 60; ++k) {
    for (int j = 1; j <= 10; ++j) {
      ASSERT_TRUE((*faithful)->Apply(Imu(k - 1 + 0.1 * j)).ok());
      ASSERT_TRUE(bias->Apply(Imu(k - 1 + 0.1 * j)).ok());
    }
    // ±3 dB of the same shadowing in every scan (within the 0.8 * 16 dB² the model expects):
    // APs a, b (y = 0) louder, c, d quieter, so the fix is pulled towards y = 0.
    ASSERT_TRUE((*faithful)->Apply(Scan(k, Readings(*map, truth, 3.0))).ok());
    ASSERT_TRUE(bias->Apply(Scan(k, Readings(*map, truth, 3.0))).ok());
  }
  auto nees = [&](const Estimate& e) {
    const Vec2 d = e.pose.head<2>() - truth;
    return d.dot(e.cov.topLeftCorner<2, 2>().ldlt().solve(d));
  };
  EXPECT_GT(nees((*faithful)->estimate()), 5.991);
  EXPECT_LT(nees(bias->estimate()), 5.991);
  EXPECT_EQ(bias->estimate().status, TrackStatus::kTracking);
}

TEST(EkfWifiBias, GateDropsAMultipathSpikeAndCountsIt) {
  auto map = SquareMap();
  auto f = MakeBias(map);
  const Vec2 p(8, 11);
  ASSERT_TRUE(f->SetPose(0, Vec3(p.x(), p.y(), 0), Vec3(1, 1, 0.01).asDiagonal()).ok());
  std::vector<WifiReading> r = Readings(*map, p);
  r[1].rssi_dbm += 40;  // a spike far outside the 99.9% innovation bound
  const Vec3 before = f->estimate().pose;
  ASSERT_TRUE(f->Apply(Scan(1, r)).ok());
  EXPECT_EQ(f->gated_readings(), 1u);
  EXPECT_LT((f->estimate().pose - before).head<2>().norm(), 0.05);
  // The spec turns it off: the spike pulls the estimate.
  FilterConfig off;
  off.wifi_gate_chi2 = 0;
  auto g = MakeBias(map, off);
  ASSERT_TRUE(g->SetPose(0, Vec3(p.x(), p.y(), 0), Vec3(1, 1, 0.01).asDiagonal()).ok());
  ASSERT_TRUE(g->Apply(Scan(1, r)).ok());
  EXPECT_EQ(g->gated_readings(), 0u);
  EXPECT_GT((g->estimate().pose - before).head<2>().norm(), 0.2);
}

// A filter far off would gate every reading and stay lost; the majority rule uses a scan that
// mostly fails the gate, and the filter comes back.
TEST(EkfWifiBias, FilterFarOffIsNotKeptOffByItsGate) {
  auto map = SquareMap(1.0);
  auto f = MakeBias(map);
  const Vec2 truth(3, 5), start(15, 14);
  // 15 m (5 σ) off: most innovations are far outside the gate (ν² / S > 10.83). Without the
  // majority rule every such reading is gated for ever and the estimate stays put.
  ASSERT_TRUE(f->SetPose(0, Vec3(start.x(), start.y(), 0), Vec3(9, 9, 0.01).asDiagonal()).ok());
  ASSERT_TRUE(f->Apply(Scan(1, Readings(*map, truth))).ok());
  EXPECT_GT((f->estimate().pose.head<2>() - start).norm(), 1.0);  // it moved
  for (int k = 2; k <= 30; ++k) ASSERT_TRUE(f->Apply(Scan(k, Readings(*map, truth))).ok());
  const Estimate e = f->estimate();
  EXPECT_EQ(e.status, TrackStatus::kTracking) << e.reason;
  // Measured: 6.5 m off after 30 scans (of 15 m): once the remaining innovations are a
  // minority outside the gate they are gated, and the bias states absorb part of the rest —
  // recovery from 5 σ is partial (docs/accuracy.md, limitations).
  EXPECT_LT((e.pose.head<2>() - truth).norm(), 0.5 * (start - truth).norm());
}

TEST(EkfWifiBias, BadConfigurationIsRefusedNamingTheField) {
  auto map = SquareMap();
  DeviceConfig cfg;
  cfg.filter.kind = "ekf_wifi_bias";
  cfg.filter.wifi_bias_fraction = 1.0;
  auto e = MakeEstimator(cfg, map);
  ASSERT_FALSE(e.ok());
  EXPECT_NE(e.status().message().find("filter.wifi_bias_fraction"), std::string::npos) << e.status().message();
  cfg.filter.wifi_bias_fraction = 0.5;
  cfg.filter.wifi_gate_chi2 = -1;
  e = MakeEstimator(cfg, map);
  ASSERT_FALSE(e.ok());
  EXPECT_NE(e.status().message().find("filter.wifi_gate_chi2"), std::string::npos) << e.status().message();
  cfg.filter.wifi_gate_chi2.reset();
  cfg.filter.wifi_use_radio_map = true;  // without a radio map
  e = MakeEstimator(cfg, map);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kFailedPrecondition);
}

TEST(EkfWifiBias, SpecOptions) {
  FilterConfig c;
  ASSERT_TRUE(ParseFilterSpec("ekf_wifi_bias:unconstrained:gate=9:radio_map", &c).ok());
  EXPECT_EQ(c.kind, "ekf_wifi_bias");
  EXPECT_FALSE(c.speed_constraint);
  EXPECT_EQ(*c.wifi_gate_chi2, 9.0);
  EXPECT_TRUE(c.wifi_use_radio_map);
  EXPECT_FALSE(ParseFilterSpec("ekf_wifi:gate=-1").ok());
  EXPECT_FALSE(ParseFilterSpec("ekf_wifi:gate=x").ok());
  EXPECT_FALSE(ParseFilterSpec("ekf_wifi:radio_map").ok());  // the faithful filter has no radio map
  auto g = ParseFilterSpec("ekf_wifi:gate=10.83");
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(*g->wifi_gate_chi2, 10.83);
}

// The faithful filter's optional gate counts too (FilterConfig::wifi_gate_chi2).
TEST(EkfWifiGate, CountsGatedReadings) {
  auto map = SquareMap();
  DeviceConfig cfg;
  cfg.filter.kind = "ekf_wifi";
  cfg.filter.wifi_gate_chi2 = 10.83;
  auto f = MakeEstimator(cfg, map);
  ASSERT_TRUE(f.ok());
  ASSERT_TRUE((*f)->SetPose(0, Vec3(8, 11, 0), Vec3(1, 1, 0.01).asDiagonal()).ok());
  std::vector<WifiReading> r = Readings(*map, Vec2(8, 11));
  r[2].rssi_dbm -= 40;
  ASSERT_TRUE((*f)->Apply(Scan(1, r)).ok());
  EXPECT_EQ((*f)->gated_readings(), 1u);
}

// ---------------------------------------------------------------------------------------
// Fingerprints

std::vector<RssiSample> GridSamples(const SiteMap& map, double pitch, int nx, int ny) {
  std::vector<RssiSample> s;
  for (int b = 0; b < ny; ++b)
    for (int a = 0; a < nx; ++a) {
      const Vec2 p(1 + a * pitch, 1 + b * pitch);
      for (ApIndex i = 0; i < map.access_points().size(); ++i) {
        const double h = RssiModel::h(map.access_point(i), p);
        s.push_back({p, map.access_point(i).id, h + 0.5});
        s.push_back({p, map.access_point(i).id, h - 0.5});
      }
      s.push_back({p, "foreign-00", -70});
    }
  return s;
}

TEST(RadioMap, WknnOfASurveyedFingerprintIsItsPoint) {
  auto map = SquareMap();
  auto rm = RadioMap::FromSamples(*map, GridSamples(*map, 2.0, 9, 9));
  ASSERT_TRUE(rm.ok()) << rm.status().ToString();
  EXPECT_EQ(rm->points().size(), 81u);
  EXPECT_EQ(rm->skipped(), 81u);  // the foreign AP
  const RadioMap::Point& p = rm->points()[40];
  EXPECT_NEAR(p.var[0], 0.5, 1e-9);  // two scans ±0.5 dB: sample variance 0.5
  auto q = rm->Wknn(p.mean, 1);
  ASSERT_TRUE(q.ok());
  EXPECT_EQ(*q, p.pos);
  // k = 4 between four points: inside their hull.
  auto q4 = rm->Wknn(p.mean, 4);
  ASSERT_TRUE(q4.ok());
  EXPECT_LT((*q4 - p.pos).norm(), 2.0);
  EXPECT_FALSE(rm->Wknn(std::vector<double>(4, RadioMap::kNotHeard)).ok());
}

TEST(RadioMapModel, InterpolatesTheNodesAndItsJacobianMatchesFiniteDifferences) {
  auto map = SquareMap();
  auto rm = RadioMap::FromSamples(*map, GridSamples(*map, 2.0, 9, 9));
  ASSERT_TRUE(rm.ok());
  auto model = RadioMapModel::Create(*map, rm->ToSpec(*map, 2.0));
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  const Vec2 node(5, 7);  // 1 + 2a, 1 + 2b
  EXPECT_NEAR((*model)->h(2, node), RssiModel::h(map->access_point(2), node), 1e-9);
  EXPECT_NEAR((*model)->white_var(2), 0.5, 1e-9);
  // Inside; outside beside a side (one coordinate clamped); beyond a corner (both).
  for (const Vec2& p : {Vec2(5.3, 7.9), Vec2(12.1, 3.3), Vec2(-1.0, 4.0), Vec2(9.2, 25.0), Vec2(-7.0, -3.5),
                        Vec2(30.0, 21.0)}) {
    SCOPED_TRACE(testing::Message() << p.transpose());
    const double eps = 1e-6;
    const Vec2 J = (*model)->H(1, p);
    const double dx = ((*model)->h(1, p + Vec2(eps, 0)) - (*model)->h(1, p - Vec2(eps, 0))) / (2 * eps);
    const double dy = ((*model)->h(1, p + Vec2(0, eps)) - (*model)->h(1, p - Vec2(0, eps))) / (2 * eps);
    EXPECT_NEAR(J.x(), dx, 1e-5);
    EXPECT_NEAR(J.y(), dy, 1e-5);
  }
}

// Outside the surveyed grid (a dock, a yard beyond the survey) the map carries on with the
// path-loss model from its nearest border point: continuous at the border, and as far from the
// path-loss model as the survey is at the border, however far out. The bilinear form
// extrapolated beyond a corner (the model before) grew quadratically: on this survey of a
// corner-twisted field it was off by more than 100 dB 20 m out.
TEST(RadioMapModel, OutsideTheGridItFollowsThePathLossModelFromTheBorder) {
  auto map = SquareMap();
  // The survey: the path-loss model plus a twist (+3 dB in one corner cell of the grid).
  std::vector<RssiSample> samples = GridSamples(*map, 2.0, 9, 9);
  for (RssiSample& s : samples)
    if (s.pos.x() > 16 && s.pos.y() > 16) s.rssi_dbm += 3;
  auto rm = RadioMap::FromSamples(*map, samples);
  ASSERT_TRUE(rm.ok());
  auto model = RadioMapModel::Create(*map, rm->ToSpec(*map, 2.0));
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  const RadioMapModel& m = **model;
  const Vec2 lo = m.lo(), hi = m.hi();
  ASSERT_EQ(hi, Vec2(17, 17));
  for (ApIndex i = 0; i < 4; ++i) {
    const AccessPoint& ap = map->access_point(i);
    // Continuous at the border (from inside and outside of each side and the far corner).
    for (const Vec2& b : {Vec2(lo.x(), 9.0), Vec2(hi.x(), 9.0), Vec2(9.0, lo.y()), Vec2(9.0, hi.y()), hi}) {
      const Vec2 out = b + (b - Vec2(9, 9)).normalized() * 1e-7;
      EXPECT_NEAR(m.h(i, out), m.h(i, b), 1e-5);
    }
    // Far out: the border value's deviation from the path-loss model, carried on.
    for (const Vec2& p : {Vec2(37, 37), Vec2(-20, 9), Vec2(9, 60), Vec2(-25, -25)}) {
      const Vec2 q = p.cwiseMax(lo).cwiseMin(hi);
      const double border_dev = m.h(i, q) - RssiModel::h(ap, q);
      EXPECT_NEAR(m.h(i, p) - RssiModel::h(ap, p), border_dev, 1e-9) << p.transpose();
      EXPECT_LT(std::fabs(border_dev), 4.0);
    }
  }
}

// The radio map is part of the site map: SiteMap::Create builds its model (the same as building
// it from the survey directly), the filters on the radio map take it from the map, and a map
// without one is refused by name.
TEST(RadioMapInTheSiteMap, TheMapBuildsTheModelAndTheFiltersUseIt) {
  auto plain = SquareMap();
  auto rm = RadioMap::FromSamples(*plain, GridSamples(*plain, 2.0, 9, 9));
  ASSERT_TRUE(rm.ok());
  SiteMapSpec spec = plain->spec();
  spec.radio_map = rm->ToSpec(*plain, 2.0);
  EXPECT_EQ(spec.radio_map->nodes.size(), 81u);
  EXPECT_EQ(spec.radio_map->ReadingCount(), 81u * 4);
  auto with = SiteMap::Create(spec);
  ASSERT_TRUE(with.ok()) << with.status().ToString();
  ASSERT_NE((*with)->radio_map(), nullptr);
  EXPECT_EQ(plain->radio_map(), nullptr);
  auto direct = RadioMapModel::Create(*plain, *spec.radio_map);
  ASSERT_TRUE(direct.ok());
  for (const Vec2& p : {Vec2(5.3, 7.9), Vec2(12.1, 3.3), Vec2(-1.0, 4.0)})
    for (ApIndex i = 0; i < 4; ++i) EXPECT_EQ((*with)->radio_map()->h(i, p), (*direct)->h(i, p));
  for (const char* kind : {"pf_wifi", "ekf_wifi_bias"}) {
    SCOPED_TRACE(kind);
    DeviceConfig cfg;
    cfg.filter.kind = kind;
    cfg.filter.particles = 100;
    cfg.filter.wifi_use_radio_map = true;
    auto none = MakeEstimator(cfg, plain);
    ASSERT_FALSE(none.ok());
    EXPECT_EQ(none.status().code(), StatusCode::kFailedPrecondition);
    EXPECT_NE(none.status().message().find("the site map has no radio map"), std::string::npos) << none.status().message();
    auto ok = MakeEstimator(cfg, *with);
    EXPECT_TRUE(ok.ok()) << ok.status().ToString();
  }
}

TEST(RadioMapInTheSiteMap, BadRadioMapsAreRefusedNamingTheNode) {
  auto plain = SquareMap();
  auto rm = RadioMap::FromSamples(*plain, GridSamples(*plain, 2.0, 3, 3));
  ASSERT_TRUE(rm.ok());
  const RadioMapSpec good = rm->ToSpec(*plain, 2.0);
  struct Bad {
    std::function<void(RadioMapSpec*)> edit;
    StatusCode code;
    std::string message;
  };
  const std::vector<Bad> bad = {
      {[](RadioMapSpec* r) { r->pitch = 0; }, StatusCode::kInvalidArgument, "radio_map.pitch must be > 0"},
      {[](RadioMapSpec* r) { r->pitch = 3; }, StatusCode::kInvalidArgument, "radio_map.nodes[1]: position (3, 1) is not on the 3 m grid"},
      {[](RadioMapSpec* r) { r->nodes[4].readings[2].ap_id = "zz"; }, StatusCode::kInvalidArgument,
       "radio_map.nodes[4].readings[2]: unknown access point 'zz'"},
      {[](RadioMapSpec* r) { r->nodes[4].readings[2].ap_id = "a"; }, StatusCode::kInvalidArgument,
       "radio_map.nodes[4].readings[2]: access point 'a' twice in the node"},
      {[](RadioMapSpec* r) { r->nodes[5].pos = r->nodes[0].pos; }, StatusCode::kInvalidArgument,
       "radio_map.nodes[5]: the same grid node as radio_map.nodes[0]"},
      {[](RadioMapSpec* r) { r->nodes[2].readings[0].count = 0; }, StatusCode::kInvalidArgument,
       "radio_map.nodes[2].readings[0]: count must be >= 1"},
      {[](RadioMapSpec* r) { r->nodes[2].readings[1].var_db2 = -1; }, StatusCode::kInvalidArgument,
       "radio_map.nodes[2].readings[1]: variance_db2 must be in [0, 1e4]"},
      {[](RadioMapSpec* r) { r->nodes[2].readings[1].mean_dbm = std::nan(""); }, StatusCode::kInvalidArgument,
       "radio_map.nodes[2].readings[1]: mean_dbm must be finite"},
      {[](RadioMapSpec* r) { r->nodes[3].pos.x() = std::numeric_limits<double>::infinity(); },
       StatusCode::kInvalidArgument, "radio_map.nodes[3]: position must be finite"},
      {[](RadioMapSpec* r) { r->nodes.resize(2); }, StatusCode::kFailedPrecondition, "at least 2 x 2 grid nodes"},
      {[](RadioMapSpec* r) { r->nodes.clear(); }, StatusCode::kFailedPrecondition, "at least 2 x 2 grid nodes"},
      {[](RadioMapSpec* r) { r->pitch = 1e-3; }, StatusCode::kResourceExhausted, "exceeds 4000000 values"},
      {[](RadioMapSpec* r) { r->nodes[8].pos = Vec2(4e5, 4e5); }, StatusCode::kResourceExhausted, "exceeds"},
  };
  for (size_t k = 0; k < bad.size(); ++k) {
    SCOPED_TRACE(k);
    SiteMapSpec spec = plain->spec();
    spec.radio_map = good;
    bad[k].edit(&*spec.radio_map);
    auto m = SiteMap::Create(spec);
    ASSERT_FALSE(m.ok());
    EXPECT_EQ(m.status().code(), bad[k].code) << m.status().ToString();
    EXPECT_NE(m.status().message().find(bad[k].message), std::string::npos) << m.status().message();
  }
  SiteMapSpec spec = plain->spec();
  spec.radio_map = good;
  EXPECT_TRUE(SiteMap::Create(spec).ok());
}

// The variogram fit finds the correlated share and the correlation length of the simulated
// field (σ_s² = 16 of 16 + 2.25 + 4 dB², L = 5 m) from one survey, within what one site allows.
TEST(ShadowingFit, RecoversTheSimulatedFieldFromASurvey) {
  Scenario sc = Load("wifi_room_static");
  auto survey = sim::SimulateSurvey(sc, 1);
  ASSERT_TRUE(survey.ok());
  auto map = SiteMap::Create(sc.map);
  ASSERT_TRUE(map.ok());
  std::vector<RssiSample> s;
  for (const auto& r : *survey) s.push_back({r.pos, r.ap_id, r.rssi_dbm});
  auto fit = FitShadowing(**map, s);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  EXPECT_GT(fit->fraction, 0.5);
  EXPECT_LT(fit->fraction, 0.95);
  EXPECT_GT(fit->corr_m, 2.0);
  EXPECT_LT(fit->corr_m, 12.0);
}

// The consistency target on rooms with correlated shadowing (locsim static; 20 fixed
// cases here, 100 in docs/accuracy.md): the bias states keep the truth inside the 95% ellipse
// far more often than the faithful filter, whose covariance believes 60 correlated scans are
// independent.
TEST(StaticRoom, BiasStatesAreConsistentWhereThePapersFilterIsNot) {
  Scenario sc = Load("wifi_room_static");
  sim::StaticEvalOptions o;
  o.specs = {"ekf_wifi", "ekf_wifi_bias"};
  o.runs = 20;
  o.seed = 1;
  o.threads = 2;
  auto ev = sim::EvaluateStatic(sc, o);
  ASSERT_TRUE(ev.ok()) << ev.status().ToString();
  ASSERT_EQ(ev->methods.size(), 4u);
  EXPECT_EQ(ev->methods[0].scored, 20);
  EXPECT_EQ(ev->methods[1].scored, 20);
  EXPECT_LE(ev->methods[0].contained, 0.5);                             // ekf_wifi
  EXPECT_GE(ev->methods[1].contained, ev->methods[0].contained + 0.25);  // ekf_wifi_bias
  EXPECT_GT(ev->ignored_per_case, 0);                                    // foreign APs, counted
}

// The target (a static device after 60 s at least as accurate as WKNN on the same
// survey, and its 95% ellipse holding the truth in >= 90% of the cases) is met by
// pf_wifi:radio_map with its motion modes and asserted, on the same 20 cases, by
// PfWifiStaticRoom.OnTheRadioMapItIsAtLeastAsAccurateAsWknnAndConsistent (pf_wifi_test.cc); the
// disabled target test that stood here until then is gone (it ran the same cases).

}  // namespace
}  // namespace locd
