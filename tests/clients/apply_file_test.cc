// The locctl apply file: the shipped example parses, and every kind of mistake is reported
// with the file, line, column and field path.
#include "clients/client/apply_file.h"

#include <gtest/gtest.h>

namespace locd::client {
namespace {

StatusOr<ApplySpec> Parse(const std::string& text) { return ParseApplyText(text, "site.yaml"); }

// Returns the error message of parsing `text` (empty if it parsed).
std::string Error(const std::string& text) {
  auto s = Parse(text);
  return s.ok() ? "" : s.status().message();
}

TEST(ApplyFileTest, ParsesTheShippedExample) {
  auto s = ParseApplyFile(std::string(LOCD_SOURCE_DIR) + "/deploy/examples/warehouse.yaml");
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  ASSERT_EQ(s->tenants.size(), 1u);
  EXPECT_EQ(s->tenants[0].id, "acme");
  ASSERT_EQ(s->sites.size(), 1u);
  const ApplySite& site = s->sites[0];
  EXPECT_EQ(site.name(), "tenants/acme/sites/dortmund");
  ASSERT_TRUE(site.has_map);
  ASSERT_EQ(site.map.tag_grids_size(), 1);
  EXPECT_EQ(site.map.tag_grids(0).rows(), 61);
  EXPECT_DOUBLE_EQ(site.map.tag_grids(0).pitch(), 0.5);
  EXPECT_EQ(site.map.removed_tags_size(), 2);
  EXPECT_EQ(site.map.access_points_size(), 6);
  EXPECT_EQ(site.map.storage_areas(0).constrained(), locd::v1::CONSTRAINED_AXIS_VX);
  ASSERT_EQ(site.map.zones_size(), 2);
  EXPECT_EQ(site.map.zones(0).polygon_size(), 4);
  ASSERT_EQ(site.devices.size(), 3u);
  EXPECT_EQ(site.devices[0].device.kind(), locd::v1::DEVICE_KIND_VEHICLE);
  EXPECT_EQ(site.devices[0].device.odometry_noise().alpha_size(), 12);
  EXPECT_EQ(site.devices[1].device.filter().kind(), "pf");
  EXPECT_EQ(site.devices[1].device.filter().particles(), 500);
  EXPECT_EQ(site.devices[1].device.filter().seed(), 7u);
  EXPECT_EQ(site.devices[2].device.kind(), locd::v1::DEVICE_KIND_HANDHELD);
  EXPECT_EQ(site.devices[2].device.imu_noise().p_diag_size(), 3);
}

// `locctl apply --dry-run` passes no connection. Apply used to bind a reference to it anyway,
// undefined behaviour that tests/sanitize.sh (UBSan) and tests/fuzz/apply_file_fuzzer report.
TEST(ApplyFileTest, DryRunNeedsNoConnection) {
  auto s = ParseApplyFile(std::string(LOCD_SOURCE_DIR) + "/deploy/examples/warehouse.yaml");
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  std::vector<ApplyAction> actions;
  ASSERT_TRUE(Apply(nullptr, *s, /*dry_run=*/true, &actions).ok());
  ASSERT_EQ(actions.size(), 5u);  // the tenant, the site, its three devices, in file order
  EXPECT_EQ(actions[0].kind + " " + actions[0].name, "tenant tenants/acme");
  EXPECT_EQ(actions[1].kind + " " + actions[1].name + " " + actions[1].detail, "site tenants/acme/sites/dortmund with map");
  EXPECT_EQ(actions[4].name, "tenants/acme/sites/dortmund/devices/hh-1");
  for (const auto& a : actions) EXPECT_EQ(a.action, "would apply");
  actions.clear();
  EXPECT_EQ(Apply(nullptr, *s, /*dry_run=*/false, &actions).code(), StatusCode::kInvalidArgument);
  EXPECT_TRUE(actions.empty());
}

TEST(ApplyFileTest, JsonWorksToo) {
  auto s = Parse(R"({"sites": [{"tenant": "acme", "id": "s1",
                     "devices": [{"id": "agv-1", "kind": "vehicle", "filter": "pf:200"}]}]})");
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->sites[0].name(), "tenants/acme/sites/s1");
  EXPECT_EQ(s->sites[0].devices[0].device.filter().particles(), 200);
}

TEST(ApplyFileTest, UnknownKindNamesLineAndField) {
  const std::string text =
      "sites:\n"
      "  - name: tenants/acme/sites/s1\n"
      "    devices:\n"
      "      - id: agv-1\n"
      "        kind: vehicle\n"
      "      - id: agv-2\n"
      "        kind: truck\n";
  EXPECT_EQ(Error(text), "site.yaml:7:15: sites[0].devices[1].kind: unknown device kind 'truck' (vehicle or handheld)");
}

// A site with one vehicle whose filter is `filter` (YAML text).
std::string WithFilter(const std::string& filter) {
  return "sites:\n"
         "  - name: tenants/acme/sites/s1\n"
         "    devices:\n"
         "      - id: agv-1\n"
         "        kind: vehicle\n"
         "        filter: " + filter + "\n";
}

// The filter field uses the one filter-spec parser (core/filters/filter_spec.h): the same kinds,
// options and particle range as locsim and locctl simulate, in both forms.
TEST(ApplyFileTest, FilterSpecsParseLikeEverywhereElse) {
  auto s = Parse(WithFilter("ekf_wifi_mh:unconstrained"));  // refused before (ekf_wifi only)
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  const auto& f = s->sites[0].devices[0].device.filter();
  EXPECT_EQ(f.kind(), "ekf_wifi_mh");
  ASSERT_TRUE(f.has_speed_constraint());
  EXPECT_FALSE(f.speed_constraint());
  EXPECT_FALSE(f.has_particles());
  s = Parse(WithFilter("cekf"));
  ASSERT_TRUE(s.ok());
  EXPECT_FALSE(s->sites[0].devices[0].device.filter().has_particles());  // server default kept
  s = Parse(WithFilter("{kind: pf, particles: 1000000, seed: 3}"));
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->sites[0].devices[0].device.filter().particles(), 1000000);
  s = Parse(WithFilter("{kind: '', speed_constraint: false}"));  // empty kind: the kind's default
  ASSERT_TRUE(s.ok()) << s.status().ToString();

  const std::string range = "particle count must be an integer in [1, 1000000]";
  EXPECT_EQ(Error(WithFilter("pf:12x")), "site.yaml:6:17: sites[0].devices[0].filter: filter 'pf:12x': " + range);
  EXPECT_EQ(Error(WithFilter("pf:0")), "site.yaml:6:17: sites[0].devices[0].filter: filter 'pf:0': " + range);
  EXPECT_EQ(Error(WithFilter("cekf:3")),
            "site.yaml:6:17: sites[0].devices[0].filter: filter 'cekf:3': 'cekf' takes no option '3'");
  EXPECT_NE(Error(WithFilter("kalman")).find("sites[0].devices[0].filter: filter 'kalman': unknown kind 'kalman' "
                                             "(known: odometry, cekf,"),
            std::string::npos);
  EXPECT_NE(Error(WithFilter("{kind: kalman}")).find("sites[0].devices[0].filter.kind: unknown kind 'kalman'"),
            std::string::npos);
  EXPECT_NE(Error(WithFilter("{kind: pf, particles: 2000000}")).find("sites[0].devices[0].filter.particles: " + range),
            std::string::npos);
  EXPECT_NE(Error(WithFilter("{kind: pf, particles: 0}")).find("filter.particles: " + range), std::string::npos);
}

// map.radio_map: the document `locsim calibrate --radio-map-out` writes (JSON, read as YAML), or
// `none`; absent, the site keeps its radio map (radio_map_declared false).
TEST(ApplyFileTest, RadioMapDocumentOrNone) {
  const std::string head = "sites:\n  - name: tenants/a/sites/s\n    map:\n      access_points: [{id: a, x: 1, y: 1}]\n";
  auto s = Parse(head + "      radio_map: {\"pitch\":0.5,\"nodes\":[{\"x\":0.0,\"y\":0.5,\"readings\":"
                        "[{\"ap_id\":\"a\",\"mean_dbm\":-61.123456789012345,\"variance_db2\":0.3333333333333333,"
                        "\"count\":7}]},{\"x\":0.5,\"y\":0.5,\"readings\":[]}]}\n");
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_TRUE(s->sites[0].radio_map_declared);
  const auto& rm = s->sites[0].map.radio_map();
  EXPECT_EQ(rm.pitch(), 0.5);
  ASSERT_EQ(rm.nodes_size(), 2);
  EXPECT_EQ(rm.nodes(0).y(), 0.5);
  ASSERT_EQ(rm.nodes(0).readings_size(), 1);
  EXPECT_EQ(rm.nodes(0).readings(0).mean_dbm(), -61.123456789012345);
  EXPECT_EQ(rm.nodes(0).readings(0).variance_db2(), 0.3333333333333333);
  EXPECT_EQ(rm.nodes(0).readings(0).count(), 7);
  EXPECT_EQ(rm.nodes(1).readings_size(), 0);
  s = Parse(head + "      radio_map: none\n");
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_TRUE(s->sites[0].radio_map_declared);
  EXPECT_FALSE(s->sites[0].map.has_radio_map());
  s = Parse(head);
  ASSERT_TRUE(s.ok());
  EXPECT_FALSE(s->sites[0].radio_map_declared);
  EXPECT_NE(Error(head + "      radio_map: all\n").find("sites[0].map.radio_map: expected a radio map {pitch, nodes} or none"),
            std::string::npos)
      << Error(head + "      radio_map: all\n");
  EXPECT_NE(Error(head + "      radio_map: {pitch: 1, nodes: [{x: 0, y: 0, readings: [{ap_id: a, mean_dbm: -60, count: 0}]}]}\n")
                .find("sites[0].map.radio_map.nodes[0].readings[0].count: must be an integer >= 1"),
            std::string::npos);
}

TEST(ApplyFileTest, UnknownFieldNamesLineAndField) {
  const std::string text =
      "sites:\n"
      "  - name: tenants/acme/sites/s1\n"
      "    map:\n"
      "      tag_grid:\n"
      "        - {pitch: 0.5, rows: 2, cols: 2}\n";
  const std::string e = Error(text);
  EXPECT_NE(e.find("site.yaml:4:7: sites[0].map.tag_grid: unknown field"), std::string::npos) << e;
  EXPECT_NE(e.find("tag_grids"), std::string::npos) << e;  // lists what is allowed
}

TEST(ApplyFileTest, BadNumberNamesLineAndField) {
  const std::string text =
      "sites:\n"
      "  - name: tenants/acme/sites/s1\n"
      "    map:\n"
      "      access_points:\n"
      "        - {id: ap1, x: 1, y: two}\n";
  EXPECT_EQ(Error(text), "site.yaml:5:30: sites[0].map.access_points[0].y: expected a number, got 'two'");
}

TEST(ApplyFileTest, MissingFieldAndWrongCounts) {
  EXPECT_NE(Error("sites:\n  - name: tenants/acme/sites/s1\n    devices:\n      - kind: vehicle\n")
                .find("site.yaml:4:9: sites[0].devices[0]: missing required field 'id'"),
            std::string::npos);
  EXPECT_NE(Error("sites:\n  - name: tenants/a/sites/s\n    devices:\n      - id: a\n        kind: vehicle\n"
                  "        odometry_noise: {alpha: [1, 2, 3]}\n")
                .find("sites[0].devices[0].odometry_noise.alpha: expected 12 numbers, got 3"),
            std::string::npos);
  EXPECT_NE(Error("sites:\n  - name: tenants/a/sites/s\n    map:\n      zones:\n        - {id: z, polygon: [[0, 0], [1, 1]]}\n")
                .find("sites[0].map.zones[0].polygon: a polygon needs at least 3 vertices"),
            std::string::npos);
  EXPECT_NE(Error("sites:\n  - name: tenants/a/sites/s\n    map:\n      storage_areas:\n"
                  "        - {id: a, xmin: 0, xmax: 1, ymin: 0, ymax: 1, constrained: vz}\n")
                .find("sites[0].map.storage_areas[0].constrained: expected vx"),
            std::string::npos);
}

TEST(ApplyFileTest, BadNamesAndIds) {
  EXPECT_NE(Error("sites:\n  - name: acme/dortmund\n").find("site.yaml:2:11: sites[0].name: 'acme/dortmund' is not a site name"),
            std::string::npos);
  EXPECT_NE(Error("sites:\n  - tenant: Acme\n    id: s\n").find("sites[0].tenant: 'Acme' is not a valid id"),
            std::string::npos);
  EXPECT_NE(Error("sites:\n  - name: tenants/a/sites/s\n    devices:\n      - {id: x, kind: vehicle}\n      - {id: x, kind: handheld}\n")
                .find("sites[0].devices[1].id: device 'x' is listed twice"),
            std::string::npos);
}

TEST(ApplyFileTest, SyntaxErrorNamesLine) {
  const std::string e = Error("sites:\n  - name: tenants/a/sites/s\n    devices: [\n");
  EXPECT_EQ(e.rfind("site.yaml:", 0), 0u) << e;
  EXPECT_FALSE(Parse("").ok());
}

TEST(ApplyFileTest, MissingFileIsNotFound) {
  auto s = ParseApplyFile("/nonexistent/site.yaml");
  EXPECT_EQ(s.status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace locd::client
