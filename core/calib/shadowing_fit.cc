#include "core/calib/shadowing_fit.h"

#include <Eigen/Cholesky>
#include <cmath>

#include "core/models/rssi_model.h"

namespace locd {

StatusOr<ShadowingFit> FitShadowing(const SiteMap& map, const std::vector<RssiSample>& samples, double max_lag_m,
                                    double bin_m) {
  if (!(max_lag_m > 0) || !(bin_m > 0) || max_lag_m / bin_m > 1e5)
    return Status::InvalidArgument("shadowing fit: max_lag and bin must be > 0");
  const size_t n_bins = 1 + static_cast<size_t>(std::ceil(max_lag_m / bin_m));
  std::vector<double> g(n_bins, 0.0), h(n_bins, 0.0), cnt(n_bins, 0.0);
  // Residuals per AP.
  std::vector<std::vector<std::pair<Vec2, double>>> per_ap(map.access_points().size());
  for (const RssiSample& s : samples) {
    const auto ap = map.FindAp(s.ap_id);
    if (!ap || !s.pos.allFinite() || !std::isfinite(s.rssi_dbm)) continue;
    per_ap[*ap].emplace_back(s.pos, s.rssi_dbm - RssiModel::h(map.access_point(*ap), s.pos));
  }
  ShadowingFit fit;
  for (const auto& es : per_ap)
    for (size_t a = 0; a < es.size(); ++a)
      for (size_t b = a + 1; b < es.size(); ++b) {
        const double d = (es[a].first - es[b].first).norm();
        if (d >= max_lag_m) continue;
        const size_t k = d == 0 ? 0 : 1 + static_cast<size_t>(d / bin_m);
        if (k >= n_bins) continue;
        const double e = es[a].second - es[b].second;
        g[k] += 0.5 * e * e;  // (V1)
        h[k] += d;
        cnt[k] += 1;
        ++fit.pairs;
      }
  int used = 0;
  for (size_t k = 0; k < n_bins; ++k)
    if (cnt[k] > 0) {
      g[k] /= cnt[k];
      h[k] /= cnt[k];
      ++used;
    }
  if (used < 3) return Status::FailedPrecondition("shadowing fit: fewer than 3 lag bins with sample pairs");
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= 80; ++i) {
    const double L = 0.2 * std::pow(10.0, 3.0 * i / 80.0);  // 0.2 .. 200 m
    // Weighted LS of g = c0 + c1 u, u = 1 - exp(-h/L) (V2), with c0, c1 >= 0.
    Eigen::Matrix2d N = Eigen::Matrix2d::Zero();
    Eigen::Vector2d r = Eigen::Vector2d::Zero();
    for (size_t k = 0; k < n_bins; ++k) {
      if (cnt[k] == 0) continue;
      const Eigen::Vector2d a(1.0, 1.0 - std::exp(-h[k] / L));
      N += cnt[k] * a * a.transpose();
      r += cnt[k] * a * g[k];
    }
    auto sse_of = [&](const Eigen::Vector2d& c) {
      double e = 0;
      for (size_t k = 0; k < n_bins; ++k)
        if (cnt[k] > 0) {
          const double m = c(0) + c(1) * (1.0 - std::exp(-h[k] / L));
          e += cnt[k] * (g[k] - m) * (g[k] - m);
        }
      return e;
    };
    Eigen::Vector2d c = N.ldlt().solve(r);
    if (!(c(0) >= 0) || !(c(1) >= 0)) {  // on the boundary: the better one-term model
      const Eigen::Vector2d only0(std::max(r(0) / N(0, 0), 0.0), 0), only1(0, std::max(r(1) / N(1, 1), 0.0));
      c = sse_of(only0) <= sse_of(only1) ? only0 : only1;
    }
    const double sse = sse_of(c);
    if (sse < best) {
      best = sse;
      fit.nugget_db2 = c(0);
      fit.sill_db2 = c(1);
      fit.corr_m = L;
    }
  }
  const double total = fit.nugget_db2 + fit.sill_db2;
  fit.fraction = total > 0 ? fit.sill_db2 / total : 0.0;  // (V3)
  return fit;
}

}  // namespace locd
