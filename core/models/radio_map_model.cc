#include "core/models/radio_map_model.h"

#include <algorithm>
#include <cmath>

#include "core/common/text.h"
#include "core/models/rssi_model.h"

namespace locd {

namespace {
std::string NodeWhere(size_t j) { return "radio_map.nodes[" + std::to_string(j) + "]"; }
}  // namespace

StatusOr<std::shared_ptr<const RadioMapModel>> RadioMapModel::Create(const SiteMap& cal, const RadioMapSpec& spec) {
  const double pitch = spec.pitch;
  if (!(pitch > 0) || !std::isfinite(pitch)) return Status::InvalidArgument("radio_map.pitch must be > 0");
  if (spec.ReadingCount() > SiteMap::kMaxRadioMapReadings)
    return Status::ResourceExhausted("radio_map: more than " + std::to_string(SiteMap::kMaxRadioMapReadings) +
                                     " readings (" + std::to_string(spec.ReadingCount()) + ")");
  const size_t n_aps = cal.access_points().size();
  std::shared_ptr<RadioMapModel> m(new RadioMapModel());
  m->pitch_ = pitch;
  Vec2 lo(std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity());
  Vec2 hi = -lo;
  for (size_t j = 0; j < spec.nodes.size(); ++j) {
    const Vec2& p = spec.nodes[j].pos;
    if (!p.allFinite() || p.cwiseAbs().maxCoeff() > SiteMap::kMaxCoordinate)
      return Status::InvalidArgument(NodeWhere(j) + ": position must be finite, within +-1e6 m");
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  if (spec.nodes.empty()) return Status::FailedPrecondition("radio_map: needs at least 2 x 2 grid nodes (it has none)");
  const double fx = std::round((hi.x() - lo.x()) / pitch) + 1, fy = std::round((hi.y() - lo.y()) / pitch) + 1;
  if (fx * fy * static_cast<double>(std::max<size_t>(n_aps, 1)) > SiteMap::kMaxRadioMapCells)
    return Status::ResourceExhausted("radio_map: the grid of " + FormatNumber(fx) + " x " + FormatNumber(fy) +
                                     " nodes x " + std::to_string(n_aps) + " access points exceeds " +
                                     std::to_string(static_cast<int64_t>(SiteMap::kMaxRadioMapCells)) + " values (a coarser pitch or a smaller area)");
  m->origin_ = lo;
  m->nx_ = static_cast<int>(fx);
  m->ny_ = static_cast<int>(fy);
  if (m->nx_ < 2 || m->ny_ < 2) return Status::FailedPrecondition("radio_map: needs at least 2 x 2 grid nodes");
  m->mean_.assign(n_aps * m->nx_ * m->ny_, std::numeric_limits<double>::quiet_NaN());
  std::vector<int> count(m->mean_.size(), 0);
  std::vector<size_t> node_at(static_cast<size_t>(m->nx_) * m->ny_, SIZE_MAX);
  std::vector<double> ss(n_aps, 0.0), dof(n_aps, 0.0), nsum(n_aps, 0.0), nn(n_aps, 0.0);
  std::vector<char> seen(n_aps, 0);
  for (size_t j = 0; j < spec.nodes.size(); ++j) {
    const RadioMapNode& node = spec.nodes[j];
    const double ga = (node.pos.x() - lo.x()) / pitch, gb = (node.pos.y() - lo.y()) / pitch;
    const long a = std::lround(ga), b = std::lround(gb);
    if (std::fabs(ga - a) > 0.01 || std::fabs(gb - b) > 0.01)
      return Status::InvalidArgument(NodeWhere(j) + ": position (" + FormatNumber(node.pos.x()) + ", " +
                                     FormatNumber(node.pos.y()) + ") is not on the " + FormatNumber(pitch) +
                                     " m grid from (" + FormatNumber(lo.x()) + ", " + FormatNumber(lo.y()) + ")");
    size_t& at = node_at[static_cast<size_t>(b) * m->nx_ + a];
    if (at != SIZE_MAX)
      return Status::InvalidArgument(NodeWhere(j) + ": the same grid node as radio_map.nodes[" + std::to_string(at) + "]");
    at = j;
    std::fill(seen.begin(), seen.end(), 0);
    for (size_t r = 0; r < node.readings.size(); ++r) {
      const RadioMapReading& x = node.readings[r];
      const std::string w = NodeWhere(j) + ".readings[" + std::to_string(r) + "]";
      const auto i = cal.FindAp(x.ap_id);
      if (!i) return Status::InvalidArgument(w + ": unknown access point '" + EscapeForMessage(x.ap_id) + "'");
      if (seen[*i]) return Status::InvalidArgument(w + ": access point '" + EscapeForMessage(x.ap_id) + "' twice in the node");
      seen[*i] = 1;
      if (!std::isfinite(x.mean_dbm) || x.mean_dbm < -200 || x.mean_dbm > 50)
        return Status::InvalidArgument(w + ": mean_dbm must be finite, in [-200, 50] dBm");
      if (!(x.var_db2 >= 0) || !std::isfinite(x.var_db2) || x.var_db2 > 1e4)
        return Status::InvalidArgument(w + ": variance_db2 must be in [0, 1e4] dB^2");
      if (x.count < 1) return Status::InvalidArgument(w + ": count must be >= 1");
      const size_t k = (*i * m->ny_ + b) * m->nx_ + a;
      m->mean_[k] = x.mean_dbm;
      count[k] = x.count;
      ss[*i] += (x.count - 1) * x.var_db2;
      dof[*i] += x.count - 1;
      nsum[*i] += x.count;
      nn[*i] += 1;
    }
  }
  m->aps_ = cal.access_points();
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

void RadioMapModel::Locate(const Vec2& q, int* a, int* b, double* u, double* v) const {
  const double fx = (q.x() - origin_.x()) / pitch_, fy = (q.y() - origin_.y()) / pitch_;
  *a = static_cast<int>(std::clamp(std::floor(fx), 0.0, static_cast<double>(nx_ - 2)));
  *b = static_cast<int>(std::clamp(std::floor(fy), 0.0, static_cast<double>(ny_ - 2)));
  *u = std::clamp(fx - *a, 0.0, 1.0);
  *v = std::clamp(fy - *b, 0.0, 1.0);
}

double RadioMapModel::Bilinear(ApIndex ap, const Vec2& q) const {
  int a, b;
  double u, v;
  Locate(q, &a, &b, &u, &v);
  return (1 - u) * (1 - v) * M(ap, a, b) + u * (1 - v) * M(ap, a + 1, b) + (1 - u) * v * M(ap, a, b + 1) +
         u * v * M(ap, a + 1, b + 1);
}

Vec2 RadioMapModel::BilinearGradient(ApIndex ap, const Vec2& q) const {
  int a, b;
  double u, v;
  Locate(q, &a, &b, &u, &v);
  const double m00 = M(ap, a, b), m10 = M(ap, a + 1, b), m01 = M(ap, a, b + 1), m11 = M(ap, a + 1, b + 1);
  return Vec2(((1 - v) * (m10 - m00) + v * (m11 - m01)) / pitch_, ((1 - u) * (m01 - m00) + u * (m11 - m10)) / pitch_);
}

double RadioMapModel::h(ApIndex ap, const Vec2& p) const {
  const Vec2 q = p.cwiseMax(lo()).cwiseMin(hi());
  if (q == p) return Bilinear(ap, p);  // (R1)
  return Bilinear(ap, q) + RssiModel::h(aps_[ap], p) - RssiModel::h(aps_[ap], q);
}

Vec2 RadioMapModel::H(ApIndex ap, const Vec2& p) const {
  const Vec2 q = p.cwiseMax(lo()).cwiseMin(hi());
  if (q == p) return BilinearGradient(ap, p);  // (R2)
  const Vec2 D((q.x() == p.x()) ? 1.0 : 0.0, (q.y() == p.y()) ? 1.0 : 0.0);
  return D.cwiseProduct(BilinearGradient(ap, q) - RssiModel::H(aps_[ap], q)) + RssiModel::H(aps_[ap], p);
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
