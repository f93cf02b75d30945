#include "core/models/detection_region.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace locd {
namespace {

double SignOf(double v) { return v < 0 ? -1.0 : 1.0; }  // sign(0) = +1 (sub-gradient choice)

}  // namespace

StatusOr<DetectionRegion> DetectionRegion::Create(const RfidReaderConfig& cfg) {
  if (!std::isfinite(cfg.antenna.x) || !std::isfinite(cfg.antenna.y) || !std::isfinite(cfg.antenna.theta))
    return Status::InvalidArgument("reader.antenna: must be finite");
  DetectionRegion d;
  d.shape_ = cfg.shape;
  d.antenna_ = cfg.antenna;
  d.ca_ = std::cos(cfg.antenna.theta);
  d.sa_ = std::sin(cfg.antenna.theta);
  if (cfg.shape == DetectionShape::kCircle) {
    if (!std::isfinite(cfg.radius) || !(cfg.radius > 0))
      return Status::InvalidArgument("reader.radius: must be > 0 and finite");
    d.r_ = cfg.radius;
  } else {
    if (!std::isfinite(cfg.width) || !(cfg.width > 0))
      return Status::InvalidArgument("reader.width: must be > 0 and finite");
    if (!std::isfinite(cfg.height) || !(cfg.height > 0))
      return Status::InvalidArgument("reader.height: must be > 0 and finite");
    d.w_ = cfg.width;
    d.h_ = cfg.height;
  }
  return d;
}

double DetectionRegion::BoundingRadius() const {
  return shape_ == DetectionShape::kCircle ? r_ : 0.5 * std::hypot(w_, h_);
}

double DetectionRegion::VehicleReach() const {
  return std::hypot(antenna_.x, antenna_.y) + BoundingRadius();
}

Vec2 DetectionRegion::h(const Vec3& x, const Vec2& t, double c, double s) const {
  // Eq. 2: z = ^A T_V * ^V T_W(x) * t.
  const double dx = t.x() - x.x(), dy = t.y() - x.y();
  const double vx = c * dx + s * dy - antenna_.x;
  const double vy = -s * dx + c * dy - antenna_.y;
  return {ca_ * vx + sa_ * vy, -sa_ * vx + ca_ * vy};
}

Mat23 DetectionRegion::dh_dx(const Vec3& x, const Vec2& t, double c, double s) const {
  const double dx = t.x() - x.x(), dy = t.y() - x.y();
  // Vehicle-frame point v = Rv^T (t - p) - a: dv/dp = -Rv^T, dv/dtheta = dRv^T/dtheta (t - p).
  Mat23 Jv;
  Jv << -c, -s, -s * dx + c * dy,
         s, -c, -c * dx - s * dy;
  Mat2 RaT;
  RaT << ca_, sa_, -sa_, ca_;
  return RaT * Jv;
}

double DetectionRegion::g(const Vec2& z) const {
  if (shape_ == DetectionShape::kCircle) return z.norm() - r_;  // eq. 14
  const double qx = std::fabs(z.x()) - 0.5 * w_;
  const double qy = std::fabs(z.y()) - 0.5 * h_;
  const double ox = std::max(qx, 0.0), oy = std::max(qy, 0.0);
  return std::hypot(ox, oy) + std::min(std::max(qx, qy), 0.0);
}

RowVec2 DetectionRegion::dg_dz(const Vec2& z) const {
  if (shape_ == DetectionShape::kCircle) {
    const double n = z.norm();
    if (n < 1e-12) return RowVec2(1.0, 0.0);
    return RowVec2(z.x() / n, z.y() / n);
  }
  const double qx = std::fabs(z.x()) - 0.5 * w_;
  const double qy = std::fabs(z.y()) - 0.5 * h_;
  if (qx > 0 || qy > 0) {
    const double ox = std::max(qx, 0.0), oy = std::max(qy, 0.0);
    const double n = std::hypot(ox, oy);
    return RowVec2(SignOf(z.x()) * ox / n, SignOf(z.y()) * oy / n);
  }
  if (qx >= qy) return RowVec2(SignOf(z.x()), 0.0);
  return RowVec2(0.0, SignOf(z.y()));
}

Vec2 DetectionRegion::SampleArea(double u1, double u2) const {
  if (shape_ == DetectionShape::kCircle) {
    const double rho = r_ * std::sqrt(u1);
    const double phi = 2.0 * std::numbers::pi * u2;
    return {rho * std::cos(phi), rho * std::sin(phi)};
  }
  return {(u1 - 0.5) * w_, (u2 - 0.5) * h_};
}

Vec2 DetectionRegion::VehiclePositionFor(const Vec2& t, double theta, const Vec2& z) const {
  // t = p + Rv(theta) (a + Ra z)  =>  p = t - Rv(theta) (a + Ra z).
  const double bx = antenna_.x + ca_ * z.x() - sa_ * z.y();
  const double by = antenna_.y + sa_ * z.x() + ca_ * z.y();
  const double c = std::cos(theta), s = std::sin(theta);
  return {t.x() - (c * bx - s * by), t.y() - (s * bx + c * by)};
}

bool DetectionRegion::Chord(const Vec2& p, const Vec2& d, double* s0, double* s1) const {
  if (shape_ == DetectionShape::kCircle) {
    const double pd = p.dot(d);
    const double disc = pd * pd - (p.squaredNorm() - r_ * r_);
    if (disc < 0) return false;
    const double q = std::sqrt(disc);
    *s0 = -pd - q;
    *s1 = -pd + q;
    return true;
  }
  double lo = -std::numeric_limits<double>::infinity(), hi = std::numeric_limits<double>::infinity();
  const double half[2] = {0.5 * w_, 0.5 * h_};
  for (int k = 0; k < 2; ++k) {
    if (std::fabs(d[k]) < 1e-15) {
      if (std::fabs(p[k]) > half[k]) return false;
      continue;
    }
    double a = (-half[k] - p[k]) / d[k], b = (half[k] - p[k]) / d[k];
    if (a > b) std::swap(a, b);
    lo = std::max(lo, a);
    hi = std::min(hi, b);
  }
  if (lo > hi) return false;
  *s0 = lo;
  *s1 = hi;
  return true;
}

double DetectionRegion::HalfWidth(const Vec2& n) const {
  if (shape_ == DetectionShape::kCircle) return r_;
  return 0.5 * (std::fabs(n.x()) * w_ + std::fabs(n.y()) * h_);
}

void DetectionRegion::EntryMoments(const Vec2& travel, Vec2* mean, Mat2* cov) const {
  const double L = travel.norm();
  const Vec2 d = travel / L;
  const Vec2 n(-d.y(), d.x());
  const double hw = HalfWidth(n);
  // b uniform in [-hw, hw]; integrated after b = -hw cos(pi s) (midpoint rule in s, weight
  // sin(pi s)), which is accurate for chords of round borders.
  constexpr int kSteps = 1024;
  Vec2 m1 = Vec2::Zero();
  Mat2 m2 = Mat2::Zero();
  double wsum = 0;
  for (int k = 0; k < kSteps; ++k) {
    const double sk = (k + 0.5) / kSteps;
    const double b = -hw * std::cos(std::numbers::pi * sk);
    const double wk = std::sin(std::numbers::pi * sk);
    double s0, s1;
    if (!Chord(b * n, d, &s0, &s1)) continue;
    const double Lb = std::min(L, s1 - s0);
    const Vec2 mb = b * n + (s1 - 0.5 * Lb) * d;  // mean over the read delay s' ~ U[0, Lb]
    m1 += wk * mb;
    m2 += wk * (mb * mb.transpose() + (Lb * Lb / 12.0) * d * d.transpose());
    wsum += wk;
  }
  m1 /= wsum;
  m2 /= wsum;
  *mean = m1;
  *cov = m2 - m1 * m1.transpose();
}

bool DetectionRegion::ExitMoments(const Vec2& c, double delta, int side, Vec2* mean, Mat2* cov,
                                  double sigma_l) const {
  const double L = c.norm();
  if (!(L > 0)) return false;
  const Vec2 d = c / L;
  const Vec2 n(-d.y(), d.x());
  const double hw = HalfWidth(n);
  const bool soft = sigma_l > 0;
  // Midpoint grid of b over [0, hw] (or [-hw, 0]); the soft likelihood is smooth in b and
  // needs fewer points than the box.
  const int kSteps = soft ? 512 : 2048;
  const double band = delta + (soft ? 6.0 * sigma_l : 0.0);  // beyond: likelihood < 1e-9
  const double inv = soft ? 1.0 / (std::numbers::sqrt2 * sigma_l) : 0.0;
  double lmax = 0;
  for (int pass = 0; pass < 2; ++pass) {
    Vec2 m1 = Vec2::Zero();
    Mat2 m2 = Mat2::Zero();
    double wsum = 0;
    for (int k = 0; k < kSteps; ++k) {
      const double b = side * hw * (k + 0.5) / kSteps;
      double s0, s1;
      if (!Chord(b * n, d, &s0, &s1)) continue;
      const double l = s1 - s0;
      if (pass == 0) lmax = std::max(lmax, l);
      double w = 0;
      if (pass == 1) {
        w = l >= lmax - delta ? 1.0 : 0.0;
      } else if (std::fabs(l - L) <= band) {
        // Phi(a) - Phi(b) = (erfc(-a / sqrt2) - erfc(-b / sqrt2)) / 2
        w = soft ? 0.5 * (std::erfc((l - L - delta) * inv) - std::erfc((l - L + delta) * inv)) : 1.0;
      }
      if (!(w > 0)) continue;
      const Vec2 z = b * n + s0 * d;
      m1 += w * z;
      m2 += w * z * z.transpose();
      wsum += w;
    }
    if (!(wsum > 0)) continue;  // chord longer than A allows: second pass takes the longest ones
    m1 /= wsum;
    *mean = m1;
    *cov = m2 / wsum - m1 * m1.transpose();
    return true;
  }
  return false;
}

}  // namespace locd
