// Fuzzes site-map creation from the wire: SiteMap proto bytes -> convert::SiteMapFromProto ->
// SiteMap::Create (core/map/site_map.h), then the lookups every event uses.
//
// Properties beyond "no crash": every tag of a created map is found by its id and by a
// TagsNear search at its own position; every access point by its id; a map with a radio map
// has its model, whose means, gradients and noise are finite at every survey node and whose
// best match of a node's own readings lies on the grid; the map's spec goes
// through the wire and back unchanged (SiteMapFromProto(SiteMapSpecToProto(s)) == s).
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "core/map/site_map.h"
#include "core/models/radio_map_model.h"
#include "locd/v1/resources.pb.h"
#include "proto/convert/convert.h"
#include "tests/fuzz/fuzz_proto.h"
#include "tests/fuzz/fuzz_util.h"

namespace locd::fuzz {
namespace {

std::string SpecBytes(const SiteMapSpec& s) {
  return BytesOf<v1::SiteMap>([&](v1::SiteMap* p) { convert::SiteMapSpecToProto(s, p); });
}

void TestOne(const uint8_t* data, size_t size) {
  v1::SiteMap pb;
  if (!ParseInput(data, size, &pb)) return;
  auto spec = convert::SiteMapFromProto(pb);
  if (!spec.ok()) return;
  if (TagsAskedFor(*spec) > kMaxTags) return;
  auto created = SiteMap::Create(*spec);
  if (!created.ok()) {
    FUZZ_CHECK(!created.status().message().empty(), "empty error message");
    return;
  }
  const SiteMap& map = **created;
  std::vector<TagIndex> near;
  for (TagIndex i = 0; i < map.tags().size(); ++i) {
    const Tag& t = map.tag(i);
    auto found = map.FindTag(t.id);
    FUZZ_CHECK(found && *found == i, "tag '" + t.id + "' not found by id");
    near.clear();
    map.TagsNear(t.pos, 0.01, &near);
    FUZZ_CHECK(std::find(near.begin(), near.end(), i) != near.end(), "tag '" + t.id + "' not near its own position");
  }
  for (ApIndex i = 0; i < map.access_points().size(); ++i) {
    auto found = map.FindAp(map.access_point(i).id);
    FUZZ_CHECK(found && *found == i, "access point '" + map.access_point(i).id + "' not found by id");
  }
  FUZZ_CHECK((map.radio_map() != nullptr) == map.spec().radio_map.has_value(), "radio map model present iff spec has one");
  if (const RadioMapModel* rm = map.radio_map().get()) {
    FUZZ_CHECK(rm->access_points() == map.access_points().size(), "radio map model over another AP set");
    const Vec2 lo = rm->lo(), hi = rm->hi();
    for (const RadioMapNode& node : map.spec().radio_map->nodes) {
      WifiScan scan;
      for (const RadioMapReading& r : node.readings) {
        const auto ap = map.FindAp(r.ap_id);
        FUZZ_CHECK(ap.has_value(), "radio map reading of an unknown AP '" + r.ap_id + "' accepted");
        const double h = rm->h(*ap, node.pos);
        const Vec2 g = rm->H(*ap, node.pos);
        FUZZ_CHECK(std::isfinite(h) && g.allFinite(), "radio map mean or gradient not finite at a node");
        FUZZ_CHECK(std::isfinite(rm->white_var(*ap)) && rm->white_var(*ap) >= 0 && std::isfinite(rm->correlated_var(*ap)) &&
                       rm->correlated_var(*ap) >= 0,
                   "radio map noise not a finite variance");
        scan.readings.push_back(WifiReading{*ap, r.mean_dbm});
      }
      const Vec2 m = rm->BestMatch(scan);
      const double tol = 1e-9 * std::max(1.0, hi.cwiseAbs().maxCoeff());
      FUZZ_CHECK(m.allFinite() && (m.array() >= lo.array() - tol).all() && (m.array() <= hi.array() + tol).all(),
                 "radio map best match off the grid");
    }
  }
  std::vector<size_t> zones;
  for (const auto& z : map.zones())
    for (const auto& v : z.polygon) map.ZonesContaining(v, &zones);

  auto back = convert::SiteMapFromProto([&] {
    v1::SiteMap p;
    convert::SiteMapSpecToProto(map.spec(), &p);
    return p;
  }());
  FUZZ_CHECK(back.ok(), "the map's own spec does not convert back: " + back.status().ToString());
  FUZZ_CHECK(SpecBytes(*back) == SpecBytes(map.spec()), "map spec round trip differs");
}

}  // namespace
}  // namespace locd::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  locd::fuzz::TestOne(data, size);
  return 0;
}
