#include "core/events/pose_fix.h"

#include <Eigen/Cholesky>
#include <cmath>
#include <string>

#include "core/common/geometry.h"
#include "core/common/text.h"
#include "core/map/site_map.h"

namespace locd {

Status ValidatePoseFix(const PoseFix& f) {
  auto coord = [](double v, const char* field) {
    if (!std::isfinite(v)) return Status::InvalidArgument(std::string(field) + ": not finite");
    if (std::fabs(v) > SiteMap::kMaxCoordinate)
      return Status::InvalidArgument(std::string(field) + ": |value| " + FormatNumber(v) + " exceeds " +
                                     FormatNumber(SiteMap::kMaxCoordinate) + " m");
    return Status::Ok();
  };
  LOCD_RETURN_IF_ERROR(coord(f.x, "pose_fix.x"));
  LOCD_RETURN_IF_ERROR(coord(f.y, "pose_fix.y"));
  if (f.has_theta) {
    if (!std::isfinite(f.theta)) return Status::InvalidArgument("pose_fix.theta: not finite");
    if (std::fabs(f.theta) > 10.0)
      return Status::InvalidArgument("pose_fix.theta: |value| " + FormatNumber(f.theta) + " exceeds 10 rad");
  }
  const size_t n = f.dim();
  Mat3 C = Mat3::Identity();
  for (size_t i = 0; i < 3; ++i)
    for (size_t j = 0; j < 3; ++j) {
      const double v = f.Cov(i, j);
      if (!std::isfinite(v)) return Status::InvalidArgument("pose_fix.covariance: not finite");
      if (i < n && j < n) {
        C(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = v;
      } else if (v != 0) {
        return Status::InvalidArgument("pose_fix.covariance: entries of the heading without a heading");
      }
    }
  for (size_t i = 0; i < n; ++i) {
    const double v = C(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(i));
    if (!(v >= kMinFixVariance && v <= kMaxFixVariance))
      return Status::InvalidArgument("pose_fix.covariance: variance " + FormatNumber(v) + " of " +
                                     (i == 0 ? "x" : i == 1 ? "y" : "theta") + " outside [" +
                                     FormatNumber(kMinFixVariance) + ", " + FormatNumber(kMaxFixVariance) + "]");
  }
  if (!(C - C.transpose()).isZero(1e-9 * (1.0 + C.cwiseAbs().maxCoeff())))
    return Status::InvalidArgument("pose_fix.covariance: not symmetric");
  Eigen::LLT<Mat3> llt(C);
  if (llt.info() != Eigen::Success) return Status::InvalidArgument("pose_fix.covariance: not positive definite");
  return Status::Ok();
}

StatusOr<PoseFix> MakePoseFix(double x, double y, const double* theta, const double* cov, size_t n) {
  PoseFix f;
  f.x = x;
  f.y = y;
  f.has_theta = theta != nullptr;
  if (theta) f.theta = *theta;
  const size_t dim = f.dim();
  if (n != dim * dim)
    return Status::InvalidArgument("pose_fix.covariance: " + std::to_string(n) + " entries, " +
                                   std::to_string(dim * dim) + " expected (" +
                                   (f.has_theta ? "3x3 of x, y, theta" : "2x2 of x, y") + ", row-major)");
  for (size_t i = 0; i < dim; ++i)
    for (size_t j = 0; j < dim; ++j) f.cov[3 * i + j] = cov[dim * i + j];
  LOCD_RETURN_IF_ERROR(ValidatePoseFix(f));
  return f;
}

}  // namespace locd
