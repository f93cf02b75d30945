#include "core/models/radio_map_model.h"

#include <algorithm>
#include <cmath>

#include "core/calib/fingerprint.h"
#include "core/models/rssi_model.h"

namespace locd {

StatusOr<std::shared_ptr<const RadioMapModel>> RadioMapModel::FromRadioMap(const SiteMap& cal, const RadioMap& rm,
                                                                           double pitch) {
  if (!(pitch > 0) || !std::isfinite(pitch)) return Status::InvalidArgument("radio map: pitch must be > 0");
  const size_t n_aps = cal.access_points().size();
  std::shared_ptr<RadioMapModel> m(new RadioMapModel());
  m->pitch_ = pitch;
  Vec2 lo(std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity());
  Vec2 hi = -lo;
  for (const RadioMap::Point& p : rm.points()) {
    lo = lo.cwiseMin(p.pos);
    hi = hi.cwiseMax(p.pos);
  }
  m->origin_ = lo;
  m->nx_ = 1 + static_cast<int>(std::lround((hi.x() - lo.x()) / pitch));
  m->ny_ = 1 + static_cast<int>(std::lround((hi.y() - lo.y()) / pitch));
  if (m->nx_ < 2 || m->ny_ < 2) return Status::FailedPrecondition("radio map: needs at least 2 x 2 grid nodes");
  if (static_cast<double>(m->nx_) * m->ny_ * n_aps > 5e7) return Status::ResourceExhausted("radio map: grid too large");
  m->mean_.assign(n_aps * m->nx_ * m->ny_, std::numeric_limits<double>::quiet_NaN());
  std::vector<int> count(m->mean_.size(), 0);
  std::vector<double> ss(n_aps, 0.0), dof(n_aps, 0.0), nsum(n_aps, 0.0), nn(n_aps, 0.0);
  for (const RadioMap::Point& p : rm.points()) {
    const double fa = (p.pos.x() - lo.x()) / pitch, fb = (p.pos.y() - lo.y()) / pitch;
    const long a = std::lround(fa), b = std::lround(fb);
    if (std::fabs(fa - a) > 0.01 || std::fabs(fb - b) > 0.01)
      return Status::InvalidArgument("radio map: survey point (" + std::to_string(p.pos.x()) + ", " +
                                     std::to_string(p.pos.y()) + ") is not on the " + std::to_string(pitch) + " m grid");
    for (size_t i = 0; i < n_aps; ++i) {
      if (p.count[i] == 0) continue;
      const size_t k = (i * m->ny_ + b) * m->nx_ + a;
      m->mean_[k] = p.mean[i];
      count[k] = p.count[i];
      ss[i] += (p.count[i] - 1) * p.var[i];
      dof[i] += p.count[i] - 1;
      nsum[i] += p.count[i];
      nn[i] += 1;
    }
  }
  m->white_.assign(n_aps, 0.0);
  m->correlated_.assign(n_aps, 0.0);
  for (size_t i = 0; i < n_aps; ++i) {
    const AccessPoint& ap = cal.access_point(static_cast<ApIndex>(i));
    // Nodes without data: the calibrated path-loss model.
    for (int b = 0; b < m->ny_; ++b)
      for (int a = 0; a < m->nx_; ++a) {
        double& v = m->mean_[(i * m->ny_ + b) * m->nx_ + a];
        if (std::isnan(v)) v = RssiModel::h(ap, m->origin_ + Vec2(a, b) * pitch);
      }
    const double sw = dof[i] > 0 ? ss[i] / dof[i] : ap.r_db2;  // (R3)
    const double nbar = nn[i] > 0 ? nsum[i] / nn[i] : 1.0;
    double d2 = 0;
    int nd = 0;
    for (int b = 0; b < m->ny_; ++b)
      for (int a = 1; a + 1 < m->nx_; ++a) {
        const size_t k = (i * m->ny_ + b) * m->nx_ + a;
        if (count[k] == 0 || count[k - 1] == 0 || count[k + 1] == 0) continue;
        const double d = m->mean_[k] - 0.5 * (m->mean_[k - 1] + m->mean_[k + 1]);
        d2 += d * d;
        ++nd;
      }
    const double sI = nd > 0 ? std::max(0.0, d2 / nd - 1.5 * sw / nbar) : ap.r_db2;  // (R4)
    m->white_[i] = std::max(sw, 0.25);  // a floor of (0.5 dB)²: quantized RSSI
    m->correlated_[i] = sI + sw / nbar;
  }
  return std::shared_ptr<const RadioMapModel>(std::move(m));
}

void RadioMapModel::Locate(const Vec2& p, int* a, int* b, double* u, double* v) const {
  const double fx = (p.x() - origin_.x()) / pitch_, fy = (p.y() - origin_.y()) / pitch_;
  *a = static_cast<int>(std::clamp(std::floor(fx), 0.0, static_cast<double>(nx_ - 2)));
  *b = static_cast<int>(std::clamp(std::floor(fy), 0.0, static_cast<double>(ny_ - 2)));
  *u = fx - *a;  // unclamped: linear extrapolation outside the grid
  *v = fy - *b;
}

double RadioMapModel::h(ApIndex ap, const Vec2& p) const {
  int a, b;
  double u, v;
  Locate(p, &a, &b, &u, &v);
  return (1 - u) * (1 - v) * M(ap, a, b) + u * (1 - v) * M(ap, a + 1, b) + (1 - u) * v * M(ap, a, b + 1) +
         u * v * M(ap, a + 1, b + 1);  // (R1)
}

Vec2 RadioMapModel::H(ApIndex ap, const Vec2& p) const {
  int a, b;
  double u, v;
  Locate(p, &a, &b, &u, &v);
  const double m00 = M(ap, a, b), m10 = M(ap, a + 1, b), m01 = M(ap, a, b + 1), m11 = M(ap, a + 1, b + 1);
  return Vec2(((1 - v) * (m10 - m00) + v * (m11 - m01)) / pitch_,  // (R2)
              ((1 - u) * (m01 - m00) + u * (m11 - m10)) / pitch_);
}

Vec2 RadioMapModel::BestMatch(const WifiScan& scan) const {
  Vec2 best = origin_;
  double best_cost = std::numeric_limits<double>::infinity();
  for (int b = 0; b <= 2 * (ny_ - 1); ++b)
    for (int a = 0; a <= 2 * (nx_ - 1); ++a) {
      const Vec2 p = origin_ + Vec2(a, b) * (0.5 * pitch_);
      double c = 0;
      for (const WifiReading& r : scan.readings) {
        const double e = r.rssi_dbm - h(r.ap, p);
        c += e * e / (white_[r.ap] + correlated_[r.ap]);
      }
      if (c < best_cost) {
        best_cost = c;
        best = p;
      }
    }
  return best;
}

}  // namespace locd
