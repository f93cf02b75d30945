#include "core/sim/shadowing_field.h"

#include <cmath>
#include <numbers>

namespace locd::sim {

ShadowingField::ShadowingField(size_t n_fields, double sigma_db, double correlation_m, int components,
                               SimRng rng)
    : sigma_(sigma_db),
      length_(correlation_m),
      m_(components),
      amp_(sigma_db * std::sqrt(2.0 / components)) {
  const size_t n = n_fields * static_cast<size_t>(components);
  k_.reserve(n);
  phase_.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    const double zx = rng.Gaussian(), zy = rng.Gaussian();
    double u = std::fabs(rng.Gaussian());
    if (u < 1e-12) u = 1e-12;  // |k| bounded (a wave of < 1e-12 L wavelength is white anyway)
    k_.emplace_back(zx / (correlation_m * u), zy / (correlation_m * u));  // eq. S3
    phase_.push_back(2.0 * std::numbers::pi * rng.Uniform());
  }
}

double ShadowingField::At(size_t field, const Vec2& p) const {
  const size_t base = field * static_cast<size_t>(m_);
  double s = 0;
  for (int m = 0; m < m_; ++m) s += std::cos(k_[base + m].dot(p) + phase_[base + m]);  // eq. S2
  return amp_ * s;
}

}  // namespace locd::sim
