// Shadowing fit (issue 9 §3): the spatial correlation of the RSSI residuals of a survey,
// from which EkfWifiBias takes its model (FilterConfig::wifi_bias_fraction, wifi_bias_corr_m).
//
// Residuals e = RSSI - h_i(p) (eq. 4 with the calibrated A_i, n of the given map). Empirical
// semivariogram per lag bin b, over pairs of samples of the same AP (Matheron):
//   γ̂(h_b) = 1/(2 N_b) Σ_{pairs in b} (e_a - e_b)²,  h_b = mean lag of the pairs in b     (V1)
// (bin 0: pairs at the same position; then [0, w), [w, 2w), ... up to max_lag), and the
// exponential model that matches eq. S1 plus a nugget (the white part):
//   γ(h) = c0 + c1 (1 - exp(-h / L))                                                    (V2)
// fitted by weighted least squares (weights N_b): for each L of a log-spaced grid c0, c1 >= 0
// are linear, the L of the smallest weighted residual is kept. Then
//   fraction = c1 / (c0 + c1),  corr_m = L.                                             (V3)
//
// Thread safety: pure function.
#pragma once

#include <vector>

#include "core/calib/rssi_calibration.h"
#include "core/common/status.h"
#include "core/map/site_map.h"

namespace locd {

struct ShadowingFit {
  double nugget_db2 = 0;  // c0
  double sill_db2 = 0;    // c1
  double corr_m = 0;      // L
  double fraction = 0;    // c1 / (c0 + c1)
  size_t pairs = 0;       // pairs used
};

// Samples of APs not in `map` are skipped. FAILED_PRECONDITION with fewer than 3 non-empty
// lag bins.
StatusOr<ShadowingFit> FitShadowing(const SiteMap& map, const std::vector<RssiSample>& samples,
                                    double max_lag_m = 30.0, double bin_m = 1.0);

}  // namespace locd
