// RadioMapModel: a fingerprint measurement model (issue 9 §3) beside the path-loss model of
// eq. 4: per access point a mean and variance field over the site, from survey samples on a
// regular grid, interpolated bilinearly.
//
//   nodes   g_ab = origin + (a, b) pitch,  a < nx, b < ny
//   mean    m_i(g_ab) = mean RSSI of the survey scans at g_ab that heard AP i; where it was not
//           heard (or no survey point): h_i(g_ab) of the calibrated path-loss model (eq. 4)
//   h_i(p)  = Σ_{corners} w_c m_i(g_c), bilinear weights of p in its cell; outside the grid,
//           with q = p clamped to the grid's rectangle (its nearest point on the grid):
//           h_i(p) = h_i(q) + hpl_i(p) - hpl_i(q), the survey's value at the border carried on
//           by the calibrated path-loss model hpl_i (eq. 4): continuous at the border, and off
//           by no more than the map's own error at the border however far the device goes
//           (the bilinear form extrapolated grows quadratically beyond a corner: tens of dB
//           within a few pitches)                                                          (R1)
//   ∇h_i(p) = the derivative of (R1): inside, the bilinear form's (piecewise constant in u, v);
//           outside, D ∇grid(q) + ∇hpl(p) - D ∇hpl(q), D = diag(1 if that coordinate is not
//           clamped, else 0) (exact; tests use finite differences)                       (R2)
//   noise   white:  s²_w,i = pooled within-node variance of AP i's scans                   (R3)
//           correlated (the error of the map itself, held for the filter's bias state):
//             s²_c,i = s²_I,i + s²_w,i / n̄_i, with the interpolation error estimated by
//             leave-one-out along x, d = m(g_ab) - (m(g_a-1,b) + m(g_a+1,b)) / 2,
//             s²_I,i = max(0, mean d² - 1.5 s²_w,i / n̄_i)   (the midpoint of a 2-pitch span:
//             an upper bound for a pitch-spaced grid)                                      (R4)
//
// Thread safety: immutable after Create; safe to share.
#pragma once

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/geometry.h"
#include "core/common/status.h"
#include "core/events/events.h"
#include "core/map/site_map.h"

namespace locd {

class RadioMapModel {
 public:
  // Builds the grid from the survey nodes of `spec` (each on the grid origin + k pitch, origin =
  // their minimum x, y, within 1% of the pitch; one node per grid point; readings of access
  // points of `calibrated`, once per node), with `calibrated`'s path-loss model where a node
  // has no data. Errors name the node and reading ("radio_map.nodes[3].readings[1]: unknown
  // access point 'ap9'"); FAILED_PRECONDITION for fewer than 2 x 2 nodes; RESOURCE_EXHAUSTED
  // past SiteMap::kMaxRadioMapReadings or kMaxRadioMapCells. SiteMap::Create calls it with the
  // map being built; offline code builds a RadioMapSpec (RadioMap::ToSpec) and puts it in the
  // map's spec.
  static StatusOr<std::shared_ptr<const RadioMapModel>> Create(const SiteMap& calibrated, const RadioMapSpec& spec);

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
  // Cell (a, b) and local coordinates (u, v) in [0, 1] of a point q on the grid's rectangle.
  void Locate(const Vec2& q, int* a, int* b, double* u, double* v) const;
  double Bilinear(ApIndex ap, const Vec2& q) const;
  Vec2 BilinearGradient(ApIndex ap, const Vec2& q) const;
  double M(ApIndex ap, int a, int b) const { return mean_[(ap * ny_ + b) * nx_ + a]; }

  Vec2 origin_ = Vec2::Zero();
  double pitch_ = 1;
  int nx_ = 0, ny_ = 0;
  std::vector<double> mean_;        // [(ap * ny + b) * nx + a]
  std::vector<double> white_, correlated_;
  std::vector<AccessPoint> aps_;  // the calibrated path-loss models (outside the grid)
};

// The error of a filter asked for the radio map model over a map that has none.
inline std::string NoRadioMap(std::string_view kind) {
  return std::string(kind) +
         ":radio_map: the site map has no radio map (SiteMap.radio_map: put one in the map with ReplaceSiteMap, or "
         "build it from survey samples with CalibrateRssi radio_map_pitch, `locctl calibrate --radio-map-pitch`)";
}

}  // namespace locd
