#include "core/calib/fingerprint.h"

#include <algorithm>
#include <map>
#include <utility>

namespace locd {

StatusOr<RadioMap> RadioMap::FromSamples(const SiteMap& map, const std::vector<RssiSample>& samples) {
  RadioMap rm;
  rm.n_aps_ = map.access_points().size();
  std::map<std::pair<double, double>, size_t> index;  // position -> point
  std::vector<std::vector<double>> sum, sum2;
  for (size_t s = 0; s < samples.size(); ++s) {
    const RssiSample& x = samples[s];
    if (!x.pos.allFinite() || !std::isfinite(x.rssi_dbm))
      return Status::InvalidArgument("sample " + std::to_string(s) + ": not finite");
    const auto ap = map.FindAp(x.ap_id);
    if (!ap) {
      ++rm.skipped_;
      continue;
    }
    auto [it, fresh] = index.emplace(std::make_pair(x.pos.x(), x.pos.y()), rm.points_.size());
    if (fresh) {
      rm.points_.push_back({x.pos, std::vector<double>(rm.n_aps_, kNotHeard),
                            std::vector<double>(rm.n_aps_, kNotHeard), std::vector<int>(rm.n_aps_, 0)});
      sum.emplace_back(rm.n_aps_, 0.0);
      sum2.emplace_back(rm.n_aps_, 0.0);
    }
    const size_t j = it->second;
    sum[j][*ap] += x.rssi_dbm;
    sum2[j][*ap] += x.rssi_dbm * x.rssi_dbm;
    ++rm.points_[j].count[*ap];
  }
  if (rm.points_.empty()) return Status::FailedPrecondition("radio map: no sample of an access point of the map");
  for (size_t j = 0; j < rm.points_.size(); ++j) {
    Point& p = rm.points_[j];
    for (size_t i = 0; i < rm.n_aps_; ++i) {
      const int n = p.count[i];
      if (n == 0) continue;
      p.mean[i] = sum[j][i] / n;
      p.var[i] = n > 1 ? std::max(0.0, (sum2[j][i] - n * p.mean[i] * p.mean[i]) / (n - 1)) : 0.0;
    }
  }
  return rm;
}

RadioMapSpec RadioMap::ToSpec(const SiteMap& map, double pitch) const {
  RadioMapSpec spec;
  spec.pitch = pitch;
  spec.nodes.reserve(points_.size());
  for (const Point& p : points_) {
    RadioMapNode node{p.pos, {}};
    for (size_t i = 0; i < n_aps_ && i < map.access_points().size(); ++i)
      if (p.count[i] > 0) node.readings.push_back({map.access_point(static_cast<ApIndex>(i)).id, p.mean[i], p.var[i], p.count[i]});
    spec.nodes.push_back(std::move(node));
  }
  return spec;
}

Status AddRadioMap(const std::vector<RssiSample>& samples, double pitch, SiteMapSpec* spec, size_t* skipped) {
  spec->radio_map.reset();
  LOCD_ASSIGN_OR_RETURN(std::shared_ptr<const SiteMap> map, SiteMap::Create(*spec));
  LOCD_ASSIGN_OR_RETURN(RadioMap radio, RadioMap::FromSamples(*map, samples));
  spec->radio_map = radio.ToSpec(*map, pitch);
  if (skipped != nullptr) *skipped = radio.skipped();
  return Status::Ok();
}

StatusOr<Vec2> RadioMap::Wknn(const std::vector<double>& query, int k) const {
  if (query.size() != n_aps_)
    return Status::InvalidArgument("wknn: query has " + std::to_string(query.size()) + " values, the map " +
                                   std::to_string(n_aps_) + " access points");
  if (k < 1) return Status::InvalidArgument("wknn: k must be >= 1");
  if (std::none_of(query.begin(), query.end(), [](double v) { return std::isfinite(v); }))
    return Status::FailedPrecondition("wknn: the query heard no access point");
  std::vector<std::pair<double, size_t>> d;
  d.reserve(points_.size());
  for (size_t j = 0; j < points_.size(); ++j) {
    double s = 0;
    for (size_t i = 0; i < n_aps_; ++i) {
      const bool qh = std::isfinite(query[i]), ph = std::isfinite(points_[j].mean[i]);
      if (!qh && !ph) continue;
      const double e = (qh ? query[i] : kFloorDbm) - (ph ? points_[j].mean[i] : kFloorDbm);  // (W1)
      s += e * e;
    }
    d.emplace_back(std::sqrt(s), j);
  }
  const size_t kk = std::min<size_t>(static_cast<size_t>(k), d.size());
  std::partial_sort(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(kk), d.end());
  Vec2 p = Vec2::Zero();
  double wsum = 0;
  for (size_t m = 0; m < kk; ++m) {
    const double w = 1.0 / (d[m].first + 1e-6);  // (W2)
    p += w * points_[d[m].second].pos;
    wsum += w;
  }
  return Vec2(p / wsum);
}

}  // namespace locd
