// Detection region of a floor HF RFID reader (paper 1, sections II and IV-A, eqs. 1, 2, 6, 7,
// 14-16): the measurement model shared by the CEKF, QEKF and PF.
//
//   z = h(x, t) + v       tag position in the antenna frame (eq. 1/2, ^A T_V ^V T_W(x) t);
//                         v ~ N(0, R) is additive noise on z in the antenna frame (eq. 5)
//   g(z) <= 0  iff  z in A   signed border function (eq. 6/7)
//     circle:    g = |z| - r                         (eq. 14, with the erratum: the root closes
//                                                     before "- r")
//     rectangle: g = signed Euclidean distance to the border of the w x h rectangle centred
//                on the antenna origin, w along the antenna x axis, h along its y axis
//   G = dg/dz * dz/dx  (1x3, eq. 15),   V = dg/dv = dg/dz  (1x2, eq. 16)
//
// The paper's eq. 14 adds v to (x_k - x_i) in the world frame; with v defined in the antenna
// frame and R isotropic both give the same V R V^T, so eq. 16 (V = G's position part up to
// sign and rotation) is recovered.
//
// Where g is not differentiable (circle centre, rectangle diagonals inside, rectangle centre)
// dg/dz returns a unit sub-gradient (circle centre: +x of the antenna frame), so an update
// that pulls the estimate to the border always has a direction.
//
// Thread safety: immutable after Create(); safe to share between threads.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <utility>

#include "core/common/geometry.h"
#include "core/common/status.h"
#include "core/filters/device_config.h"

namespace locd {

using RowVec2 = Eigen::Matrix<double, 1, 2>;
using RowVec3 = Eigen::Matrix<double, 1, 3>;
using Mat23 = Eigen::Matrix<double, 2, 3>;

class DetectionRegion {
 public:
  // Validates the shape (finite antenna pose; circle: radius > 0; rectangle: width, height > 0;
  // all finite) and returns the region. INVALID_ARGUMENT names the field, e.g.
  // "reader.radius: must be > 0".
  static StatusOr<DetectionRegion> Create(const RfidReaderConfig& cfg);

  DetectionShape shape() const { return shape_; }
  const Pose2& antenna() const { return antenna_; }
  // Antenna origin for a vehicle pose x (frame of x): x's position plus the antenna offset
  // rotated by x's heading (no rotation computed for an antenna at the vehicle's centre).
  Vec2 AntennaPosition(const Vec3& x) const {
    if (antenna_.x == 0 && antenna_.y == 0) return x.head<2>();
    return x.head<2>() + Rot(x.z()) * Vec2(antenna_.x, antenna_.y);
  }
  double radius() const { return r_; }
  double width() const { return w_; }
  double height() const { return h_; }

  // Largest |z| over A: every detectable tag lies within this distance of the antenna.
  double BoundingRadius() const;
  // Largest distance from the vehicle origin at which a tag can be detected
  // (|antenna offset| + BoundingRadius()).
  double VehicleReach() const;

  // z = h(x, t): tag position in the antenna frame (eq. 1/2).
  Vec2 h(const Vec3& x, const Vec2& t) const { return h(x, t, std::cos(x.z()), std::sin(x.z())); }
  // dz/dx at (x, t), 2x3.
  Mat23 dh_dx(const Vec3& x, const Vec2& t) const { return dh_dx(x, t, std::cos(x.z()), std::sin(x.z())); }
  // The same with c = cos(x.z()), s = sin(x.z()) given: many tags at one pose, one cos/sin.
  Vec2 h(const Vec3& x, const Vec2& t, double c, double s) const;
  Mat23 dh_dx(const Vec3& x, const Vec2& t, double c, double s) const;

  // Signed border function g(z) (eq. 6/7, 14); <= 0 inside.
  double g(const Vec2& z) const;
  // dg/dz (1x2); a unit vector wherever g is differentiable.
  RowVec2 dg_dz(const Vec2& z) const;
  // G = dg/dz * dz/dx at (x, t) (eq. 15).
  RowVec3 G(const Vec3& x, const Vec2& t) const { return dg_dz(h(x, t)) * dh_dx(x, t); }
  // V = dg/dv at (x, t) with v additive on z (eq. 16).
  RowVec2 V(const Vec3& x, const Vec2& t) const { return dg_dz(h(x, t)); }

  // Returns true iff z is inside A (g(z) <= 0).
  bool Contains(const Vec2& z) const { return g(z) <= 0; }

  // Maps (u1, u2) in [0,1)^2 to a point of A, uniformly distributed when (u1, u2) is.
  Vec2 SampleArea(double u1, double u2) const;
  // Vehicle position at heading `theta` for which tag `t` appears at `z` in the antenna frame
  // (inverse of h in the position). With z = SampleArea(u1, u2) this samples the slice of the
  // detection region R_i at that heading uniformly (PF re-initialization).
  Vec2 VehiclePositionFor(const Vec2& t, double theta, const Vec2& z) const;

  // Intersection of the line z = p + s * d (d unit) with A: returns true and the interval
  // [s0, s1] iff the line meets A.
  bool Chord(const Vec2& p, const Vec2& d, double* s0, double* s1) const;
  // Support half-width of A across direction n (unit): max over A of |n . z| (A is centrally
  // symmetric).
  double HalfWidth(const Vec2& n) const;

  // Moments of the tag position in the antenna frame at the first read after the tag entered
  // A, for a reader moving by `travel` (antenna frame, m) during the last read period: the
  // lateral offset of the tag is uniform over the shadow of A, the tag entered at the front
  // border and has since moved by -s * travel/|travel| with s ~ U[0, |travel|].
  // Requires |travel| > 0.
  void EntryMoments(const Vec2& travel, Vec2* mean, Mat2* cov) const;

  // Moments of the tag position in the antenna frame at the exit point of a straight pass
  // through A whose chord (antenna displacement from the entry point to the exit point,
  // antenna frame) is `c`, its length known to +-delta. The tag's lateral offset b (along
  // n = (-d_y, d_x), d = c/|c|) has a uniform prior; side = +1 keeps b >= 0, -1 keeps b <= 0
  // (a chord length determines |b| only). The tag at exit is z = b n + s0(b) d with s0 the
  // rear end of the chord. If the chord is longer than any chord of A (noise), the passes
  // with the longest chords are used. Returns false iff |c| is 0.
  // sigma_l > 0: the measured length is also off by Gaussian noise of that std (the odometry
  // over the chord), i.e. a pass with chord l(b) explains the measured |c| with likelihood
  // Phi((|c| - l + delta) / sigma_l) - Phi((|c| - l - delta) / sigma_l) (a box of half-width
  // delta convolved with the Gaussian) instead of 1 for |l - |c|| <= delta and 0 beyond.
  bool ExitMoments(const Vec2& c, double delta, int side, Vec2* mean, Mat2* cov, double sigma_l = 0) const;

 private:
  DetectionRegion() = default;

  // Constant after construction.
  DetectionShape shape_ = DetectionShape::kCircle;
  Pose2 antenna_;
  double ca_ = 1, sa_ = 0;  // cos, sin of the antenna rotation phi
  double r_ = 0, w_ = 0, h_ = 0;
};

}  // namespace locd
