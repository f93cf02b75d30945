// The map of one site (a warehouse floor): RFID floor tags, Wi-Fi access points,
// storage areas with a velocity constraint (paper 2, eq. 14/26), and zones.
//
// Thread safety: a SiteMap is immutable after Create(); share it as
// std::shared_ptr<const SiteMap> between threads. Replacing a map means building
// a new one and swapping the pointer.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "core/common/geometry.h"
#include "core/common/status.h"

namespace locd {

class RadioMapModel;  // core/models/radio_map_model.h

using TagIndex = uint32_t;
using ApIndex = uint32_t;

struct Tag {
  std::string id;     // e.g. the ISO 15693 UID
  Vec2 pos;           // site frame, m
  double sigma = 0;   // placement standard deviation, m (0 = use the reader's R only)
};

// A regular grid of tags. Tag (row r, col c) is at origin + (c * pitch, r * pitch)
// and has the id  id_prefix + r + "-" + c  (e.g. "T12-7").
struct TagGrid {
  std::string id_prefix = "T";
  Vec2 origin{0, 0};
  double pitch = 0.25;
  int rows = 0;
  int cols = 0;
  double sigma = 0;
  static std::string IdFor(std::string_view prefix, int row, int col);
};

struct AccessPoint {
  std::string id;   // BSSID
  Vec2 pos;         // site frame, m
  double a_dbm = -40;  // A_i: RSSI at 1 m (paper 2, eq. 4)
  double n = 2.0;      // path-loss exponent
  double r_db2 = 1.0;  // measurement variance R, dB^2
};

// Which velocity component a storage area constrains to ~0 (paper 2, eq. 14 and 26):
// kVx for shelves parallel to the y axis (D = [0 0 1 0 0]), kVy for shelves parallel to x.
enum class ConstrainedVelocity { kVx, kVy };

struct StorageArea {
  std::string id;
  double xmin = 0, xmax = 0, ymin = 0, ymax = 0;
  ConstrainedVelocity constrained = ConstrainedVelocity::kVx;
  double sigma = 1.0;  // std of the constrained velocity, m/s (paper 2: sigma^2 = 1 m^2/s^2)
  bool Contains(const Vec2& p) const {
    return p.x() >= xmin && p.x() <= xmax && p.y() >= ymin && p.y() <= ymax;
  }
};

struct Zone {
  std::string id;
  std::vector<Vec2> polygon;  // simple polygon, either orientation, >= 3 vertices
  // Returns true iff p is inside the polygon (even-odd rule; points on an edge count as inside
  // for axis-aligned edges only by accident — callers must not rely on edge membership).
  bool Contains(const Vec2& p) const;
};

// A fingerprint survey node (issue 9 §3): the statistics of the RSSI scans taken at one position,
// per access point that was heard there.
struct RadioMapReading {
  std::string ap_id;
  double mean_dbm = 0;  // mean RSSI, dBm
  double var_db2 = 0;   // sample variance, dB² (0 with one scan)
  int count = 0;        // scans that heard the AP here, >= 1
};
struct RadioMapNode {
  Vec2 pos;  // on the grid: origin (the nodes' minimum x, y) + (a, b) pitch
  std::vector<RadioMapReading> readings;
};
// The site's radio map: the survey on a regular grid, from which SiteMap::Create builds the
// fingerprint measurement model (core/models/radio_map_model.h) with the map's calibrated
// access points (nodes where an AP was not heard use its path-loss model). It is part of the
// map, so it is versioned, stored and replaced with it.
struct RadioMapSpec {
  double pitch = 0;  // grid pitch, m
  std::vector<RadioMapNode> nodes;
  size_t ReadingCount() const;
};

// Everything needed to build a map; SiteMap::Create validates it.
struct SiteMapSpec {
  std::vector<Tag> tags;           // explicit tags
  std::vector<TagGrid> tag_grids;  // expanded into tags; an explicit tag with the same id
                                   // overrides the grid's (explicit exceptions)
  std::vector<std::string> removed_tags;  // grid tags known to be missing/broken
  std::vector<AccessPoint> access_points;
  std::vector<StorageArea> storage_areas;
  std::vector<Zone> zones;
  std::optional<RadioMapSpec> radio_map;

  // Tags the spec declares: the explicit ones plus rows x cols of every grid with both > 0
  // (before overrides and removals) — what the map limit and the tenant's max_map_tags count.
  int64_t DeclaredTagCount() const;
};

class SiteMap {
 public:
  // Limits of one map (a tenant's quotas may be lower). Every coordinate is within
  // +-kMaxCoordinate metres of the site origin (a warehouse is far smaller; the bound keeps
  // the spatial hash's cell indices exact and every distance finite).
  static constexpr double kMaxCoordinate = 1e6;
  static constexpr int64_t kMaxTags = 10'000'000;  // over all grids and explicit tags
  static constexpr size_t kMaxAccessPoints = 10'000;
  static constexpr size_t kMaxStorageAreas = 10'000;
  static constexpr size_t kMaxZones = 10'000;
  static constexpr size_t kMaxZoneVertices = 1'000;
  // A radio map: readings over all nodes, and grid values (nodes x access points) of its model.
  static constexpr size_t kMaxRadioMapReadings = 2'000'000;
  static constexpr double kMaxRadioMapCells = 4e6;  // 32 MB of means

  // Validates the spec (finite coordinates within kMaxCoordinate, unique ids, positive pitch
  // and sizes, xmin < xmax, sigma > 0, zones simple polygons of >= 3 vertices with an area,
  // the limits above; a radio map's nodes on its grid with known access points, finite means,
  // variances >= 0 and counts >= 1) and builds the lookups and the radio map model. Errors name the offending element, e.g.
  // "access_points[2] (id 'ap3'): n must be > 0"; a limit exceeded is RESOURCE_EXHAUSTED.
  static StatusOr<std::shared_ptr<const SiteMap>> Create(SiteMapSpec spec);

  SiteMap(const SiteMap&) = delete;
  SiteMap& operator=(const SiteMap&) = delete;

  const std::vector<Tag>& tags() const { return tags_; }
  const Tag& tag(TagIndex i) const { return tags_[i]; }
  std::optional<TagIndex> FindTag(std::string_view id) const;
  // As FindTag, but NOT_FOUND naming the id.
  StatusOr<TagIndex> ResolveTag(std::string_view id) const;
  // Appends to `out` the indices of tags within `radius` of `p` (uses a spatial hash), at most
  // `limit` of them: returns false iff it stopped at the limit. The cost is bounded by the
  // map, whatever the radius: the cells searched are clipped to the tags' extent, and past as
  // many cells as there are tags every tag is tested instead (charged to the WorkBudget).
  // Nothing for a non-finite p or radius.
  bool TagsNear(const Vec2& p, double radius, std::vector<TagIndex>* out, size_t limit = SIZE_MAX) const;

  const std::vector<AccessPoint>& access_points() const { return aps_; }
  const AccessPoint& access_point(ApIndex i) const { return aps_[i]; }
  std::optional<ApIndex> FindAp(std::string_view id) const;
  StatusOr<ApIndex> ResolveAp(std::string_view id) const;

  const std::vector<StorageArea>& storage_areas() const { return areas_; }
  const std::vector<Zone>& zones() const { return zones_; }
  const Zone* FindZone(std::string_view id) const;
  // Appends the indices of the zones that contain p.
  void ZonesContaining(const Vec2& p, std::vector<size_t>* out) const;

  // The fingerprint model built from spec().radio_map; null when the map has none.
  const std::shared_ptr<const RadioMapModel>& radio_map() const { return radio_map_; }

  // The spec this map was built from (for serialization and the API).
  const SiteMapSpec& spec() const { return spec_; }

 private:
  SiteMap() = default;
  static int64_t CellKey(int64_t cx, int64_t cy) { return (cx << 32) ^ (cy & 0xffffffff); }

  // Constant after construction.
  SiteMapSpec spec_;
  std::vector<Tag> tags_;
  std::unordered_map<std::string, TagIndex> tag_by_id_;
  double cell_ = 0.5;
  std::unordered_map<int64_t, std::vector<TagIndex>> cells_;
  int64_t cx_min_ = 0, cx_max_ = -1, cy_min_ = 0, cy_max_ = -1;  // cells holding tags (empty: none)
  std::vector<AccessPoint> aps_;
  std::unordered_map<std::string, ApIndex> ap_by_id_;
  std::vector<StorageArea> areas_;
  std::vector<Zone> zones_;
  std::shared_ptr<const RadioMapModel> radio_map_;
};

}  // namespace locd
