// Gaussian fit of a quantized RFID measurement (paper 1, section IV-B; Curry's Gaussian-fit
// algorithm): a detection says only "z is in A", which the QEKF replaces by the first two
// moments of a uniform distribution over the detection area A,
//
//   mu = E(z | z in A),  Sigma = cov(z | z in A),
//
// used in eqs. 10-11. The moments are computed once, at construction, by numerical
// integration: 4096 columns across A's bounding box along the antenna x axis (cosine-spaced,
// i.e. a midpoint rule after x = -b cos(pi s)), each column's extent in y taken exactly from
// DetectionRegion::Chord (so any convex shape with a chord function works). For the disk the closed form is mu = 0, Sigma = r^2/4 I; for
// a w x h rectangle mu = 0, Sigma = diag(w^2/12, h^2/12) (tests compare against these).
//
// The fit depends on the shape and size of A only (it is in the antenna frame), and costs
// ~0.1 ms (4096 chords); Of() memoizes it per (shape, r, w, h) for the process, so building
// 10,000 estimators of one reader type (a restart) computes it once. Of() returns exactly the
// constructor's values.
//
// Thread safety: immutable after construction; safe to share. Of() is thread-safe.
#pragma once

#include "core/common/geometry.h"
#include "core/models/detection_region.h"

namespace locd {

class QuantizedFit {
 public:
  explicit QuantizedFit(const DetectionRegion& region);
  // The fit of `region`, memoized (bounded cache; computed anew past it).
  static QuantizedFit Of(const DetectionRegion& region);

  const Vec2& mu() const { return mu_; }
  const Mat2& Sigma() const { return Sigma_; }
  double area() const { return area_; }

 private:
  // Constant after construction.
  Vec2 mu_ = Vec2::Zero();
  Mat2 Sigma_ = Mat2::Zero();
  double area_ = 0;
};

}  // namespace locd
