// Odometry motion model of a (Mecanum / omnidirectional) vehicle, paper 1 eqs. 17-24.
//
//   x_k = f(x_{k-1}, u_k, w_k),  u = (dx_R, dy_R, dtheta_R, dphi_e),  w = (e_x, e_y, e_theta)
//   a   = theta + (dtheta + e_theta) / 2
//   x_k = x + (dx + e_x) cos a - (dy + e_y) sin a                                   (20)
//   y_k = y + (dx + e_x) sin a + (dy + e_y) cos a
//   th_k = theta + dtheta + e_theta
//   sigma = alpha * |u|  (per axis, absolute displacement; erratum of eq. 18)       (18)
//   Q = diag(sigma^2)                                                               (24)
//   P_k = Phi P Phi^T + W Q W^T                                                     (22)
//
// PropagateSet is f for a whole particle set (the particle filter's motion update).
// Stateless; thread-safe.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <numbers>

#include "core/common/geometry.h"
#include "core/events/events.h"
#include "core/filters/device_config.h"

namespace locd {

class OdometryModel {
 public:
  using Noise = Eigen::Vector3d;  // (e_x, e_y, e_theta)

  explicit OdometryModel(const OdometryNoiseConfig& cfg) : alpha_(cfg.alpha) {}

  // f(x, u, w), eq. 20. The heading of the result is wrapped.
  static Vec3 f(const Vec3& x, const OdometryIncrement& u, const Noise& w = Noise::Zero()) {
    const double dx = u.dx + w.x(), dy = u.dy + w.y(), dth = u.dtheta + w.z();
    const double a = x.z() + 0.5 * dth;
    const double c = std::cos(a), s = std::sin(a);
    return {x.x() + dx * c - dy * s, x.y() + dx * s + dy * c, WrapAngle(x.z() + dth)};
  }

  // Phi = df/dx at w = 0 (eq. 23).
  static Mat3 Phi(const Vec3& x, const OdometryIncrement& u) {
    const double a = x.z() + 0.5 * u.dtheta;
    const double c = std::cos(a), s = std::sin(a);
    Mat3 F = Mat3::Identity();
    F(0, 2) = -u.dx * s - u.dy * c;
    F(1, 2) = u.dx * c - u.dy * s;
    return F;
  }

  // W = df/dw at w = 0 (eq. 23).
  static Mat3 W(const Vec3& x, const OdometryIncrement& u) {
    const double a = x.z() + 0.5 * u.dtheta;
    const double c = std::cos(a), s = std::sin(a);
    Mat3 G;
    G << c, -s, 0.5 * (-u.dx * s - u.dy * c),
         s, c, 0.5 * (u.dx * c - u.dy * s),
         0, 0, 1;
    return G;
  }

  // f, Phi and W of one increment with one cos/sin of a (the Kalman filters' motion update,
  // eqs. 20-23); the same values as the three functions above, bit for bit.
  struct Step {
    Vec3 x;
    Mat3 Phi, W;
    double c, s;  // cos and sin of a = theta + dtheta / 2
  };
  static Step Propagate(const Vec3& x, const OdometryIncrement& u) {
    const double a = x.z() + 0.5 * u.dtheta;
    const double c = std::cos(a), s = std::sin(a);
    Step r;
    r.x = {x.x() + u.dx * c - u.dy * s, x.y() + u.dx * s + u.dy * c, WrapAngle(x.z() + u.dtheta)};
    const double j0 = -u.dx * s - u.dy * c, j1 = u.dx * c - u.dy * s;
    r.Phi.setIdentity();
    r.Phi(0, 2) = j0;
    r.Phi(1, 2) = j1;
    r.W << c, -s, 0.5 * j0,
           s, c, 0.5 * j1,
           0, 0, 1;
    r.c = c;
    r.s = s;
    return r;
  }

  // Standard deviations (sigma_x, sigma_y, sigma_theta) of w for increment u (eq. 18).
  Vec3 Sigma(const OdometryIncrement& u) const {
    const Eigen::Vector4d au(std::fabs(u.dx), std::fabs(u.dy), std::fabs(u.dtheta), std::fabs(u.dphi_e));
    return alpha_ * au;
  }

  // Q = diag(sigma^2) (eq. 24).
  Mat3 Q(const OdometryIncrement& u) const { return Sigma(u).array().square().matrix().asDiagonal(); }

  const Eigen::Matrix<double, 3, 4>& alpha() const { return alpha_; }

  // f (eq. 20) for a set of n poses at once, the particle filter's motion update: pose j
  // (x, y, th and the unit vector (c, s) of th) moved by u plus its noise (noise[3j..3j+2] =
  // e_x, e_y, e_theta) into the out arrays (out may not alias in). The heading rotation uses
  // (c, s) and cos/sin of half the turn (a Taylor series below 0.05 rad, error < 1e-15), with
  // (c, s) renormalized to first order: per particle the same arithmetic as f up to rounding,
  // without a cos/sin per particle.
  struct PoseSet {
    double *x, *y, *th, *c, *s;
  };
  static void PropagateSet(const OdometryIncrement& u, const double* noise, int n, const PoseSet& in,
                           const PoseSet& out) {
    for (int j = 0; j < n; ++j) {
      const double dx = u.dx + noise[3 * j], dy = u.dy + noise[3 * j + 1], dth = u.dtheta + noise[3 * j + 2];
      const double h = 0.5 * dth;
      double ch, sh;
      if (std::fabs(h) < 0.05) {
        SmallCosSin(h, &ch, &sh);
      } else {
        ch = std::cos(h);
        sh = std::sin(h);
      }
      const double c = in.c[j], s = in.s[j];
      const double ca = c * ch - s * sh, sa = s * ch + c * sh;  // heading + dth/2
      out.x[j] = in.x[j] + dx * ca - dy * sa;
      out.y[j] = in.y[j] + dx * sa + dy * ca;
      double nc = ca * ch - sa * sh, ns = sa * ch + ca * sh;  // heading + dth
      const double k = 1.5 - 0.5 * (nc * nc + ns * ns);      // keeps (c, s) on the unit circle
      out.c[j] = nc * k;
      out.s[j] = ns * k;
      out.th[j] = WrapFast(in.th[j] + dth);
    }
  }

  // cos and sin of a small angle h by their Taylor series (|h| < 0.05: error < 1e-15).
  static void SmallCosSin(double h, double* c, double* s) {
    const double h2 = h * h;
    *c = 1.0 - 0.5 * h2 * (1.0 - h2 / 12.0 * (1.0 - h2 / 30.0 * (1.0 - h2 / 56.0)));
    *s = h * (1.0 - h2 / 6.0 * (1.0 - h2 / 20.0 * (1.0 - h2 / 42.0)));
  }
  // An angle wrapped to [-pi, pi), cheaply when it is at most one turn off.
  static double WrapFast(double a) {
    constexpr double kPi = std::numbers::pi, kTwoPi = 2.0 * std::numbers::pi;
    if (a >= kPi) a -= kTwoPi;
    else if (a < -kPi) a += kTwoPi;
    if (a >= kPi || a < -kPi) a = WrapAngle(a);
    return a;
  }

 private:
  Eigen::Matrix<double, 3, 4> alpha_;
};

}  // namespace locd
