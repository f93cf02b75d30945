// Fingerprinting (issue 9 §3): a radio map from survey samples and the WKNN baseline.
//
// RadioMap: the survey's points (samples at exactly the same position form one point), and
// per point and access point the mean and variance of the RSSI of the scans that heard it.
//
// WKNN (weighted k nearest neighbours; Bahl & Padmanabhan, RADAR, INFOCOM 2000, with the
// usual inverse-distance weights): for a query vector q (mean RSSI per AP of the scans to
// locate; APs not heard are absent) and a survey point j with means m_j,
//   D_j = sqrt( Σ_{i ∈ heard by q or j} (q_i - m_ji)² ),   a value not heard = kFloorDbm   (W1)
//   p̂ = Σ_{j ∈ k nearest} w_j p_j / Σ w_j,   w_j = 1 / (D_j + ε), ε = 1e-6 dB            (W2)
//
// Thread safety: immutable after FromSamples; safe to share.
#pragma once

#include <cmath>
#include <limits>
#include <vector>

#include "core/calib/rssi_calibration.h"
#include "core/common/geometry.h"
#include "core/common/status.h"
#include "core/map/site_map.h"

namespace locd {

class RadioMap {
 public:
  static constexpr double kFloorDbm = -100.0;  // RSSI of an AP not heard, in (W1)
  static constexpr double kNotHeard = std::numeric_limits<double>::quiet_NaN();

  struct Point {
    Vec2 pos;
    std::vector<double> mean;  // per AP index of the map; NaN: never heard here
    std::vector<double> var;   // sample variance (0 with one scan); NaN: never heard
    std::vector<int> count;    // scans that heard the AP here
  };

  // Groups `samples` by position. Samples of APs not in `map` are skipped (counted in
  // skipped()). INVALID_ARGUMENT for a non-finite sample; FAILED_PRECONDITION with no sample
  // of a map AP.
  static StatusOr<RadioMap> FromSamples(const SiteMap& map, const std::vector<RssiSample>& samples);

  // (W1)-(W2) for `query` (per AP index of the map, NaN: not heard). FAILED_PRECONDITION
  // when the query heard no AP; INVALID_ARGUMENT for a query of the wrong size or k < 1.
  StatusOr<Vec2> Wknn(const std::vector<double>& query, int k = 4) const;

  // The survey as the map's radio map on a `pitch` grid (SiteMapSpec::radio_map), points in
  // order, per point the access points heard there in the map's order. `map` must be the map
  // FromSamples was given (or one with the same access points).
  RadioMapSpec ToSpec(const SiteMap& map, double pitch) const;

  const std::vector<Point>& points() const { return points_; }
  size_t skipped() const { return skipped_; }

 private:
  std::vector<Point> points_;
  size_t n_aps_ = 0;
  size_t skipped_ = 0;
};

// Sets spec->radio_map to the radio map of `samples` on a `pitch` grid over the spec's access
// points as they are (calibrate them first: a node where an AP was not heard uses its path
// loss) — what CalibrateRssi radio_map_pitch, `locsim calibrate --radio-map-out` and tests do.
// The map with it is validated by SiteMap::Create when it is built. `skipped`: the samples of
// APs not in the spec. Errors: those of SiteMap::Create (the spec without its radio map) and of
// FromSamples.
Status AddRadioMap(const std::vector<RssiSample>& samples, double pitch, SiteMapSpec* spec, size_t* skipped = nullptr);

}  // namespace locd
