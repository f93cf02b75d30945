#include "core/models/rssi_fix.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "core/models/rssi_model.h"

namespace locd {

StatusOr<RssiFix> SolveRssiFix(const SiteMap& map, const std::vector<WifiReading>& rs) {
  const size_t n_aps = map.access_points().size();
  std::vector<ApIndex> distinct;
  for (const WifiReading& r : rs) {
    if (r.ap >= n_aps) return Status::InvalidArgument("fix: access point index out of range");
    if (!std::isfinite(r.rssi_dbm)) return Status::InvalidArgument("fix: RSSI not finite");
    if (std::find(distinct.begin(), distinct.end(), r.ap) == distinct.end()) distinct.push_back(r.ap);
  }
  if (distinct.size() < 3)
    return Status::FailedPrecondition("fix needs readings from >= 3 distinct access points, have " +
                                      std::to_string(distinct.size()));

  // Weighted cost Σ (rssi - h(p))² / R and the Gauss-Newton normal equations.
  auto cost = [&](const Vec2& p) {
    double c = 0;
    for (const WifiReading& r : rs) {
      const AccessPoint& ap = map.access_point(r.ap);
      const double e = r.rssi_dbm - RssiModel::h(ap, p);
      c += e * e / ap.r_db2;
    }
    return c;
  };
  auto normal = [&](const Vec2& p, Mat2* N, Vec2* g) {
    N->setZero();
    g->setZero();
    for (const WifiReading& r : rs) {
      const AccessPoint& ap = map.access_point(r.ap);
      const Vec2 J = RssiModel::H(ap, p);
      const double w = 1.0 / ap.r_db2;
      *N += w * J * J.transpose();
      *g += w * J * (r.rssi_dbm - RssiModel::h(ap, p));
    }
  };

  // Starting points: (a) centroid of the APs weighted by 1/d̂², d̂ from inverting eq. 4;
  // (b) linear trilateration on d̂ (differences of squared ranges to the first AP).
  std::vector<Vec2> starts;
  {
    Vec2 c = Vec2::Zero();
    double wsum = 0;
    Mat2 A = Mat2::Zero();
    Vec2 b = Vec2::Zero();
    const AccessPoint& ap0 = map.access_point(rs[0].ap);
    const double d0 = std::max(std::pow(10.0, (ap0.a_dbm - rs[0].rssi_dbm) / (10.0 * ap0.n)),
                               RssiModel::kMinDistance);
    for (const WifiReading& r : rs) {
      const AccessPoint& ap = map.access_point(r.ap);
      const double d = std::max(std::pow(10.0, (ap.a_dbm - r.rssi_dbm) / (10.0 * ap.n)),
                                RssiModel::kMinDistance);
      const double w = 1.0 / (d * d);
      c += w * ap.pos;
      wsum += w;
      const Vec2 a = 2.0 * (ap.pos - ap0.pos);
      const double rhs = d0 * d0 - d * d + ap.pos.squaredNorm() - ap0.pos.squaredNorm();
      A += a * a.transpose();
      b += a * rhs;
    }
    if (wsum > 0 && std::isfinite(wsum)) starts.push_back(c / wsum);
    Eigen::LDLT<Mat2> ldlt(A);
    if (ldlt.info() == Eigen::Success && (ldlt.vectorD().array() > 1e-9 * (1.0 + A.trace())).all()) {
      const Vec2 p = ldlt.solve(b);
      if (p.allFinite()) starts.push_back(p);
    }
  }

  // Levenberg-Marquardt (Nielsen's damping update) from each start. With the cost
  // c = sum e^2 / R, gradient term g = J^T R^-1 e and N = J^T R^-1 J, the step
  // delta = (N + mu I)^-1 g predicts the decrease delta^T (g + mu delta). Plain Gauss-Newton
  // with backtracking converged only linearly on large-residual scans and its stop rule (step
  // < 1e-9 m) then hit the iteration cap on 7 of 400 noisy 5-AP scans (test
  // FixConvergesOnNoisyFiveApScans; the issue saw ~1 in 20 in the simulator). Stop rules here:
  // the Gauss-Newton decrement g^T N^-1 g (the cost the quadratic model can still remove) is
  // below 1e-10 (a fix has metres of std, the cost is O(readings)), or an accepted step is
  // below 1e-7 m.
  bool found = false;
  RssiFix best;
  double best_cost = std::numeric_limits<double>::infinity();
  for (const Vec2& start : starts) {
    Vec2 p = start;
    double c = cost(p);
    bool converged = false;
    int it = 0;
    double mu = -1, nu = 2;
    for (; it < kRssiFixMaxIterations && !converged; ++it) {
      Mat2 N;
      Vec2 g;
      normal(p, &N, &g);
      if (!N.allFinite() || !g.allFinite()) break;
      Eigen::LDLT<Mat2> gn(N);
      if (gn.info() == Eigen::Success && (gn.vectorD().array() > 1e-12 * (1.0 + N.trace())).all() &&
          g.dot(gn.solve(g)) < 1e-10) {
        converged = true;
        break;
      }
      if (mu < 0) mu = 1e-3 * N.diagonal().maxCoeff();
      bool accepted = false;
      while (!accepted && mu < 1e12 * (1.0 + N.trace())) {
        Mat2 A = N;
        A.diagonal().array() += mu;
        const Vec2 delta = Eigen::LDLT<Mat2>(A).solve(g);
        const double predicted = delta.dot(g + mu * delta);
        const Vec2 q = p + delta;
        const double cq = cost(q);
        const double rho = predicted > 0 ? (c - cq) / predicted : -1;
        if (std::isfinite(cq) && rho > 0) {
          accepted = true;
          converged = delta.norm() < 1e-7;
          p = q;
          c = cq;
          mu *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3));
          nu = 2;
        } else {
          mu *= nu;
          nu *= 2;
        }
      }
      if (!accepted) {  // no step of any length decreases the cost: a minimum up to rounding
        converged = gn.info() == Eigen::Success;
        break;
      }
    }
    if (converged && c < best_cost) {
      best_cost = c;
      best.p = p;
      best.iterations = it + 1;
      found = true;
    }
  }
  if (!found) return Status::FailedPrecondition("Levenberg-Marquardt fix did not converge in " + std::to_string(kRssiFixMaxIterations) + " iterations");

  // Covariance of the fix: (J^T R^-1 J)^-1 at the solution, via LDLT.
  Mat2 N;
  Vec2 g;
  normal(best.p, &N, &g);
  Eigen::SelfAdjointEigenSolver<Mat2> eig(N);
  if (eig.info() != Eigen::Success || !(eig.eigenvalues()(0) > 1e-9 * eig.eigenvalues()(1)))
    return Status::FailedPrecondition("fix is ill-conditioned (access points collinear?)");
  Eigen::LDLT<Mat2> ldlt(N);
  best.cov = ldlt.solve(Mat2::Identity());
  best.cov = (0.5 * (best.cov + best.cov.transpose())).eval();
  if (!best.cov.allFinite() || !(best.cov(0, 0) > 0) || !(best.cov(1, 1) > 0))
    return Status::FailedPrecondition("fix covariance is not positive definite");
  const double max_std = std::sqrt(std::max(best.cov(0, 0), best.cov(1, 1)));
  if (max_std > kRssiFixMaxStd)
    return Status::FailedPrecondition("fix too uncertain (std " + std::to_string(max_std) + " m)");
  return best;
}

}  // namespace locd
