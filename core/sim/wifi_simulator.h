// WifiSimulator: Wi-Fi RSSI scans from the log-distance model of paper 2, eq. 4 (through
// core/models/rssi_model.h), with Gaussian shadowing, a receiver sensitivity, lost scans and
// APs missing from a scan. The map's A_i and n are taken as the truth.
//
// Optional ("realistic radio", issue 9 §3; each draws from its own random stream, so a
// scenario that does not ask for it produces exactly the log it produced before):
//   RSSI_i(p, t) = A_i - 10 n_i log10(|p - X_i(t)|)      eq. 4, X_i(t): true AP position
//                  + s_i(p)                               spatial field, ShadowingField (S1-S3)
//                  + e_i(t)                               temporal AR(1):
//                      e_i(t_k) = a e_i(t_{k-1}) + sqrt(1 - a²) σ_t w,  a = exp(-Δt/τ)   (S4)
//                      e_i(t_0) ~ N(0, σ_t²)
//                  + σ_w w'                               white part (shadowing_db)
//                  + o                                    multipath spike: ±U[min, max] with
//                                                         probability p_o, else 0
//   and readings of foreign APs (ids "foreign-NN", not in the map).
// X_i(t) differs from the map's position after a "moved_aps" entry's time.
//
// Streams (SimRng::ForStream with the run's seed): "wifi" (white noise, misses: unchanged),
// "wifi_field" (the spatial fields: shared by the run and by a survey of the same seed),
// "wifi_temporal", "wifi_foreign", "wifi_outlier"; a survey uses "survey_*" for all but the
// field.
//
// Thread safety: not thread-safe (owns its RNGs).
#pragma once

#include <memory>
#include <optional>
#include <vector>

#include "core/common/geometry.h"
#include "core/events/events.h"
#include "core/map/site_map.h"
#include "core/sim/rng.h"
#include "core/sim/scenario.h"
#include "core/sim/shadowing_field.h"

namespace locd::sim {

class WifiSimulator {
 public:
  // The simulator of run `seed` (streams "wifi", "wifi_*").
  static WifiSimulator ForRun(std::shared_ptr<const SiteMap> map, const WifiSimSpec& spec, uint64_t seed);
  // A survey of the same site and seed: the same spatial fields, independent white,
  // temporal and outlier noise (streams "survey_*"), no foreign APs.
  static WifiSimulator ForSurvey(std::shared_ptr<const SiteMap> map, const WifiSimSpec& spec, uint64_t seed);

  // One scan at true position p and time t (s); readings in map order, then foreign APs.
  // Empty if the scan is lost or nothing is heard.
  WifiScanEvent Scan(const Vec2& p, double t);

  // Shadowing std used for access point `ap` (dB): the white part.
  double ShadowingDb(const AccessPoint& ap) const;

  // The spatial field (nullopt unless correlated shadowing is on).
  const std::optional<ShadowingField>& field() const { return field_; }

 private:
  WifiSimulator(std::shared_ptr<const SiteMap> map, const WifiSimSpec& spec, uint64_t seed, bool survey);

  std::shared_ptr<const SiteMap> map_;
  WifiSimSpec spec_;
  SimRng rng_, temporal_rng_, foreign_rng_, outlier_rng_;
  bool survey_;
  std::optional<ShadowingField> field_;
  std::vector<double> temporal_;       // e_i of the last scan
  double temporal_t_;                  // its time; NaN before the first scan
  std::vector<std::optional<size_t>> moved_;  // per AP: index into spec_.moved_aps
};

}  // namespace locd::sim
