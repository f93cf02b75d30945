// Paper 2's storage-area speed constraint (section 3, eqs. 14-21) as a model of any Wi-Fi state
// that starts with x = [r_x, r_y, V_x, V_y, ...]: inside an aisle a handheld moves along it, so
// the velocity across it is softly zero,
//
//   D x = ζ,  ζ ~ N(0, σ²)          D selects V_x (eq. 14) or V_y (eq. 26): state index c
//   applies iff the 3σ box of the position lies inside the area                      (15)
//   L = Σ Dᵀ / (D Σ Dᵀ + σ²)                                                          (16)
//   x⁺ = x − L D x,  Σ⁺ = (I − L D) Σ                                                 (17)-(18)
//   scalar fast form: T = 1 / (Σ_cc + σ²), α_i = T Σ_ic, β = T σ²,
//                     x_i −= α_i x_c (i ≠ c), x_c = β x_c, the same on the rows of Σ  (19)-(21)
//   log-likelihood of the pseudo-measurement 0 = D x + ζ: log N(0; x_c, Σ_cc + σ²)
//
// EkfWifi applies the scalar form (5 states), EkfWifiBias the rank-one form on its 21 states
// (the bias cross covariances follow). Stateless; thread-safe.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>

#include "core/map/site_map.h"

namespace locd {

class SpeedConstraint {
 public:
  // Index of the constrained velocity in the state (0-based): 2 (V_x) or 3 (V_y).
  static int Index(ConstrainedVelocity a) { return a == ConstrainedVelocity::kVx ? 2 : 3; }

  // (15): the 3σ box of the position (x(0), x(1); Σ(0,0), Σ(1,1)) inside `area`.
  template <typename X, typename S>
  static bool InsideWith3Sigma(const StorageArea& area, const X& x, const S& Sigma) {
    const double sx = 3.0 * std::sqrt(std::max(Sigma(0, 0), 0.0));
    const double sy = 3.0 * std::sqrt(std::max(Sigma(1, 1), 0.0));
    return area.xmin + sx <= x(0) && x(0) <= area.xmax - sx &&  // eq. 15
           area.ymin + sy <= x(1) && x(1) <= area.ymax - sy;
  }

  // (19)-(21), in place; for N = 5 the paper's 25 additions and 36 multiplications.
  template <int N>
  static void ConstrainScalar(int c, double sigma2, Eigen::Matrix<double, N, 1>* x, Eigen::Matrix<double, N, N>* Sigma) {
    Eigen::Matrix<double, N, 1>& xs = *x;
    Eigen::Matrix<double, N, N>& S = *Sigma;
    const double T = 1.0 / (S(c, c) + sigma2);  // eq. 20: T_k          (1 add, 1 mult)
    double alpha[N];
    for (int i = 0; i < N; ++i)
      if (i != c) alpha[i] = T * S(i, c);        // eq. 20: α_ik           (4 mult)
    const double beta = T * sigma2;              // eq. 20: β_k = 1 - T Σ(c,c) = T σ²  (1 mult)
    const double xc = xs(c);
    for (int i = 0; i < N; ++i)
      if (i != c) xs(i) -= alpha[i] * xc;        // eq. 21                 (4 add, 4 mult)
    xs(c) = beta * xc;                           // eq. 21                 (1 mult)
    // Rows i != c use row c of Σ^+, so row c is scaled last.
    for (int i = 0; i < N; ++i) {
      if (i == c) continue;
      for (int j = 0; j < N; ++j) S(i, j) -= alpha[i] * S(c, j);  // eq. 21 (20 add, 20 mult)
    }
    for (int j = 0; j < N; ++j) S(c, j) *= beta;                  // eq. 21 (5 mult)
  }

  // (16)-(18) literally: M = I - L D, x = M x, Σ = M Σ.
  template <int N>
  static void ConstrainMatrix(int c, double sigma2, Eigen::Matrix<double, N, 1>* x, Eigen::Matrix<double, N, N>* Sigma) {
    Eigen::Matrix<double, 1, N> D = Eigen::Matrix<double, 1, N>::Zero();  // eq. 14 / 26
    D(c) = 1.0;
    const Eigen::Matrix<double, N, N>& S = *Sigma;
    const double s = (D * S * D.transpose())(0, 0) + sigma2;                   // D Σ^+ D^T + σ² (1x1)
    const Eigen::Matrix<double, N, 1> L = (S * D.transpose()) / s;             // eq. 16
    const Eigen::Matrix<double, N, N> M = Eigen::Matrix<double, N, N>::Identity() - L * D;  // M = I - L D
    *x = (M * (*x)).eval();                                                    // eq. 17
    *Sigma = (M * S).eval();                                                   // eq. 18
  }

  // (16)-(18) as a rank-one downdate: x -= L x_c, Σ -= L Σ_c. (row c).
  template <int N>
  static void ConstrainRankOne(int c, double sigma2, Eigen::Matrix<double, N, 1>* x,
                               Eigen::Matrix<double, N, N>* Sigma) {
    const double s = (*Sigma)(c, c) + sigma2;                           // D Σ D^T + σ²
    const Eigen::Matrix<double, N, 1> L = Sigma->col(c) / s;            // eq. 16
    const Eigen::Matrix<double, 1, N> row_c = Sigma->row(c);
    const double xc = (*x)(c);
    *x -= L * xc;                                                       // eq. 17 (ζ = 0)
    *Sigma -= L * row_c;                                                // eq. 18
  }

  // log N(0; x_c, Σ_cc + σ²): the constraint as the pseudo-measurement of eq. 14.
  static double LogLikelihood(double xc, double Scc, double sigma2) {
    constexpr double kLog2Pi = 1.8378770664093453;  // log(2π)
    const double s = Scc + sigma2;
    return -0.5 * (xc * xc / s + std::log(s) + kLog2Pi);
  }
};

}  // namespace locd
