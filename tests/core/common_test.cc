#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/common/geometry.h"
#include "core/events/events.h"
#include "core/map/site_map.h"

namespace locd {
namespace {

std::shared_ptr<const SiteMap> SmallMap() {
  SiteMapSpec spec;
  spec.tag_grids.push_back({"T", {0, 0}, 0.25, 4, 5, 0.0});
  spec.tags.push_back({"special", {10, 10}, 0.002});
  spec.access_points.push_back({"ap1", {1, 2}, -40, 3.0, 1.0});
  spec.zones.push_back({"dock", {{0, 0}, {1, 0}, {1, 1}, {0, 1}}});
  auto m = SiteMap::Create(spec);
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  return *m;
}

TEST(Geometry, WrapAngle) {
  EXPECT_NEAR(WrapAngle(3 * M_PI), -M_PI, 1e-12);
  EXPECT_NEAR(WrapAngle(-0.5), -0.5, 1e-12);
  EXPECT_NEAR(WrapAngle(2 * M_PI + 0.1), 0.1, 1e-12);
}

TEST(Geometry, AntennaTransformRoundTrip) {
  const Pose2 vehicle{1.0, 2.0, 0.7};
  const Pose2 antenna{0.3, -0.1, 0.25};
  const Vec2 t(1.5, 2.2);
  const Vec2 z = WorldToAntenna(vehicle, antenna, t);
  EXPECT_TRUE(AntennaToWorld(vehicle, antenna, z).isApprox(t, 1e-12));
  // Matches the homogeneous form of paper 1 eq. 2.
  const Mat3 TA = InverseTransformMatrix(antenna);
  const Mat3 TV = InverseTransformMatrix(vehicle);
  const Eigen::Vector3d zh = TA * TV * Eigen::Vector3d(t.x(), t.y(), 1);
  EXPECT_NEAR(zh.x(), z.x(), 1e-12);
  EXPECT_NEAR(zh.y(), z.y(), 1e-12);
}

TEST(SiteMap, GridAndExplicitTags) {
  auto m = SmallMap();
  EXPECT_EQ(m->tags().size(), 21u);
  auto i = m->FindTag("T2-3");
  ASSERT_TRUE(i.has_value());
  EXPECT_TRUE(m->tag(*i).pos.isApprox(Vec2(0.75, 0.5)));
  EXPECT_FALSE(m->ResolveTag("nope").ok());
  std::vector<TagIndex> near;
  m->TagsNear({0.5, 0.5}, 0.26, &near);
  EXPECT_EQ(near.size(), 5u);  // centre + 4 neighbours
}

TEST(SiteMap, RejectsBadSpecNamingTheElement) {
  SiteMapSpec spec;
  spec.access_points.push_back({"ap1", {0, 0}, -40, -1.0, 1.0});
  auto m = SiteMap::Create(spec);
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("access_points[0] (id 'ap1')"), std::string::npos);
  SiteMapSpec dup;
  dup.tags.push_back({"a", {0, 0}, 0});
  dup.tags.push_back({"a", {1, 0}, 0});
  EXPECT_EQ(SiteMap::Create(dup).status().code(), StatusCode::kInvalidArgument);
}

TEST(SiteMap, ZoneContains) {
  auto m = SmallMap();
  std::vector<size_t> z;
  m->ZonesContaining({0.5, 0.5}, &z);
  EXPECT_EQ(z.size(), 1u);
  z.clear();
  m->ZonesContaining({1.5, 0.5}, &z);
  EXPECT_TRUE(z.empty());
}

TEST(Events, ResolveNamesTheBadField) {
  auto m = SmallMap();
  Event e{1.0, RfidScanEvent{{"T0-0", "T9-9"}}};
  auto r = Resolve(e, *m);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("rfid.tag_ids[1]"), std::string::npos);
  Event nan{1.0, OdometryIncrement{std::numeric_limits<double>::quiet_NaN(), 0, 0, 0}};
  EXPECT_EQ(Resolve(nan, *m).status().code(), StatusCode::kInvalidArgument);
  Event inf{std::numeric_limits<double>::infinity(), ImuIncrement{}};
  EXPECT_FALSE(Resolve(inf, *m).ok());
  Event wifi{1.0, WifiScanEvent{{{"ap1", -60}, {"ap1", -61}}}};
  EXPECT_NE(Resolve(wifi, *m).status().message().find("duplicate"), std::string::npos);
  Event ok{1.0, WifiScanEvent{{{"ap1", -60}}}};
  EXPECT_TRUE(Resolve(ok, *m).ok());
}

// Regression: a reading of an access point that is not in the map (a foreign network, in every
// real scan) refused the whole event; it is dropped and counted.
TEST(Events, UnknownAccessPointsAreIgnoredAndCounted) {
  auto m = SmallMap();
  Event e{1.0, WifiScanEvent{{{"foreign-1", -70}, {"ap1", -60}, {"foreign-2", -80}}}};
  auto r = Resolve(e, *m);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const auto& w = std::get<WifiScan>(r->payload);
  ASSERT_EQ(w.readings.size(), 1u);
  EXPECT_EQ(w.readings[0].ap, *m->ResolveAp("ap1"));
  EXPECT_EQ(w.readings[0].rssi_dbm, -60);
  EXPECT_EQ(w.ignored_readings, 2u);
  // Only foreign access points: an empty scan, still valid (gamma_k = 0 for the filter).
  auto only = Resolve(Event{1.0, WifiScanEvent{{{"foreign-1", -70}}}}, *m);
  ASSERT_TRUE(only.ok());
  EXPECT_TRUE(std::get<WifiScan>(only->payload).readings.empty());
  EXPECT_EQ(std::get<WifiScan>(only->payload).ignored_readings, 1u);
  // A foreign reading with a bad value is still refused (ValidateEvent runs first).
  EXPECT_FALSE(Resolve(Event{1.0, WifiScanEvent{{{"foreign-1", 99}}}}, *m).ok());
}

}  // namespace
}  // namespace locd
