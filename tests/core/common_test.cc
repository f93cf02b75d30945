#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>

#include "core/common/geometry.h"
#include "core/common/text.h"
#include "core/common/work_budget.h"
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

// Found by tests/fuzz/site_map_fuzzer (corpus/site_map/regress_huge_coordinate.pb): a finite
// but huge coordinate was converted to its spatial-hash cell unchecked (undefined behaviour,
// reported by UBSan in tests/sanitize.sh), in Create and in TagsNear around a diverged
// estimate; a grid whose far corner overflows to infinity was accepted.
TEST(SiteMap, TagCountOfHugeGridsSaturatesAndIsRefused) {
  SiteMapSpec spec;
  const int big = std::numeric_limits<int>::max();
  for (int i = 0; i < 3; ++i) spec.tag_grids.push_back(TagGrid{.rows = big, .cols = big});  // 3 x 4.6e18 tags
  EXPECT_EQ(spec.DeclaredTagCount(), std::numeric_limits<int64_t>::max());  // no signed overflow (UBSan)
  auto m = SiteMap::Create(spec);
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.status().code(), StatusCode::kResourceExhausted);
  EXPECT_NE(m.status().message().find("map: more than 10,000,000 tags"), std::string::npos) << m.status().message();
  SiteMapSpec small;
  small.tags.push_back({"a", {0, 0}, 0});
  small.tag_grids.push_back(TagGrid{.rows = 4, .cols = 5});
  small.tag_grids.push_back(TagGrid{.rows = 0, .cols = 7});  // an empty grid counts nothing
  EXPECT_EQ(small.DeclaredTagCount(), 21);
}

TEST(SiteMap, HugeCoordinatesAreNotUndefined) {
  SiteMapSpec far;
  far.tags.push_back({"far", {1e300, -1e300}, 0});
  auto m = SiteMap::Create(far);
  if (m.ok()) {  // refusing such a map is fine too
    std::vector<TagIndex> near;
    (*m)->TagsNear((*m)->tag(0).pos, 0.01, &near);
    EXPECT_EQ(near, std::vector<TagIndex>{0});
  } else {
    EXPECT_EQ(m.status().code(), StatusCode::kInvalidArgument);
  }
  std::vector<TagIndex> near;
  SmallMap()->TagsNear({1e300, -1e300}, 1.0, &near);
  EXPECT_TRUE(near.empty());
  SiteMapSpec overflow;
  overflow.tag_grids.push_back(TagGrid{.origin = {1.7e308, 0}, .pitch = 1e308, .rows = 1, .cols = 3});
  EXPECT_EQ(SiteMap::Create(overflow).status().code(), StatusCode::kInvalidArgument);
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

TEST(SiteMap, TagsNearWithAHugeRadiusCostsAtMostTheMap) {
  // The wedge of issue 7: a search radius of 1e6 m visited (2e6/0.5)^2 cells.
  auto m = SmallMap();
  std::vector<TagIndex> near;
  {
    WorkBudget::Scope budget(1000);  // far fewer units than the cells of the query box
    EXPECT_TRUE(m->TagsNear({0.5, 0.5}, 1e6, &near));
  }
  EXPECT_EQ(near.size(), m->tags().size());
  near.clear();
  EXPECT_FALSE(m->TagsNear({0.5, 0.5}, 1e6, &near, 3));  // stopped at the limit
  EXPECT_EQ(near.size(), 3u);
  near.clear();
  EXPECT_TRUE(m->TagsNear({std::nan(""), 0}, 1.0, &near));
  EXPECT_TRUE(m->TagsNear({0, 0}, std::numeric_limits<double>::infinity(), &near));
  EXPECT_TRUE(near.empty());
  // Far away from every tag: nothing, whatever the radius' cell count.
  EXPECT_TRUE(m->TagsNear({5e5, 5e5}, 1000, &near));
  EXPECT_TRUE(near.empty());
}

TEST(SiteMap, RefusesHugeCoordinatesTooManyTagsAndBadZones) {
  auto bad = [](const std::function<void(SiteMapSpec*)>& f) {
    SiteMapSpec spec;
    spec.tag_grids.push_back({"T", {0, 0}, 0.25, 4, 5, 0.0});
    f(&spec);
    return SiteMap::Create(spec).status();
  };
  Status st = bad([](SiteMapSpec* s) { s->tags.push_back({"far", {1e300, 0}, 0.0}); });
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("tags[0] (id 'far'): position must be finite and within"), std::string::npos)
      << st.message();
  st = bad([](SiteMapSpec* s) { s->tag_grids[0].pitch = 1e6; });  // far corner out of the site
  EXPECT_NE(st.message().find("far corner"), std::string::npos) << st.message();
  st = bad([](SiteMapSpec* s) {
    s->tag_grids.push_back({"A", {0, 0}, 0.1, 2345, 2345, 0.0});
    s->tag_grids.push_back({"B", {0, 0}, 0.1, 2345, 2345, 0.0});
  });
  EXPECT_EQ(st.code(), StatusCode::kResourceExhausted);
  st = bad([](SiteMapSpec* s) { s->zones.push_back({"bow", {{0, 0}, {1, 0}, {0, 1}, {1, 1}}}); });
  EXPECT_NE(st.message().find("self-intersecting"), std::string::npos) << st.message();
  st = bad([](SiteMapSpec* s) { s->zones.push_back({"line", {{0, 0}, {1, 0}, {2, 0}}}); });
  EXPECT_NE(st.message().find("no area"), std::string::npos) << st.message();
  // A concave (L-shaped) zone is fine.
  st = bad([](SiteMapSpec* s) { s->zones.push_back({"L", {{0, 0}, {2, 0}, {2, 1}, {1, 1}, {1, 2}, {0, 2}}}); });
  EXPECT_TRUE(st.ok()) << st.message();
}

TEST(WorkBudget, ChargeThrowsPastTheBudgetOfItsScopeOnly) {
  WorkBudget::Charge(UINT64_MAX / 2);  // unarmed: free
  {
    WorkBudget::Scope s(100);
    WorkBudget::Charge(60);
    {
      WorkBudget::Scope inner(1'000'000);  // nested: the outer budget stays
      EXPECT_THROW(WorkBudget::Charge(50), WorkBudgetExceeded);
    }
  }
  WorkBudget::Charge(UINT64_MAX / 2);  // disarmed again
}

TEST(Text, MessagesEchoInputBoundedAndEscaped) {
  EXPECT_EQ(FormatNumber(1e300), "1e+300");
  EXPECT_EQ(FormatNumber(0.05), "0.05");
  EXPECT_EQ(EscapeForMessage("a\nb'c\x01"), "a\\nb\\'c\\x01");
  const std::string big(100000, 'x');
  const std::string e = EscapeForMessage(big);
  EXPECT_EQ(e.size(), 64u + std::string("...(100000 bytes)").size());
  EXPECT_NE(e.find("...(100000 bytes)"), std::string::npos);
}

TEST(Events, ScansAreCappedAndDuplicateChecksLinear) {
  RfidScanEvent r;
  for (size_t i = 0; i <= kMaxTagsPerScan; ++i) r.tag_ids.push_back("T0-0");
  Status st = ValidateEvent(Event{1.0, r});
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("rfid.tag_ids: 1025 tags, at most 1024 per scan"), std::string::npos) << st.message();
  WifiScanEvent w;
  for (size_t i = 0; i <= kMaxReadingsPerScan; ++i) w.readings.push_back({"ap1", -50});
  EXPECT_EQ(ValidateEvent(Event{1.0, w}).code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace locd
