// RadioMapModel: a fingerprint measurement model (issue 9 §3) beside the path-loss model of
// eq. 4: per access point a mean and variance field over the site, from survey samples on a
// regular grid, interpolated bilinearly.
//
//   nodes   g_ab = origin + (a, b) pitch,  a < nx, b < ny
//   mean    m_i(g_ab) = mean RSSI of the survey scans at g_ab that heard AP i; where it was not
//           heard (or no survey point): h_i(g_ab) of the calibrated path-loss model (eq. 4)
//   h_i(p)  = Σ_{corners} w_c m_i(g_c), bilinear weights of p in its cell (outside the grid:
//           the border cell's bilinear form, i.e. linear extrapolation)                   (R1)
//   ∇h_i(p) = the derivative of (R1) (piecewise constant in u, v; exact, tests use finite
//           differences)                                                                  (R2)
//   noise   white:  s²_w,i = pooled within-node variance of AP i's scans                   (R3)
//           correlated (the error of the map itself, held for the filter's bias state):
//             s²_c,i = s²_I,i + s²_w,i / n̄_i, with the interpolation error estimated by
//             leave-one-out along x, d = m(g_ab) - (m(g_a-1,b) + m(g_a+1,b)) / 2,
//             s²_I,i = max(0, mean d² - 1.5 s²_w,i / n̄_i)   (the midpoint of a 2-pitch span:
//             an upper bound for a pitch-spaced grid)                                      (R4)
//
// Thread safety: immutable after FromRadioMap; safe to share.
#pragma once

#include <memory>
#include <vector>

#include "core/common/geometry.h"
#include "core/common/status.h"
#include "core/events/events.h"
#include "core/map/site_map.h"

namespace locd {

class RadioMap;

class RadioMapModel {
 public:
  // Builds the grid from the survey points of `rm` (each must lie on the grid origin + k pitch,
  // origin = their minimum x, y, within 1% of the pitch; others are INVALID_ARGUMENT), with
  // `calibrated`'s path-loss model where a node has no data. FAILED_PRECONDITION for fewer
  // than 2 x 2 nodes.
  static StatusOr<std::shared_ptr<const RadioMapModel>> FromRadioMap(const SiteMap& calibrated, const RadioMap& rm,
                                                                     double pitch);

  double h(ApIndex ap, const Vec2& p) const;  // (R1), dBm
  Vec2 H(ApIndex ap, const Vec2& p) const;    // (R2)
  double white_var(ApIndex ap) const { return white_[ap]; }            // (R3), dB²
  double correlated_var(ApIndex ap) const { return correlated_[ap]; }  // (R4), dB²
  double pitch() const { return pitch_; }
  // The grid's corners: the first node and the last.
  Vec2 lo() const { return origin_; }
  Vec2 hi() const { return origin_ + Vec2(nx_ - 1, ny_ - 1) * pitch_; }
  // The point of the half-pitch lattice over the grid minimizing Σ (z_i - h_i)² / (s²_w,i +
  // s²_c,i) over the readings of `scan` (a maximum-likelihood fingerprint match).
  Vec2 BestMatch(const WifiScan& scan) const;
  size_t access_points() const { return white_.size(); }

 private:
  RadioMapModel() = default;
  // Cell (a, b) and local coordinates (u, v) of p, clamped to the border cells.
  void Locate(const Vec2& p, int* a, int* b, double* u, double* v) const;
  double M(ApIndex ap, int a, int b) const { return mean_[(ap * ny_ + b) * nx_ + a]; }

  Vec2 origin_ = Vec2::Zero();
  double pitch_ = 1;
  int nx_ = 0, ny_ = 0;
  std::vector<double> mean_;        // [(ap * ny + b) * nx + a]
  std::vector<double> white_, correlated_;
};

}  // namespace locd
