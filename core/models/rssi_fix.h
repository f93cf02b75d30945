// The position fix from one set of Wi-Fi readings (paper 2's initialization, section 3; not an
// EKF update): the weighted least-squares position on eq. 4,
//
//   p* = argmin_p  sum_i (RSSI_i - h_i(p))^2 / R_i          h_i: RssiModel::h (eq. 4)
//   cov(p*) = (J^T R^-1 J)^-1 at p*                           J_i = RssiModel::H (dh_i/dp)
//
// by Levenberg-Marquardt (Nielsen's damping update) from two starting points, the AP
// centroid weighted by 1/d^2 (d from inverting eq. 4) and a linear trilateration on those d.
// Used by EkfWifi (initialization and re-initialization from scans) and, through it, by the
// other Wi-Fi filters. Stateless; thread-safe.
#pragma once

#include <vector>

#include "core/common/geometry.h"
#include "core/common/status.h"
#include "core/events/events.h"
#include "core/map/site_map.h"

namespace locd {

inline constexpr int kRssiFixMaxIterations = 100;
inline constexpr double kRssiFixMaxStd = 30.0;  // m: a fix less certain than this is refused

struct RssiFix {
  Vec2 p = Vec2::Zero();
  Mat2 cov = Mat2::Zero();
  int iterations = 0;
};

// INVALID_ARGUMENT for an AP index outside `map` or a non-finite RSSI; FAILED_PRECONDITION when
// fewer than 3 distinct APs were heard, LM did not converge, the fix is ill-conditioned
// (collinear APs) or its std exceeds kRssiFixMaxStd.
StatusOr<RssiFix> SolveRssiFix(const SiteMap& map, const std::vector<WifiReading>& readings);

}  // namespace locd
