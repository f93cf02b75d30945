// An absolute pose fix: something outside the device tells where it is, in the site frame, with
// a covariance — a docking station the vehicle is latched into, a fiducial marker seen by a
// camera, a laser localizer's scan match, an operator's confirmation. Position always, heading
// optionally (a marker gives it, a UWB anchor fix does not).
//
// The sensor is registered by this file (the payload, its validation), its entry in the
// event variants (core/events/events.h), its measurement model (core/models/pose_fix_model.h)
// and one converter per wire format (proto/convert, the JSON Lines event log). Every filter
// kind fuses it through its algorithm's generic update (docs/estimators.md, "Absolute pose
// fix").
#pragma once

#include <array>
#include <cstddef>

#include "core/common/status.h"

namespace locd {

struct PoseFix {
  double x = 0, y = 0;      // m, site frame
  bool has_theta = false;
  double theta = 0;         // rad, site frame (wrapped by the filters); only if has_theta
  // Covariance of (x, y[, theta]), row-major 3x3; without a heading only the top-left 2x2 is
  // used (the rest is 0).
  std::array<double, 9> cov{};

  size_t dim() const { return has_theta ? 3 : 2; }
  double Cov(size_t i, size_t j) const { return cov[3 * i + j]; }
};

// Bounds of a fix: position within SiteMap::kMaxCoordinate of the origin, |theta| <= 10 rad,
// covariance finite, symmetric, positive definite, each variance in [kMinFixVariance,
// kMaxFixVariance] (a fix claiming 10 µm is a configuration error; one of 1 km says nothing).
inline constexpr double kMinFixVariance = 1e-10;
inline constexpr double kMaxFixVariance = 1e6;

// Errors name the field: "pose_fix.covariance: not positive definite".
Status ValidatePoseFix(const PoseFix& f);

// Builds a fix from the wire's covariance: 4 entries (2x2, row-major) without a heading, 9
// (3x3) with one; INVALID_ARGUMENT "pose_fix.covariance: 5 entries, 4 (x, y) or 9 (x, y, theta)
// expected" otherwise. The result is validated.
StatusOr<PoseFix> MakePoseFix(double x, double y, const double* theta, const double* cov, size_t n);

}  // namespace locd
