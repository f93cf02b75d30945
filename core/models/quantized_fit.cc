#include "core/models/quantized_fit.h"

#include <cmath>
#include <map>
#include <mutex>
#include <numbers>
#include <tuple>

namespace locd {

QuantizedFit::QuantizedFit(const DetectionRegion& region) {
  constexpr int kColumns = 4096;
  const double bx = region.HalfWidth(Vec2(1, 0));
  // Zeroth, first and second moments of the indicator of A. Columns at x = -bx cos(pi s),
  // s on a midpoint grid, dx = bx pi sin(pi s) ds: clusters columns at the ends, where a
  // round border makes the chord length vary fastest (spectral accuracy for the disk).
  double m0 = 0, mx = 0, my = 0, mxx = 0, mxy = 0, myy = 0;
  for (int k = 0; k < kColumns; ++k) {
    const double sk = (k + 0.5) / kColumns;
    const double x = -bx * std::cos(std::numbers::pi * sk);
    const double dx = bx * std::numbers::pi * std::sin(std::numbers::pi * sk) / kColumns;
    double y0, y1;
    if (!region.Chord(Vec2(x, 0), Vec2(0, 1), &y0, &y1)) continue;
    const double l = y1 - y0;                                  // int dy
    const double iy = 0.5 * (y1 * y1 - y0 * y0);               // int y dy
    const double iyy = (y1 * y1 * y1 - y0 * y0 * y0) / 3.0;    // int y^2 dy
    m0 += l * dx;
    mx += x * l * dx;
    my += iy * dx;
    mxx += x * x * l * dx;
    mxy += x * iy * dx;
    myy += iyy * dx;
  }
  area_ = m0;
  mu_ = Vec2(mx / m0, my / m0);
  Sigma_ << mxx / m0 - mu_.x() * mu_.x(), mxy / m0 - mu_.x() * mu_.y(),
            mxy / m0 - mu_.x() * mu_.y(), myy / m0 - mu_.y() * mu_.y();
}

QuantizedFit QuantizedFit::Of(const DetectionRegion& region) {
  using Key = std::tuple<int, double, double, double>;
  constexpr size_t kMaxEntries = 256;  // distinct reader geometries kept; beyond, computed anew
  static std::mutex mu;
  static std::map<Key, QuantizedFit> cache;
  const Key key{static_cast<int>(region.shape()), region.radius(), region.width(), region.height()};
  {
    std::lock_guard<std::mutex> l(mu);
    auto it = cache.find(key);
    if (it != cache.end()) return it->second;
  }
  QuantizedFit fit(region);
  std::lock_guard<std::mutex> l(mu);
  if (cache.size() < kMaxEntries) cache.emplace(key, fit);
  return fit;
}

}  // namespace locd
