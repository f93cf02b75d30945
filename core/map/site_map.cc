#include "core/map/site_map.h"

#include <cmath>
#include <unordered_set>

namespace locd {
namespace {

bool Finite(const Vec2& v) { return std::isfinite(v.x()) && std::isfinite(v.y()); }

std::string Where(std::string_view what, size_t i, std::string_view id) {
  std::string s(what);
  s += "[" + std::to_string(i) + "]";
  if (!id.empty()) s += " (id '" + std::string(id) + "')";
  return s;
}

// The spatial-hash cell of coordinate v: floor(v / cell), saturated to the int32 range (and
// NaN to its low end). Converting a double beyond int64 unchecked is undefined behaviour: a tag
// at x = 1e300 or a search around a diverged estimate did that (found by tests/fuzz/site_map_fuzzer).
int64_t CellIndex(double v, double cell) {
  constexpr double kLo = -2147483648.0, kHi = 2147483647.0;
  const double c = std::floor(v / cell);
  if (!(c > kLo)) return static_cast<int64_t>(kLo);
  return static_cast<int64_t>(c < kHi ? c : kHi);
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

StatusOr<std::shared_ptr<const SiteMap>> SiteMap::Create(SiteMapSpec spec) {
  std::shared_ptr<SiteMap> m(new SiteMap());
  // Tags: grids first, explicit tags override by id.
  std::unordered_map<std::string, size_t> pos;
  for (size_t g = 0; g < spec.tag_grids.size(); ++g) {
    const TagGrid& grid = spec.tag_grids[g];
    const std::string w = Where("tag_grids", g, grid.id_prefix);
    if (!Finite(grid.origin)) return Status::InvalidArgument(w + ": origin must be finite");
    if (!(grid.pitch > 0) || !std::isfinite(grid.pitch))
      return Status::InvalidArgument(w + ": pitch must be > 0");
    if (grid.rows <= 0 || grid.cols <= 0)
      return Status::InvalidArgument(w + ": rows and cols must be > 0");
    if (static_cast<int64_t>(grid.rows) * grid.cols > 10'000'000)
      return Status::ResourceExhausted(w + ": more than 10,000,000 tags");
    if (!(grid.sigma >= 0) || !std::isfinite(grid.sigma))
      return Status::InvalidArgument(w + ": sigma must be >= 0");
    if (!Finite(grid.origin + Vec2((grid.cols - 1) * grid.pitch, (grid.rows - 1) * grid.pitch)))
      return Status::InvalidArgument(w + ": extent must be finite (origin + (cols, rows) * pitch)");
    for (int r = 0; r < grid.rows; ++r) {
      for (int c = 0; c < grid.cols; ++c) {
        Tag t{TagGrid::IdFor(grid.id_prefix, r, c),
              grid.origin + Vec2(c * grid.pitch, r * grid.pitch), grid.sigma};
        auto [it, inserted] = pos.emplace(t.id, m->tags_.size());
        if (!inserted) return Status::InvalidArgument(w + ": tag id '" + t.id + "' generated twice");
        m->tags_.push_back(std::move(t));
      }
    }
  }
  std::unordered_set<std::string> explicit_ids;
  for (size_t i = 0; i < spec.tags.size(); ++i) {
    const Tag& t = spec.tags[i];
    const std::string w = Where("tags", i, t.id);
    if (t.id.empty()) return Status::InvalidArgument(w + ": id must not be empty");
    if (!Finite(t.pos)) return Status::InvalidArgument(w + ": position must be finite");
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
    m->cells_[CellKey(CellIndex(p.x(), m->cell_), CellIndex(p.y(), m->cell_))].push_back(i);
  }

  for (size_t i = 0; i < spec.access_points.size(); ++i) {
    const AccessPoint& ap = spec.access_points[i];
    const std::string w = Where("access_points", i, ap.id);
    if (ap.id.empty()) return Status::InvalidArgument(w + ": id must not be empty");
    if (!Finite(ap.pos)) return Status::InvalidArgument(w + ": position must be finite");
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
    if (!std::isfinite(a.xmin) || !std::isfinite(a.xmax) || !std::isfinite(a.ymin) ||
        !std::isfinite(a.ymax))
      return Status::InvalidArgument(w + ": bounds must be finite");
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
    for (const Vec2& v : z.polygon)
      if (!Finite(v)) return Status::InvalidArgument(w + ": polygon vertices must be finite");
    m->zones_.push_back(z);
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
  if (!i) return Status::NotFound("unknown RFID tag id '" + std::string(id) + "'");
  return *i;
}

void SiteMap::TagsNear(const Vec2& p, double radius, std::vector<TagIndex>* out) const {
  const int64_t x0 = CellIndex(p.x() - radius, cell_), x1 = CellIndex(p.x() + radius, cell_);
  const int64_t y0 = CellIndex(p.y() - radius, cell_), y1 = CellIndex(p.y() + radius, cell_);
  const double r2 = radius * radius;
  for (int64_t cx = x0; cx <= x1; ++cx) {
    for (int64_t cy = y0; cy <= y1; ++cy) {
      auto it = cells_.find(CellKey(cx, cy));
      if (it == cells_.end()) continue;
      for (TagIndex i : it->second)
        if ((tags_[i].pos - p).squaredNorm() <= r2) out->push_back(i);
    }
  }
}

std::optional<ApIndex> SiteMap::FindAp(std::string_view id) const {
  auto it = ap_by_id_.find(std::string(id));
  if (it == ap_by_id_.end()) return std::nullopt;
  return it->second;
}

StatusOr<ApIndex> SiteMap::ResolveAp(std::string_view id) const {
  auto i = FindAp(id);
  if (!i) return Status::NotFound("unknown Wi-Fi access point id '" + std::string(id) + "'");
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
