// Planar frames and transforms (paper 1, section II, eq. 2).
//
// Frames: W = site (world) frame, V = vehicle frame, A = antenna frame. A pose
// x = (x, y, theta) is the vehicle frame expressed in W; theta is counter-clockwise
// from +x, in radians. All lengths in metres.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <numbers>

namespace locd {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat2 = Eigen::Matrix2d;
using Mat3 = Eigen::Matrix3d;

// Returns the angle wrapped into [-pi, pi).
// Rotation by a (rad).
inline Mat2 Rot(double a) {
  const double c = std::cos(a), s = std::sin(a);
  Mat2 R;
  R << c, -s, s, c;
  return R;
}

inline double WrapAngle(double a) {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  a = std::fmod(a + std::numbers::pi, kTwoPi);
  if (a < 0) a += kTwoPi;
  return a - std::numbers::pi;
}

// A rigid planar transform "frame B expressed in frame A": p_A = R(phi) p_B + t.
struct Pose2 {
  double x = 0, y = 0, theta = 0;

  Vec3 vec() const { return {x, y, theta}; }
  static Pose2 FromVec(const Vec3& v) { return {v.x(), v.y(), v.z()}; }
};

// Homogeneous matrix of ^V T_W(x) (paper 1, eq. 2): maps world points into the
// frame whose pose in the world is `p`.
inline Mat3 InverseTransformMatrix(const Pose2& p) {
  const double c = std::cos(p.theta), s = std::sin(p.theta);
  Mat3 T;
  T << c, s, -p.x * c - p.y * s,
      -s, c, p.x * s - p.y * c,
      0, 0, 1;
  return T;
}

// World point -> antenna frame: z = ^A T_V * ^V T_W(x) * t (paper 1, eq. 2, with the
// erratum that the second factor is the antenna transform ^A T_V, printed ^C T_V).
// `antenna` is the antenna pose (x_A, y_A, phi) in the vehicle frame.
inline Vec2 WorldToAntenna(const Pose2& vehicle, const Pose2& antenna, const Vec2& t_world) {
  const double c = std::cos(vehicle.theta), s = std::sin(vehicle.theta);
  const double dx = t_world.x() - vehicle.x, dy = t_world.y() - vehicle.y;
  // ^V T_W
  const double vx = c * dx + s * dy;
  const double vy = -s * dx + c * dy;
  // ^A T_V
  const double ca = std::cos(antenna.theta), sa = std::sin(antenna.theta);
  const double ax = vx - antenna.x, ay = vy - antenna.y;
  return {ca * ax + sa * ay, -sa * ax + ca * ay};
}

// Antenna-frame point -> world frame (inverse of WorldToAntenna).
inline Vec2 AntennaToWorld(const Pose2& vehicle, const Pose2& antenna, const Vec2& z_antenna) {
  const double ca = std::cos(antenna.theta), sa = std::sin(antenna.theta);
  const double vx = antenna.x + ca * z_antenna.x() - sa * z_antenna.y();
  const double vy = antenna.y + sa * z_antenna.x() + ca * z_antenna.y();
  const double c = std::cos(vehicle.theta), s = std::sin(vehicle.theta);
  return {vehicle.x + c * vx - s * vy, vehicle.y + s * vx + c * vy};
}

}  // namespace locd
