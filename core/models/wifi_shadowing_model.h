// The Wi-Fi measurement model of the shadowing-aware filters (ekf_wifi_bias, pf_wifi; issue 9
// §3, equations in docs/accuracy.md "Wi-Fi that survives real radio"): a reading of access
// point i at position r is
//
//   RSSI_i = h_i(r) + b_i + v_i,   v_i ~ N(0, WhiteVar(i)),  b_i ~ N(0, BiasVar(i))     (B1, B2)
//
// with h_i the path-loss model of eq. 4 (WhiteVar = (1 - f) R_i, BiasVar = f R_i, f the
// correlated fraction, R_i the map's r_db2) or, with a radio map, the fingerprint model
// (R1)-(R2) (WhiteVar = (R3), BiasVar = (R4)); b_i follows the Gauss-Markov process (B3)
// along the path, b_k = ρ b_{k-1} + w, ρ = Correlation(|Δr|, Δt, L, τ).
//
// A view: the owner keeps the map and the radio map alive. Thread safety: immutable.
#pragma once

#include <cmath>

#include "core/common/geometry.h"
#include "core/map/site_map.h"
#include "core/models/radio_map_model.h"
#include "core/models/rssi_model.h"

namespace locd {

struct WifiShadowingModel {
  const SiteMap* map = nullptr;
  double bias_fraction = 0.8;                       // f, [0, 1)
  const RadioMapModel* radio_map = nullptr;         // null: path loss (eq. 4)

  double BiasVar(ApIndex ap) const {  // (B2) / (R4), dB²
    return radio_map ? radio_map->correlated_var(ap) : bias_fraction * map->access_point(ap).r_db2;
  }
  double WhiteVar(ApIndex ap) const {  // (B1) / (R3), dB²
    return radio_map ? radio_map->white_var(ap) : (1.0 - bias_fraction) * map->access_point(ap).r_db2;
  }
  double h(ApIndex ap, const Vec2& p) const {  // eq. 4 / (R1), dBm
    return radio_map ? radio_map->h(ap, p) : RssiModel::h(map->access_point(ap), p);
  }
  Vec2 H(ApIndex ap, const Vec2& p) const {  // eq. 13 corrected (seeds' errata) / (R2)
    return radio_map ? radio_map->H(ap, p) : RssiModel::H(map->access_point(ap), p);
  }
  // ρ of (B3) for a displacement d (m) over dt (s); dt / inf = 0.
  static double Correlation(double d, double dt, double corr_m, double tau_s) {
    return std::exp(-d / corr_m - dt / tau_s);
  }
};

}  // namespace locd
