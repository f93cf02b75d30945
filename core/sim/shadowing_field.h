// ShadowingField: spatially correlated log-normal shadowing, one random field per access
// point (issue 9 §3, "Wi-Fi that survives real radio").
//
// Model (Gudmundson, "Correlation model for shadow fading in mobile radio systems",
// Electronics Letters 27(23), 1991): the shadowing s_i(p) of AP i is a zero-mean stationary
// Gaussian field with the exponential covariance
//   E[s_i(p) s_i(q)] = σ_s² exp(-|p - q| / L)                                     (S1)
// (L = correlation length: the distance over which the correlation falls to 1/e).
// Fields of different APs are independent.
//
// Sampling: sum of sinusoids (spectral method, Shinozuka & Deodatis 1991):
//   s_i(p) = σ_s sqrt(2/M) Σ_{m=1..M} cos(k_im · p + φ_im)                          (S2)
// with φ_im ~ U[0, 2π) and wave vectors k_im drawn from the normalized spectral density of
// (S1). The characteristic function of k is then E[cos(k·r)] = exp(-|r|/L), so (S2) has
// exactly the covariance (S1) for every M; its marginal tends to the Gaussian as M grows
// (M = 256 by default). The spectral density of exp(-|r|/L) in 2-D is the bivariate Cauchy
// (multivariate t with one degree of freedom, scale 1/L):
//   k = z / (L |u|),  z ~ N(0, I_2),  u ~ N(0, 1)                                 (S3)
// A field is deterministic for its seed, exact at every point (no grid, no interpolation
// error) and costs M cosines per AP and evaluation.
//
// Thread safety: immutable after construction; safe to share.
#pragma once

#include <cstddef>
#include <vector>

#include "core/common/geometry.h"
#include "core/sim/rng.h"

namespace locd::sim {

class ShadowingField {
 public:
  static constexpr int kDefaultComponents = 256;

  // Draws n_fields independent fields with std sigma_db (dB) and correlation length
  // correlation_m (m, > 0) from `rng`, `components` sinusoids each.
  ShadowingField(size_t n_fields, double sigma_db, double correlation_m, int components, SimRng rng);

  // s_i(p), dB (eq. S2).
  double At(size_t field, const Vec2& p) const;

  size_t fields() const { return phase_.size() / static_cast<size_t>(m_ > 0 ? m_ : 1); }
  double sigma_db() const { return sigma_; }
  double correlation_m() const { return length_; }

 private:
  double sigma_, length_;
  int m_;
  double amp_;                // σ_s sqrt(2/M)
  std::vector<Vec2> k_;       // [field * M + m]
  std::vector<double> phase_;
};

}  // namespace locd::sim
