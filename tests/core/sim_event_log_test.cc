// Event log round trip; malformed log lines and scenarios give errors naming line and field.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>

#include "core/sim/event_log.h"
#include "core/sim/json_schema.h"
#include "core/sim/scenario.h"
#include "core/sim/simulation.h"

namespace locd::sim {
namespace {

std::string ScenarioPath(const std::string& name) {
  return std::string(LOCD_SOURCE_DIR) + "/tests/scenarios/" + name + ".json";
}

Status ReadAll(const std::string& text, EventLog* log) {
  std::istringstream in(text);
  EventLogReader r(&in, "log.jsonl");
  LOCD_RETURN_IF_ERROR(r.ReadHeader(&log->header));
  while (true) {
    LogRecord rec;
    bool eof = false;
    LOCD_RETURN_IF_ERROR(r.Next(&rec, &eof));
    if (eof) return Status::Ok();
    log->records.push_back(rec);
  }
}

std::string Write(const EventLog& log) {
  std::ostringstream out;
  EventLogWriter w(&out);
  w.WriteHeader(log.header);
  for (const auto& r : log.records) w.Write(r);
  return out.str();
}

bool SameEvent(const Event& a, const Event& b) {
  if (a.t != b.t || a.payload.index() != b.payload.index()) return false;
  if (auto* o = std::get_if<OdometryIncrement>(&a.payload)) {
    auto& p = std::get<OdometryIncrement>(b.payload);
    return o->dx == p.dx && o->dy == p.dy && o->dtheta == p.dtheta && o->dphi_e == p.dphi_e;
  }
  if (auto* o = std::get_if<ImuIncrement>(&a.payload)) {
    auto& p = std::get<ImuIncrement>(b.payload);
    return o->dvx == p.dvx && o->dvy == p.dvy && o->dtheta == p.dtheta;
  }
  if (auto* o = std::get_if<RfidScanEvent>(&a.payload)) return o->tag_ids == std::get<RfidScanEvent>(b.payload).tag_ids;
  if (auto* f = std::get_if<PoseFix>(&a.payload)) {
    auto& g = std::get<PoseFix>(b.payload);
    return f->x == g.x && f->y == g.y && f->has_theta == g.has_theta && f->theta == g.theta && f->cov == g.cov;
  }
  auto& w = std::get<WifiScanEvent>(a.payload);
  auto& v = std::get<WifiScanEvent>(b.payload);
  if (w.readings.size() != v.readings.size()) return false;
  for (size_t i = 0; i < w.readings.size(); ++i)
    if (w.readings[i].ap_id != v.readings[i].ap_id || w.readings[i].rssi_dbm != v.readings[i].rssi_dbm) return false;
  return true;
}

void ExpectRoundTrip(const std::string& scenario) {
  auto sc = LoadScenarioFile(ScenarioPath(scenario));
  ASSERT_TRUE(sc.ok()) << sc.status().ToString();
  auto log = Simulate(*sc, 3);
  ASSERT_TRUE(log.ok()) << log.status().ToString();
  const std::string text = Write(*log);
  EventLog back;
  ASSERT_TRUE(ReadAll(text, &back).ok());
  EXPECT_EQ(back.header.scenario, sc->name);
  EXPECT_EQ(back.header.seed, 3u);
  ASSERT_EQ(back.records.size(), log->records.size());
  for (size_t i = 0; i < back.records.size(); ++i) {
    const LogRecord& a = log->records[i];
    const LogRecord& b = back.records[i];
    ASSERT_EQ(a.kind, b.kind) << i;
    EXPECT_EQ(a.t, b.t) << i;
    EXPECT_EQ(a.device, b.device);
    EXPECT_EQ(b.line, static_cast<int>(i) + 2);
    if (a.kind == LogRecord::Kind::kEvent) {
      EXPECT_EQ(a.seq, b.seq);
      EXPECT_TRUE(SameEvent(a.event, b.event)) << "record " << i;
    } else {
      EXPECT_EQ(a.truth.x, b.truth.x);
      EXPECT_EQ(a.truth.y, b.truth.y);
      EXPECT_EQ(a.truth.theta, b.truth.theta);
    }
  }
  EXPECT_EQ(Write(back), text);  // and the re-written file is byte-identical
}

TEST(EventLog, RoundTripRfid) { ExpectRoundTrip("paper1_reader2"); }
TEST(EventLog, RoundTripPoseFix) { ExpectRoundTrip("labyrinth_rfid_laser"); }  // fixes with a heading
TEST(EventLog, RoundTripWifi) { ExpectRoundTrip("paper2_warehouse"); }

TEST(EventLog, FieldNamesAndSeq) {
  auto sc = LoadScenarioFile(ScenarioPath("paper1_reader2"));
  ASSERT_TRUE(sc.ok());
  auto log = Simulate(*sc, 1);
  ASSERT_TRUE(log.ok());
  const std::string text = Write(*log);
  EXPECT_EQ(text.rfind("{\"format\":\"locd-events\",\"version\":1,\"scenario\":\"paper1_reader2\",\"seed\":1", 0), 0u);
  EXPECT_NE(text.find("\n{\"t\":0.003,\"device\":\"agv-1\",\"seq\":1,\"odometry\":{\"dx\":"), std::string::npos);
  EXPECT_NE(text.find("\"rfid\":{\"tag_ids\":[\"T18-7\"]}"), std::string::npos);
  EXPECT_NE(text.find("\"rfid\":{\"tag_ids\":[]}"), std::string::npos);  // "seen nothing"
  uint64_t seq = 0;
  for (const auto& r : log->records)
    if (r.kind == LogRecord::Kind::kEvent) {
      EXPECT_EQ(r.seq, ++seq);
    }
}

TEST(EventLog, TimesAreQuantized) {
  const std::string text =
      "{\"format\":\"locd-events\",\"version\":1}\n"
      "{\"t\":0.1234567891234,\"device\":\"d\",\"seq\":1,\"imu\":{\"dvx\":0,\"dvy\":0,\"dtheta\":0}}\n";
  EventLog log;
  ASSERT_TRUE(ReadAll(text, &log).ok());
  EXPECT_EQ(log.records[0].t, QuantizeTime(0.1234567891234));
  EXPECT_EQ(log.records[0].event.t, log.records[0].t);
}

std::string ErrorOf(const std::string& body) {
  EventLog log;
  const Status st = ReadAll("{\"format\":\"locd-events\",\"version\":1,\"scenario\":\"s\",\"seed\":1}\n" + body, &log);
  EXPECT_FALSE(st.ok()) << body;
  return st.message();
}

TEST(EventLog, MalformedLinesNameLineAndField) {
  const std::string ok = "{\"t\":0.1,\"device\":\"agv-1\",\"seq\":1,\"odometry\":{\"dx\":0,\"dy\":0,\"dtheta\":0,\"dphi_e\":0}}\n";
  EXPECT_EQ(ErrorOf(ok + "{\"t\":0.2,\"device\":\"agv-1\",\"seq\":2,\"odometry\":{\"dx\":\"1\",\"dy\":0,\"dtheta\":0}}\n"),
            "log.jsonl:3: odometry.dx: expected a number, got string");
  EXPECT_EQ(ErrorOf(ok + "{\"t\":0.2,\"device\":\"agv-1\",\"seq\":2,\"odometry\":{\"dy\":0,\"dtheta\":0}}\n"),
            "log.jsonl:3: odometry.dx: missing required field");
  EXPECT_EQ(ErrorOf(ok + "{\"t\":0.2,\"device\":\"agv-1\",\"seq\":3,\"rfid\":{\"tag_ids\":[]}}\n"),
            "log.jsonl:3: seq: expected 2 for device 'agv-1', got 3");
  EXPECT_EQ(ErrorOf(ok + "{\"t\":0.05,\"device\":\"agv-1\",\"seq\":2,\"rfid\":{\"tag_ids\":[]}}\n").rfind("log.jsonl:3: t: goes backwards", 0), 0u);
  EXPECT_EQ(ErrorOf(ok + "{\"t\":0.2,\"device\":\"agv-1\",\"seq\":2,\"rfid\":{\"tag_ids\":[7]}}\n"),
            "log.jsonl:3: rfid.tag_ids[0]: expected a string, got number");
  EXPECT_EQ(ErrorOf(ok + "{\"t\":0.2,\"device\":\"agv-1\",\"seq\":2,\"wifi\":{\"readings\":[{\"ap_id\":\"a\",\"rssi\":-50}]}}\n"),
            "log.jsonl:3: wifi.readings[0].rssi: unknown field");
  EXPECT_EQ(ErrorOf(ok + "{\"t\":0.2,\"device\":\"agv-1\",\"seq\":2}\n"),
            "log.jsonl:3: <root>: needs one of odometry, imu, rfid, wifi, pose_fix, truth");
  EXPECT_EQ(ErrorOf(ok + "{\"t\":0.2,\"device\":\"agv-1\",\"truth\":{\"x\":1,\"y\":2}}\n"),
            "log.jsonl:3: truth.theta: missing required field");
  // A JSON syntax error: line and column.
  const std::string syntax = ErrorOf(ok + "\n{\"t\":0.2,\"device\":\"agv-1\",\"seq\":2,\"rfid\":{\"tag_ids\":[}}\n");
  EXPECT_EQ(syntax.rfind("log.jsonl:4:", 0), 0u) << syntax;
  // Header problems.
  EventLog log;
  std::istringstream in("{\"format\":\"other\",\"version\":1}\n");
  EventLogReader r(&in, "x.jsonl");
  EXPECT_EQ(r.ReadHeader(&log.header).message(), "x.jsonl:1: format: expected \"locd-events\"");
}

// Found by tests/fuzz/event_log_fuzzer (corpus/event_log/regress_number_overflow.jsonl): a
// number beyond a double's range made nlohmann throw out_of_range.406 out of the reader, so
// `locsim replay` and `locctl replay` died in std::terminate instead of naming the line.
TEST(EventLog, NumberOverflowIsAnErrorNotACrash) {
  const std::string ok = "{\"t\":0.1,\"device\":\"agv-1\",\"seq\":1,\"odometry\":{\"dx\":0,\"dy\":0,\"dtheta\":0,\"dphi_e\":0}}\n";
  EXPECT_EQ(ErrorOf(ok + "{\"t\":0.2,\"device\":\"agv-1\",\"seq\":2,\"odometry\":{\"dx\":4.5e21558792243,\"dy\":0,\"dtheta\":0}}\n"),
            "log.jsonl:3:52: number overflow parsing '4.5e21558792243'");
  auto j = ParseJsonText("{\n  \"speed\": 1e999\n}\n", "s.json");
  ASSERT_FALSE(j.ok());
  EXPECT_EQ(j.status().message(), "s.json:2:12: number overflow parsing '1e999'");
  // The echoed token is cut short.
  auto k = ParseJsonText("[1" + std::string(500, '0') + "e999]", "long.json");
  ASSERT_FALSE(k.ok());
  EXPECT_LT(k.status().message().size(), 160u) << k.status().message();
}

TEST(Scenario, ParseErrorGivesLineAndColumn) {
  const std::string text = "{\n  \"name\": \"x\",\n  \"map\": {\n    \"tag_grids\": [,]\n  }\n}\n";
  auto j = ParseJsonText(text, "bad.json");
  ASSERT_FALSE(j.ok());
  EXPECT_EQ(j.status().message().rfind("bad.json:4:19:", 0), 0u) << j.status().message();
  auto y = ParseYamlText("name: x\nmap:\n  tag_grids: [\n", "bad.yaml");
  ASSERT_FALSE(y.ok());
  EXPECT_EQ(y.status().message().rfind("bad.yaml:", 0), 0u) << y.status().message();
}

nlohmann::json MinimalScenario() {
  return nlohmann::json::parse(R"({
    "name": "t",
    "map": {"tag_grids": [{"origin": [0, 0], "pitch": 0.25, "rows": 4, "cols": 4}]},
    "device": {"reader": {"shape": "circle", "radius": 0.1, "R_sigma": 0.003}},
    "trajectory": {"start": [0, 0], "waypoints": [[0.75, 0]], "speed": 0.1,
                   "heading": {"mode": "constant", "deg": 0}},
    "sensors": {"odometry": {"period_s": 0.003}, "rfid": {"period_s": 0.02}}
  })");
}

TEST(Scenario, SchemaErrorsNameTheJsonPath) {
  ASSERT_TRUE(ParseScenario(MinimalScenario(), "").ok());
  auto expect = [](nlohmann::json j, const std::string& msg) {
    auto s = ParseScenario(j, "");
    ASSERT_FALSE(s.ok());
    EXPECT_EQ(s.status().message(), msg);
  };
  auto j = MinimalScenario();
  j["trajectory"]["waypoints"][0][1] = "zero";
  expect(j, "trajectory.waypoints[0][1]: expected a number, got string");
  j = MinimalScenario();
  j["trajectory"]["sped"] = 1;
  expect(j, "trajectory.sped: unknown field");
  j = MinimalScenario();
  j["sensors"]["rfid"]["delay_s"] = {0.02, 0.01};
  expect(j, "sensors.rfid.delay_s: max < min");
  j = MinimalScenario();
  j["map"]["tag_grids"][0]["pitch"] = -1;
  expect(j, "map.tag_grids[0].pitch: must be > 0");
  j = MinimalScenario();
  j["trajectory"]["heading"]["mode"] = "spin";
  expect(j, "trajectory.heading.mode: expected \"constant\" or \"tangent\"");
  j = MinimalScenario();
  j["device"]["reader"].erase("R_sigma");
  expect(j, "device.reader: missing R or R_sigma");
  j = MinimalScenario();
  j["sensors"]["imu"] = nlohmann::json::object();
  expect(j, "sensors: needs exactly one motion sensor: odometry or imu");
  j = MinimalScenario();
  j["map"]["tags"] = {{{"id", "T0-0"}, {"pos", {9, 9}}}, {{"id", "T0-0"}, {"pos", {8, 9}}}};
  auto s = ParseScenario(j, "");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().message().rfind("map: tags[1] (id 'T0-0')", 0), 0u) << s.status().message();
}

// The radio map document `locsim calibrate --radio-map-out` writes (RadioMapToJson) is what a
// scenario's map.radio_map reads back, bit for bit; its errors name the path.
TEST(Scenario, RadioMapDocumentRoundTrips) {
  RadioMapSpec rm;
  rm.pitch = 0.5;
  for (int b = 0; b < 2; ++b)
    for (int a = 0; a < 2; ++a)
      rm.nodes.push_back({Vec2(0.5 * a, 0.5 * b), {{"a", -61.123456789012345 - a, 1.0 / 3 + b, 7 + a}}});
  rm.nodes[3].readings.clear();  // a node where nothing was heard
  auto base = MinimalScenario();
  base["map"]["access_points"] = {{{"id", "a"}, {"pos", {1, 1}}, {"a_dbm", -40}, {"n", 2.5}, {"r_db2", 4}}};
  auto j = base;
  j["map"]["radio_map"] = nlohmann::json::parse(RadioMapToJson(rm).dump());
  auto s = ParseScenario(j, "");
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  ASSERT_TRUE(s->map.radio_map.has_value());
  const RadioMapSpec& back = *s->map.radio_map;
  EXPECT_EQ(back.pitch, rm.pitch);
  ASSERT_EQ(back.nodes.size(), rm.nodes.size());
  for (size_t i = 0; i < rm.nodes.size(); ++i) {
    EXPECT_EQ(back.nodes[i].pos, rm.nodes[i].pos);
    ASSERT_EQ(back.nodes[i].readings.size(), rm.nodes[i].readings.size());
    for (size_t k = 0; k < rm.nodes[i].readings.size(); ++k) {
      EXPECT_EQ(back.nodes[i].readings[k].ap_id, rm.nodes[i].readings[k].ap_id);
      EXPECT_EQ(back.nodes[i].readings[k].mean_dbm, rm.nodes[i].readings[k].mean_dbm);  // exactly
      EXPECT_EQ(back.nodes[i].readings[k].var_db2, rm.nodes[i].readings[k].var_db2);
      EXPECT_EQ(back.nodes[i].readings[k].count, rm.nodes[i].readings[k].count);
    }
  }
  j = base;
  j["map"]["radio_map"] = nlohmann::json::parse(RadioMapToJson(rm).dump());
  j["map"]["radio_map"]["nodes"][1]["readings"][0]["count"] = 0;
  auto bad = ParseScenario(j, "");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().message().rfind("map.radio_map.nodes[1].readings[0].count", 0), 0u) << bad.status().message();
  j["map"]["radio_map"]["nodes"][1]["readings"][0]["count"] = 3;
  j["map"]["radio_map"]["nodes"][1]["readings"][0]["ap_id"] = "zz";
  bad = ParseScenario(j, "");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("radio_map.nodes[1].readings[0]: unknown access point 'zz'"), std::string::npos)
      << bad.status().message();
}

// Caught by a property of tests/fuzz/scenario_fuzzer (corpus/scenario/
// regress_period_rounds_to_zero.json): a period of 1e-12 s became 0 ns and `locsim record`
// wrote a log without events, silently; an integer beyond an int was narrowed (4294967297
// laps or rows read as 1).
TEST(Scenario, NumbersAreNotSilentlyNarrowed) {
  auto expect = [](nlohmann::json j, const std::string& msg) {
    auto s = ParseScenario(j, "");
    ASSERT_FALSE(s.ok());
    EXPECT_EQ(s.status().message(), msg);
  };
  auto j = MinimalScenario();
  j["sensors"]["odometry"]["period_s"] = 1e-12;
  expect(j, "sensors.odometry.period_s: must be >= 1e-9 s");
  j = MinimalScenario();
  j["trajectory"]["laps"] = 4294967297LL;
  expect(j, "trajectory.laps: must be in [1, 10000]");
  j = MinimalScenario();
  j["map"]["tag_grids"][0]["rows"] = 4294967297LL;
  expect(j, "map.tag_grids[0].rows: must be in [1, 2147483647]");
  j = MinimalScenario();
  j["sensors"]["odometry"]["period_s"] = 1e-9;  // the smallest period still works
  EXPECT_TRUE(ParseScenario(j, "").ok());
}

TEST(Scenario, FileErrorsNameTheFile) {
  auto s = LoadScenarioFile("/nonexistent/x.json");
  EXPECT_EQ(s.status().code(), StatusCode::kNotFound);
  const std::string path = std::string(LOCD_BINARY_DIR) + "/sim_bad_scenario.json";
  {
    std::ofstream out(path);
    auto j = MinimalScenario();
    j["trajectory"]["speed"] = "fast";
    out << j.dump(2);
  }
  auto bad = LoadScenarioFile(path);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().message(), path + ": trajectory.speed: expected a number, got string");
}

TEST(Scenario, YamlGivesTheSameScenario) {
  const std::string yaml = R"(
name: t
map:
  tag_grids:
    - {origin: [0, 0], pitch: 0.25, rows: 4, cols: 4}
device:
  reader: {shape: circle, radius: 0.1, R_sigma: 0.003}
trajectory:
  start: [0, 0]
  waypoints: [[0.75, 0]]
  speed: 0.1
  heading: {mode: constant, deg: 0}
sensors:
  odometry: {period_s: 0.003}
  rfid: {period_s: 0.02}
)";
  auto tree = ParseYamlText(yaml, "t.yaml");
  ASSERT_TRUE(tree.ok()) << tree.status().ToString();
  EXPECT_EQ(*tree, MinimalScenario());
  auto a = ParseScenario(*tree, ""), b = ParseScenario(MinimalScenario(), "");
  ASSERT_TRUE(a.ok() && b.ok());
  auto la = Simulate(*a, 1), lb = Simulate(*b, 1);
  ASSERT_TRUE(la.ok() && lb.ok());
  ASSERT_EQ(la->records.size(), lb->records.size());
  for (size_t i = 0; i < la->records.size(); ++i) EXPECT_EQ(FormatRecord(la->records[i]), FormatRecord(lb->records[i]));
}

}  // namespace
}  // namespace locd::sim
