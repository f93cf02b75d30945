#include "core/sim/wifi_simulator.h"

#include <cmath>
#include <cstdio>
#include <limits>

#include "core/models/rssi_model.h"

namespace locd::sim {
namespace {

std::string ForeignId(int j) {
  char buf[24];
  std::snprintf(buf, sizeof buf, "foreign-%02d", j);
  return buf;
}

}  // namespace

WifiSimulator WifiSimulator::ForRun(std::shared_ptr<const SiteMap> map, const WifiSimSpec& spec, uint64_t seed) {
  return WifiSimulator(std::move(map), spec, seed, false);
}

WifiSimulator WifiSimulator::ForSurvey(std::shared_ptr<const SiteMap> map, const WifiSimSpec& spec,
                                       uint64_t seed) {
  return WifiSimulator(std::move(map), spec, seed, true);
}

WifiSimulator::WifiSimulator(std::shared_ptr<const SiteMap> map, const WifiSimSpec& spec, uint64_t seed,
                             bool survey)
    : map_(std::move(map)),
      spec_(spec),
      rng_(SimRng::ForStream(seed, survey ? "survey_wifi" : "wifi")),
      temporal_rng_(SimRng::ForStream(seed, survey ? "survey_temporal" : "wifi_temporal")),
      foreign_rng_(SimRng::ForStream(seed, "wifi_foreign")),
      outlier_rng_(SimRng::ForStream(seed, survey ? "survey_outlier" : "wifi_outlier")),
      survey_(survey),
      temporal_(map_->access_points().size(), 0.0),
      temporal_t_(std::numeric_limits<double>::quiet_NaN()),
      moved_(map_->access_points().size()) {
  const auto& c = spec_.correlated;
  if (c.enabled)
    field_.emplace(map_->access_points().size(), c.sigma_db, c.correlation_m, c.components,
                   SimRng::ForStream(seed, "wifi_field"));
  for (size_t m = 0; m < spec_.moved_aps.size(); ++m)
    for (size_t i = 0; i < map_->access_points().size(); ++i)
      if (map_->access_points()[i].id == spec_.moved_aps[m].id) moved_[i] = m;
}

double WifiSimulator::ShadowingDb(const AccessPoint& ap) const {
  return spec_.shadowing_db >= 0 ? spec_.shadowing_db : std::sqrt(ap.r_db2);
}

WifiScanEvent WifiSimulator::Scan(const Vec2& p, double t) {
  WifiScanEvent scan;
  const auto& aps = map_->access_points();
  // Temporal AR(1) part, eq. S4: advanced for every AP at every scan.
  const auto& c = spec_.correlated;
  if (c.enabled && c.temporal_sigma_db > 0) {
    const bool first = std::isnan(temporal_t_);
    const double a = first ? 0.0 : std::exp(-(t - temporal_t_) / c.temporal_tau_s);
    const double b = std::sqrt(std::max(0.0, 1.0 - a * a)) * c.temporal_sigma_db;
    for (double& e : temporal_) e = a * e + b * temporal_rng_.Gaussian();
    temporal_t_ = t;
  }
  // Draw every random number of the scan whatever the outcome, so that one AP's outcome does
  // not shift the random stream of the others.
  const bool lost = rng_.Bernoulli(spec_.scan_miss_probability);
  for (size_t i = 0; i < aps.size(); ++i) {
    const AccessPoint& ap = aps[i];
    double rssi;
    if (moved_[i] && t >= spec_.moved_aps[*moved_[i]].at_s) {
      AccessPoint truth = ap;
      truth.pos = spec_.moved_aps[*moved_[i]].pos;
      rssi = RssiModel::h(truth, p);
    } else {
      rssi = RssiModel::h(ap, p);
    }
    rssi += ShadowingDb(ap) * rng_.Gaussian();
    const bool missed = rng_.Bernoulli(spec_.ap_miss_probability);
    if (field_) rssi += field_->At(i, p) + temporal_[i];
    if (spec_.outliers.probability > 0) {
      const bool spike = outlier_rng_.Bernoulli(spec_.outliers.probability);
      const double mag = outlier_rng_.Uniform(spec_.outliers.min_db, spec_.outliers.max_db);
      const bool up = outlier_rng_.Bernoulli(0.5);
      if (spike) rssi += up ? mag : -mag;
    }
    if (spec_.quantize_db > 0) rssi = spec_.quantize_db * std::round(rssi / spec_.quantize_db);
    if (lost || missed || rssi < spec_.min_rssi_dbm) continue;
    scan.readings.push_back({ap.id, rssi});
  }
  if (!survey_) {
    for (int j = 0; j < spec_.foreign.count; ++j) {
      const bool heard = foreign_rng_.Bernoulli(spec_.foreign.probability);
      double rssi = foreign_rng_.Uniform(spec_.foreign.rssi_min_dbm, spec_.foreign.rssi_max_dbm);
      if (spec_.quantize_db > 0) rssi = spec_.quantize_db * std::round(rssi / spec_.quantize_db);
      if (!lost && heard && rssi >= spec_.min_rssi_dbm) scan.readings.push_back({ForeignId(j), rssi});
    }
  }
  return scan;
}

}  // namespace locd::sim
