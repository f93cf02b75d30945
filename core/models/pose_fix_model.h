// Measurement model of an absolute pose fix (core/events/pose_fix.h), for any state that holds
// the pose: the filter names where x, y and theta sit in its state vector.
//
//   z = H x + v,  v ~ N(0, R)       H (m x n) selects x, y [, theta];  m = 2 or 3
//   nu = z - H x                    the heading component wrapped to [-pi, pi)
//   S  = H P H^T + R
//   K  = P H^T S^-1
//   x+ = x + K nu
//   P+ = (I - K H) P (I - K H)^T + K R K^T          (Joseph form: symmetric, PSD)
//   NIS = nu^T S^-1 nu  (chi-square, m degrees of freedom, if the filter is consistent)
//   log p(z) = -1/2 (NIS + log det(2 pi S))          (a bank's hypothesis weight)
//
// h is linear, so the Kalman update is exact (no linearization error): every Kalman-type
// filter fuses the fix with Update(); a particle filter weights with LogLikelihoodAt() (whitened by the Cholesky factor of R), a bank
// of filters reweights its hypotheses with LogLikelihood(). Stateless; thread-safe.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <cmath>
#include <numbers>

#include "core/common/geometry.h"
#include "core/common/status.h"
#include "core/events/pose_fix.h"

namespace locd {

struct PoseIndices {
  int x = 0, y = 1, theta = 2;
};

class PoseFixModel {
 public:
  template <int N>
  struct Result {
    Eigen::Matrix<double, N, 1> x;
    Eigen::Matrix<double, N, N> P;
    double nis = 0;
    double log_likelihood = 0;
  };

  // The Kalman update of (x, P) by z. INTERNAL if S is not positive definite (P broken).
  // The heading of the result is not wrapped (the filter's commit does it).
  template <int N>
  static StatusOr<Result<N>> Update(const Eigen::Matrix<double, N, 1>& x, const Eigen::Matrix<double, N, N>& P,
                                    const PoseIndices& at, const PoseFix& z) {
    return z.has_theta ? UpdateM<N, 3>(x, P, at, z) : UpdateM<N, 2>(x, P, at, z);
  }

  // log p(z) under the prior (x, P), -inf if S is not positive definite.
  template <int N>
  static double LogLikelihood(const Eigen::Matrix<double, N, 1>& x, const Eigen::Matrix<double, N, N>& P,
                              const PoseIndices& at, const PoseFix& z) {
    auto r = Update<N>(x, P, at, z);
    return r.ok() ? r->log_likelihood : -INFINITY;
  }

  // For particles: -1/2 nu^T R^-1 nu of the pose (px, py, pth) as -1/2 |y|^2 with L y = nu
  // (forward substitution), L = the Cholesky factor of R from Factor(): no inverse of R.
  static double LogLikelihoodAt(const PoseFix& z, const Mat3& L, double px, double py, double pth) {
    const double y0 = (z.x - px) / L(0, 0);
    const double y1 = (z.y - py - L(1, 0) * y0) / L(1, 1);
    double q = y0 * y0 + y1 * y1;
    if (z.has_theta) {
      const double y2 = (WrapAngle(z.theta - pth) - L(2, 0) * y0 - L(2, 1) * y1) / L(2, 2);
      q += y2 * y2;
    }
    return -0.5 * q;
  }
  // The lower Cholesky factor L of R (L L^T = R; without a heading the 2x2 factor in the
  // top-left, the rest 0). R passed ValidatePoseFix: positive definite.
  static Mat3 Factor(const PoseFix& z) {
    Mat3 L = Mat3::Zero();
    if (z.has_theta) {
      L = Eigen::LLT<Mat3>(R3(z)).matrixL();
    } else {
      const Mat2 R = R3(z).topLeftCorner<2, 2>();
      L.topLeftCorner<2, 2>() = Eigen::LLT<Mat2>(R).matrixL();
    }
    return L;
  }
  static Mat3 R3(const PoseFix& z) {
    Mat3 R;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) R(i, j) = z.cov[static_cast<size_t>(3 * i + j)];
    return R;
  }

 private:
  template <int N, int M>
  static StatusOr<Result<N>> UpdateM(const Eigen::Matrix<double, N, 1>& x, const Eigen::Matrix<double, N, N>& P,
                                     const PoseIndices& at, const PoseFix& z) {
    const int idx[3] = {at.x, at.y, at.theta};
    Eigen::Matrix<double, M, N> H = Eigen::Matrix<double, M, N>::Zero();
    for (int i = 0; i < M; ++i) H(i, idx[i]) = 1.0;
    Eigen::Matrix<double, M, 1> nu;
    nu(0) = z.x - x(at.x);
    nu(1) = z.y - x(at.y);
    if constexpr (M == 3) nu(2) = WrapAngle(z.theta - x(at.theta));
    const Eigen::Matrix<double, M, M> R = R3(z).template topLeftCorner<M, M>();
    Eigen::Matrix<double, M, M> S = H * P * H.transpose() + R;
    S = (0.5 * (S + S.transpose())).eval();
    Eigen::LLT<Eigen::Matrix<double, M, M>> llt(S);
    if (llt.info() != Eigen::Success || !S.allFinite())
      return Status::Internal("pose fix: innovation covariance is not positive definite");
    const Eigen::Matrix<double, N, M> PHt = P * H.transpose();
    const Eigen::Matrix<double, N, M> K = llt.solve(PHt.transpose()).transpose();
    Result<N> out;
    out.x = x + K * nu;
    const Eigen::Matrix<double, N, N> IKH = Eigen::Matrix<double, N, N>::Identity() - K * H;
    out.P = IKH * P * IKH.transpose() + K * R * K.transpose();
    out.P = (0.5 * (out.P + out.P.transpose())).eval();
    out.nis = nu.dot(llt.solve(nu));
    const auto L = llt.matrixL();
    double log_det = 0;
    for (int i = 0; i < M; ++i) log_det += 2.0 * std::log(L(i, i));
    out.log_likelihood = -0.5 * (out.nis + log_det + M * std::log(2.0 * std::numbers::pi));
    return out;
  }
};

}  // namespace locd
