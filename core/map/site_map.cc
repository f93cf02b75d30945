#include "core/map/site_map.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_set>

#include "core/common/text.h"
#include "core/common/work_budget.h"
#include "core/models/radio_map_model.h"

namespace locd {
namespace {

bool Finite(const Vec2& v) { return std::isfinite(v.x()) && std::isfinite(v.y()); }

// Finite and within the site's coordinate bound.
bool InSite(double v) { return std::isfinite(v) && std::fabs(v) <= SiteMap::kMaxCoordinate; }
bool InSite(const Vec2& v) { return InSite(v.x()) && InSite(v.y()); }
std::string BoundText() { return "finite and within +-1e6 m"; }

double Cross(const Vec2& a, const Vec2& b) { return a.x() * b.y() - a.y() * b.x(); }

// Proper or touching intersection of segments ab and cd.
bool SegmentsMeet(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d) {
  const double d1 = Cross(b - a, c - a), d2 = Cross(b - a, d - a);
  const double d3 = Cross(d - c, a - c), d4 = Cross(d - c, b - c);
  if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) && ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0))) return true;
  auto on = [](const Vec2& p, const Vec2& q, const Vec2& r, double cr) {  // r on segment pq, given collinear
    return cr == 0 && std::min(p.x(), q.x()) <= r.x() && r.x() <= std::max(p.x(), q.x()) &&
           std::min(p.y(), q.y()) <= r.y() && r.y() <= std::max(p.y(), q.y());
  };
  return on(a, b, c, d1) || on(a, b, d, d2) || on(c, d, a, d3) || on(c, d, b, d4);
}

// OK iff the polygon is simple (no two non-adjacent edges meet, no repeated vertex) and has an
// area; O(n^2) with n <= kMaxZoneVertices.
Status CheckSimplePolygon(const std::vector<Vec2>& poly, const std::string& w) {
  const size_t n = poly.size();
  for (size_t i = 0; i < n; ++i) {
    if (poly[i] == poly[(i + 1) % n]) return Status::InvalidArgument(w + ": polygon repeats vertex " + std::to_string(i));
    for (size_t j = i + 1; j < n; ++j) {
      const bool adjacent = j == i + 1 || (i == 0 && j == n - 1);
      if (adjacent) continue;
      if (SegmentsMeet(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n]))
        return Status::InvalidArgument(w + ": polygon is self-intersecting (edges " + std::to_string(i) + " and " +
                                       std::to_string(j) + ")");
    }
  }
  double area2 = 0;
  for (size_t i = 0; i < n; ++i) area2 += Cross(poly[i], poly[(i + 1) % n]);
  double extent = 0;
  for (const Vec2& v : poly) extent = std::max(extent, v.cwiseAbs().maxCoeff());
  if (!(std::fabs(area2) > 1e-12 * std::max(1.0, extent * extent)))
    return Status::InvalidArgument(w + ": polygon has no area (degenerate)");
  return Status::Ok();
}

std::string Where(std::string_view what, size_t i, std::string_view id) {
  std::string s(what);
  s += "[" + std::to_string(i) + "]";
  if (!id.empty()) s += " (id '" + EscapeForMessage(id) + "')";
  return s;
}

}  // namespace

std::string TagGrid::IdFor(std::string_view prefix, int row, int col) {
  std::string s(prefix);
  s += std::to_string(row);
  s += '-';
  s += std::to_string(col);
  return s;
}

bool Zone::Contains(const Vec2& p) const {
  bool inside = false;
  const size_t n = polygon.size();
  for (size_t i = 0, j = n - 1; i < n; j = i++) {
    const Vec2& a = polygon[i];
    const Vec2& b = polygon[j];
    if ((a.y() > p.y()) != (b.y() > p.y())) {
      const double x = (b.x() - a.x()) * (p.y() - a.y()) / (b.y() - a.y()) + a.x();
      if (p.x() < x) inside = !inside;
    }
  }
  return inside;
}

int64_t SiteMapSpec::DeclaredTagCount() const {
  int64_t n = static_cast<int64_t>(tags.size());
  for (const TagGrid& g : tag_grids) {
    if (g.rows <= 0 || g.cols <= 0) continue;
    const int64_t grid = static_cast<int64_t>(g.rows) * g.cols;  // each factor < 2^31: exact
    n = grid > std::numeric_limits<int64_t>::max() - n ? std::numeric_limits<int64_t>::max() : n + grid;  // saturates
  }
  return n;
}

size_t RadioMapSpec::ReadingCount() const {
  size_t n = 0;
  for (const RadioMapNode& node : nodes) n += node.readings.size();
  return n;
}

StatusOr<std::shared_ptr<const SiteMap>> SiteMap::Create(SiteMapSpec spec) {
  std::shared_ptr<SiteMap> m(new SiteMap());
  // Tags: grids first, explicit tags override by id.
  std::unordered_map<std::string, size_t> pos;
  if (spec.DeclaredTagCount() > kMaxTags)
    return Status::ResourceExhausted("map: more than 10,000,000 tags (" + std::to_string(spec.DeclaredTagCount()) +
                                     " over the tag grids and the explicit tags)");
  if (spec.access_points.size() > kMaxAccessPoints)
    return Status::ResourceExhausted("map: more than 10,000 access_points");
  if (spec.storage_areas.size() > kMaxStorageAreas)
    return Status::ResourceExhausted("map: more than 10,000 storage_areas");
  if (spec.zones.size() > kMaxZones) return Status::ResourceExhausted("map: more than 10,000 zones");
  for (size_t g = 0; g < spec.tag_grids.size(); ++g) {
    const TagGrid& grid = spec.tag_grids[g];
    const std::string w = Where("tag_grids", g, grid.id_prefix);
    if (!InSite(grid.origin)) return Status::InvalidArgument(w + ": origin must be " + BoundText());
    if (!(grid.pitch > 0) || !std::isfinite(grid.pitch))
      return Status::InvalidArgument(w + ": pitch must be > 0");
    if (grid.rows <= 0 || grid.cols <= 0)
      return Status::InvalidArgument(w + ": rows and cols must be > 0");
    if (!InSite(grid.origin + Vec2((grid.cols - 1) * grid.pitch, (grid.rows - 1) * grid.pitch)))
      return Status::InvalidArgument(w + ": the grid's far corner must be " + BoundText());
    if (!(grid.sigma >= 0) || !std::isfinite(grid.sigma))
      return Status::InvalidArgument(w + ": sigma must be >= 0");
    for (int r = 0; r < grid.rows; ++r) {
      for (int c = 0; c < grid.cols; ++c) {
        Tag t{TagGrid::IdFor(grid.id_prefix, r, c),
              grid.origin + Vec2(c * grid.pitch, r * grid.pitch), grid.sigma};
        auto [it, inserted] = pos.emplace(t.id, m->tags_.size());
        if (!inserted) return Status::InvalidArgument(w + ": tag id '" + EscapeForMessage(t.id) + "' generated twice");
        m->tags_.push_back(std::move(t));
      }
    }
  }
  std::unordered_set<std::string> explicit_ids;
  for (size_t i = 0; i < spec.tags.size(); ++i) {
    const Tag& t = spec.tags[i];
    const std::string w = Where("tags", i, t.id);
    if (t.id.empty()) return Status::InvalidArgument(w + ": id must not be empty");
    if (!InSite(t.pos)) return Status::InvalidArgument(w + ": position must be " + BoundText());
    if (!(t.sigma >= 0) || !std::isfinite(t.sigma))
      return Status::InvalidArgument(w + ": sigma must be >= 0");
    if (!explicit_ids.insert(t.id).second)
      return Status::InvalidArgument(w + ": duplicate tag id");
    auto it = pos.find(t.id);
    if (it != pos.end()) {
      m->tags_[it->second] = t;
    } else {
      pos.emplace(t.id, m->tags_.size());
      m->tags_.push_back(t);
    }
  }
  if (!spec.removed_tags.empty()) {
    std::unordered_set<std::string> removed(spec.removed_tags.begin(), spec.removed_tags.end());
    std::vector<Tag> kept;
    kept.reserve(m->tags_.size());
    for (auto& t : m->tags_)
      if (!removed.count(t.id)) kept.push_back(std::move(t));
    m->tags_ = std::move(kept);
  }
  for (TagIndex i = 0; i < m->tags_.size(); ++i) {
    m->tag_by_id_.emplace(m->tags_[i].id, i);
    const Vec2& p = m->tags_[i].pos;
    const auto cx = static_cast<int64_t>(std::floor(p.x() / m->cell_));
    const auto cy = static_cast<int64_t>(std::floor(p.y() / m->cell_));
    m->cells_[CellKey(cx, cy)].push_back(i);
    if (i == 0) {
      m->cx_min_ = m->cx_max_ = cx;
      m->cy_min_ = m->cy_max_ = cy;
    }
    m->cx_min_ = std::min(m->cx_min_, cx);
    m->cx_max_ = std::max(m->cx_max_, cx);
    m->cy_min_ = std::min(m->cy_min_, cy);
    m->cy_max_ = std::max(m->cy_max_, cy);
  }

  for (size_t i = 0; i < spec.access_points.size(); ++i) {
    const AccessPoint& ap = spec.access_points[i];
    const std::string w = Where("access_points", i, ap.id);
    if (ap.id.empty()) return Status::InvalidArgument(w + ": id must not be empty");
    if (!InSite(ap.pos)) return Status::InvalidArgument(w + ": position must be " + BoundText());
    if (!std::isfinite(ap.a_dbm)) return Status::InvalidArgument(w + ": a_dbm must be finite");
    if (!(ap.n > 0) || !std::isfinite(ap.n)) return Status::InvalidArgument(w + ": n must be > 0");
    if (!(ap.r_db2 > 0) || !std::isfinite(ap.r_db2))
      return Status::InvalidArgument(w + ": r_db2 must be > 0");
    if (!m->ap_by_id_.emplace(ap.id, static_cast<ApIndex>(m->aps_.size())).second)
      return Status::InvalidArgument(w + ": duplicate access point id");
    m->aps_.push_back(ap);
  }
  for (size_t i = 0; i < spec.storage_areas.size(); ++i) {
    const StorageArea& a = spec.storage_areas[i];
    const std::string w = Where("storage_areas", i, a.id);
    if (!InSite(a.xmin) || !InSite(a.xmax) || !InSite(a.ymin) || !InSite(a.ymax))
      return Status::InvalidArgument(w + ": bounds must be " + BoundText());
    if (!(a.xmin < a.xmax) || !(a.ymin < a.ymax))
      return Status::InvalidArgument(w + ": need xmin < xmax and ymin < ymax");
    if (!(a.sigma > 0) || !std::isfinite(a.sigma))
      return Status::InvalidArgument(w + ": sigma must be > 0");
    m->areas_.push_back(a);
  }
  std::unordered_set<std::string> zone_ids;
  for (size_t i = 0; i < spec.zones.size(); ++i) {
    const Zone& z = spec.zones[i];
    const std::string w = Where("zones", i, z.id);
    if (z.id.empty()) return Status::InvalidArgument(w + ": id must not be empty");
    if (!zone_ids.insert(z.id).second) return Status::InvalidArgument(w + ": duplicate zone id");
    if (z.polygon.size() < 3) return Status::InvalidArgument(w + ": polygon needs >= 3 vertices");
    if (z.polygon.size() > kMaxZoneVertices)
      return Status::ResourceExhausted(w + ": polygon has more than 1,000 vertices");
    for (const Vec2& v : z.polygon)
      if (!InSite(v)) return Status::InvalidArgument(w + ": polygon vertices must be " + BoundText());
    LOCD_RETURN_IF_ERROR(CheckSimplePolygon(z.polygon, w));
    m->zones_.push_back(z);
  }
  if (spec.radio_map) {
    LOCD_ASSIGN_OR_RETURN(m->radio_map_, RadioMapModel::Create(*m, *spec.radio_map));
  }
  m->spec_ = std::move(spec);
  return std::shared_ptr<const SiteMap>(std::move(m));
}

std::optional<TagIndex> SiteMap::FindTag(std::string_view id) const {
  auto it = tag_by_id_.find(std::string(id));
  if (it == tag_by_id_.end()) return std::nullopt;
  return it->second;
}

StatusOr<TagIndex> SiteMap::ResolveTag(std::string_view id) const {
  auto i = FindTag(id);
  if (!i) return Status::NotFound("unknown RFID tag id '" + EscapeForMessage(id) + "'");
  return *i;
}

bool SiteMap::TagsNear(const Vec2& p, double radius, std::vector<TagIndex>* out, size_t limit) const {
  if (!Finite(p) || !std::isfinite(radius) || radius < 0 || tags_.empty()) return true;
  const double r2 = radius * radius;
  size_t found = 0;
  auto take = [&](TagIndex i) {
    if ((tags_[i].pos - p).squaredNorm() > r2) return true;
    if (found == limit) return false;
    out->push_back(i);
    ++found;
    return true;
  };
  // Cells of the query box, clipped to the cells that hold tags (so the indices stay small).
  auto cell = [&](double v) { return std::floor(v / cell_); };
  const double x0 = std::max(cell(p.x() - radius), static_cast<double>(cx_min_));
  const double x1 = std::min(cell(p.x() + radius), static_cast<double>(cx_max_));
  const double y0 = std::max(cell(p.y() - radius), static_cast<double>(cy_min_));
  const double y1 = std::min(cell(p.y() + radius), static_cast<double>(cy_max_));
  if (x0 > x1 || y0 > y1) return true;
  if ((x1 - x0 + 1) * (y1 - y0 + 1) > static_cast<double>(tags_.size())) {
    WorkBudget::Charge(tags_.size());  // more cells than tags: test every tag
    for (TagIndex i = 0; i < tags_.size(); ++i)
      if (!take(i)) return false;
    return true;
  }
  WorkBudget::Charge(static_cast<uint64_t>((x1 - x0 + 1) * (y1 - y0 + 1)));
  for (auto cx = static_cast<int64_t>(x0); cx <= static_cast<int64_t>(x1); ++cx) {
    for (auto cy = static_cast<int64_t>(y0); cy <= static_cast<int64_t>(y1); ++cy) {
      auto it = cells_.find(CellKey(cx, cy));
      if (it == cells_.end()) continue;
      WorkBudget::Charge(it->second.size());
      for (TagIndex i : it->second)
        if (!take(i)) return false;
    }
  }
  return true;
}

std::optional<ApIndex> SiteMap::FindAp(std::string_view id) const {
  auto it = ap_by_id_.find(std::string(id));
  if (it == ap_by_id_.end()) return std::nullopt;
  return it->second;
}

StatusOr<ApIndex> SiteMap::ResolveAp(std::string_view id) const {
  auto i = FindAp(id);
  if (!i) return Status::NotFound("unknown Wi-Fi access point id '" + EscapeForMessage(id) + "'");
  return *i;
}

const Zone* SiteMap::FindZone(std::string_view id) const {
  for (const Zone& z : zones_)
    if (z.id == id) return &z;
  return nullptr;
}

void SiteMap::ZonesContaining(const Vec2& p, std::vector<size_t>* out) const {
  for (size_t i = 0; i < zones_.size(); ++i)
    if (zones_[i].Contains(p)) out->push_back(i);
}

}  // namespace locd
