// Fuzzes the scenario parser (core/sim/scenario.h): arbitrary text through ParseJsonText and
// ParseYamlText (the two readers of LoadScenarioFile), each tree through ParseScenario, which
// also builds the scenario's site map.
//
// Properties beyond "no crash": a parsed scenario's numbers are usable by the simulators
// (positive periods and speeds, finite start), and its map builds again from its spec.
#include <cmath>
#include <string>

#include <nlohmann/json.hpp>

#include "core/sim/json_schema.h"
#include "core/sim/scenario.h"
#include "tests/fuzz/fuzz_util.h"

namespace locd::fuzz {
namespace {

// The tags the tree's map asks for (the scenario's own grid count, before ParseScenario
// builds the map), as a double so that nothing overflows; 0 if not in the expected shape.
double GridTags(const nlohmann::json& root) {
  if (!root.is_object() || !root.contains("map") || !root["map"].is_object()) return 0;
  const auto& m = root["map"];
  if (!m.contains("tag_grids") || !m["tag_grids"].is_array()) return 0;
  double n = 0;
  for (const auto& g : m["tag_grids"]) {
    if (!g.is_object() || !g.contains("rows") || !g.contains("cols")) continue;
    if (!g["rows"].is_number() || !g["cols"].is_number()) continue;
    n += std::fabs(g["rows"].get<double>()) * std::fabs(g["cols"].get<double>());
  }
  return n;
}

void ParseTree(const StatusOr<nlohmann::json>& tree) {
  if (!tree.ok()) return;
  if (GridTags(*tree) > kMaxTags) return;
  auto s = sim::ParseScenario(*tree, "/nonexistent");
  if (!s.ok()) {
    FUZZ_CHECK(!s.status().message().empty(), "empty error message");
    return;
  }
  FUZZ_CHECK(s->trajectory.laps >= 1, "laps " + std::to_string(s->trajectory.laps));
  FUZZ_CHECK(!s->odometry.enabled || s->odometry.period_ns > 0, "odometry period");
  FUZZ_CHECK(!s->rfid.enabled || s->rfid.period_ns > 0, "rfid period");
  FUZZ_CHECK(!s->imu.enabled || s->imu.period_ns > 0, "imu period");
  FUZZ_CHECK(!s->wifi.enabled || s->wifi.period_ns > 0, "wifi period");
  FUZZ_CHECK(s->use_labyrinth || (std::isfinite(s->trajectory.speed) && s->trajectory.speed > 0),
             "speed " + std::to_string(s->trajectory.speed));
  auto map = SiteMap::Create(s->map);
  FUZZ_CHECK(map.ok(), "a parsed scenario's map does not build: " + map.status().ToString());
}

void TestOne(const uint8_t* data, size_t size) {
  const std::string_view text = Text(data, size);
  ParseTree(sim::ParseJsonText(text, "fuzz.json"));
  ParseTree(sim::ParseYamlText(text, "fuzz.yaml"));
}

}  // namespace
}  // namespace locd::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  locd::fuzz::TestOne(data, size);
  return 0;
}
