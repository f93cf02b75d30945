// InnovationMonitor: divergence detection from the innovations of RFID read cycles, shared by
// every RFID filter kind (Kalman filters on (x, P), the particle filter on its moments).
//
// Statistic. A read of tag i says g(z_i) <= 0 (the tag is inside the detection area A). At the
// prior estimate (x, P), before the read cycle's update, its squared normalized violation is
//   d2_i = max(0, g(z^_i))^2 / (G P G^T + V R_i V^T)      (G, V as in the CEKF, eqs. 15-16)
// For a consistent filter g(z^_i) ~ g(z_i) + G (x^ - x) with g(z_i) <= 0, so d2_i is
// stochastically smaller than chi2(1). The monitor keeps the last kWindow values (a windowed
// NIS) and declares the filter inconsistent when the window is full, holds reads of at least
// two distinct tags, and its mean exceeds kMeanThreshold. The terms of one pass over a tag are
// strongly correlated (the same error read ~10 times), so the mean of a full window behaves
// like a single chi2(1) draw in the worst case: P(chi2(1) > 100) ~ 1e-23 for a consistent
// filter, while a filter 0.5 m off with a few-cm covariance gives d2 ~ 10^2..10^4.
// Over-confident but not lost filters (the faithful CEKF's NEES ~ 100 on reader 2) stay mostly
// below the threshold; their count of detections is reported in the figures.
//
// Thread safety: not thread-safe; owned by one filter.
#pragma once

#include <array>
#include <cstdint>
#include <string>

#include "core/common/geometry.h"
#include "core/events/events.h"
#include "core/filters/global_localization.h"
#include "core/map/site_map.h"
#include "core/models/detection_region.h"

namespace locd {

class ByteReader;
class ByteWriter;

class InnovationMonitor {
 public:
  static constexpr int kWindow = 16;
  static constexpr double kMeanThreshold = 100.0;

  // Adds the d2 of every read tag of z at the prior (x, P) (noise R plus each tag's placement
  // variance); once the window says "inconsistent" (see above) inconsistent() stays true until
  // Recovered() or Reset().
  void Observe(const RfidScan& z, const Vec3& x, const Mat3& P, const SiteMap& map, const DetectionRegion& region,
               const Mat2& R);

  // True iff the filter was found inconsistent and has not been re-initialized since; the
  // filter then reports status `diverged` with reason().
  bool inconsistent() const { return inconsistent_; }
  // "diverged: read tags inconsistent with the estimate (windowed NIS mean 412.3 over 16
  // reads > 100); re-localizing at the next two-tag fix".
  std::string reason() const;

  // The filter (re)starts tracking from two-tag fix `fix`: after a detection (recovered =
  // true: counts a recovery) or for another reason (initial localization). Clears the flag
  // and the window; returns the filter's new reason, "tracking since global localization from
  // tags 'a' and 'b'" [+ " (re-localized after the innovations showed a divergence)"].
  std::string StartTracking(const GlobalLocalization::Result& fix, const SiteMap& map, bool recovered);
  // Forgets the window and the flag (tracking restarted for another reason: SetPose, global
  // localization); the counters are kept.
  void Reset();

  int64_t detections() const { return detections_; }
  int64_t recoveries() const { return recoveries_; }

  // Mean d2 of the window (0 when empty) and the number of values in it.
  double mean() const;
  int size() const { return n_; }

  // Snapshot: n (u32), head (u32), kWindow x {d2 f64, tag u32}, inconsistent (bool), mean at
  // detection (f64), detections, recoveries (2 i64). LoadState fails `r` (and returns false,
  // *this unchanged) on bad counts, indices or values.
  void SaveState(ByteWriter& w) const;
  bool LoadState(ByteReader& r, size_t num_tags);

 private:
  std::array<double, kWindow> d2_{};
  std::array<TagIndex, kWindow> tag_{};
  int n_ = 0;     // values in the window (<= kWindow)
  int head_ = 0;  // next slot to write
  bool inconsistent_ = false;
  double mean_at_detection_ = 0;
  int64_t detections_ = 0;
  int64_t recoveries_ = 0;
};

}  // namespace locd
