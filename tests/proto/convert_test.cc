// The core <-> locd.v1 conversion library (proto/convert): timestamps, events, maps and
// devices; round trips bit for bit, and the server's checks on the one EventFromProto that
// the server and the clients share.
#include "proto/convert/convert.h"

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

namespace locd::convert {
namespace {

namespace v1 = locd::v1;

// Doubles equal bit for bit (so -0.0 != 0.0 and NaN payloads would count).
::testing::AssertionResult SameBits(double a, double b) {
  if (std::bit_cast<uint64_t>(a) == std::bit_cast<uint64_t>(b)) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << a << " and " << b << " differ in their bits";
}

void ExpectSameEvent(const Event& a, const Event& b) {
  EXPECT_TRUE(SameBits(a.t, b.t));
  ASSERT_EQ(a.payload.index(), b.payload.index());
  if (const auto* o = std::get_if<OdometryIncrement>(&a.payload)) {
    const auto& p = std::get<OdometryIncrement>(b.payload);
    EXPECT_TRUE(SameBits(o->dx, p.dx));
    EXPECT_TRUE(SameBits(o->dy, p.dy));
    EXPECT_TRUE(SameBits(o->dtheta, p.dtheta));
    EXPECT_TRUE(SameBits(o->dphi_e, p.dphi_e));
  } else if (const auto* u = std::get_if<ImuIncrement>(&a.payload)) {
    const auto& p = std::get<ImuIncrement>(b.payload);
    EXPECT_TRUE(SameBits(u->dvx, p.dvx));
    EXPECT_TRUE(SameBits(u->dvy, p.dvy));
    EXPECT_TRUE(SameBits(u->dtheta, p.dtheta));
  } else if (const auto* r = std::get_if<RfidScanEvent>(&a.payload)) {
    EXPECT_EQ(r->tag_ids, std::get<RfidScanEvent>(b.payload).tag_ids);
  } else if (const auto* f = std::get_if<PoseFix>(&a.payload)) {
    const auto& g = std::get<PoseFix>(b.payload);
    EXPECT_TRUE(SameBits(f->x, g.x));
    EXPECT_TRUE(SameBits(f->y, g.y));
    EXPECT_EQ(f->has_theta, g.has_theta);
    EXPECT_TRUE(SameBits(f->theta, g.theta));
    for (size_t i = 0; i < 9; ++i) EXPECT_TRUE(SameBits(f->cov[i], g.cov[i])) << i;
  } else {
    const auto& w = std::get<WifiScanEvent>(a.payload);
    const auto& x = std::get<WifiScanEvent>(b.payload);
    ASSERT_EQ(w.readings.size(), x.readings.size());
    for (size_t i = 0; i < w.readings.size(); ++i) {
      EXPECT_EQ(w.readings[i].ap_id, x.readings[i].ap_id);
      EXPECT_TRUE(SameBits(w.readings[i].rssi_dbm, x.readings[i].rssi_dbm));
    }
  }
}

// --- timestamps ---

TEST(ConvertTimestampTest, SecondsRoundThroughNanosecondsLikeLocsim) {
  for (double t : {0.0, 0.003, 1.234567891, 12345.000000001, 1.7e9 + 0.25}) {
    const auto ts = TimestampFromSeconds(t);
    EXPECT_EQ(TimestampNanos(ts), NanosFromSeconds(t));
    EXPECT_TRUE(SameBits(SecondsFromTimestamp(ts), QuantizeTime(t)));  // locsim's reader
    auto ns = NanosFromTimestamp(ts, "time");
    ASSERT_TRUE(ns.ok());
    EXPECT_EQ(*ns, NanosFromSeconds(t));
  }
  google::protobuf::Timestamp ts;
  SetTimestampNanos(1'500'000'001, &ts);
  EXPECT_EQ(ts.seconds(), 1);
  EXPECT_EQ(ts.nanos(), 500'000'001);
  SetTimestampNanos(-1, &ts);  // nanos stay in [0, 1e9)
  EXPECT_EQ(ts.seconds(), -1);
  EXPECT_EQ(ts.nanos(), 999'999'999);
  EXPECT_EQ(TimestampNanos(ts), -1);
}

TEST(ConvertTimestampTest, NanosFromTimestampChecksRangeAndNamesTheField) {
  google::protobuf::Timestamp ts;
  ts.set_seconds(5);
  ts.set_nanos(1'000'000'000);
  EXPECT_EQ(NanosFromTimestamp(ts, "start_time").status().message(), "start_time: nanos 1000000000 outside [0, 1e9)");
  ts.set_nanos(-1);
  EXPECT_EQ(NanosFromTimestamp(ts, "time").status().message(), "time: nanos -1 outside [0, 1e9)");
  ts.set_seconds(-1);
  ts.set_nanos(0);
  EXPECT_EQ(NanosFromTimestamp(ts, "time").status().message(), "time: before 1970-01-01");
  ts.set_seconds(9'000'000'001LL);
  EXPECT_EQ(NanosFromTimestamp(ts, "time").status().message(), "time: too far in the future");
  EXPECT_EQ(NanosFromTimestamp(ts, "time").status().code(), StatusCode::kInvalidArgument);
  ts.set_seconds(9'000'000'000LL);
  ts.set_nanos(999'999'999);
  ASSERT_TRUE(NanosFromTimestamp(ts, "time").ok());
  EXPECT_EQ(*NanosFromTimestamp(ts, "time"), 9'000'000'000'999'999'999LL);
}

// --- events ---

PoseFix PoseFixOf(double x, double y, std::optional<double> theta, std::vector<double> cov) {
  const double th = theta.value_or(0.0);
  auto f = MakePoseFix(x, y, theta ? &th : nullptr, cov.data(), cov.size());
  EXPECT_TRUE(f.ok()) << f.status().message();
  return f.ok() ? *f : PoseFix{};
}

std::vector<Event> EveryKind(double t) {
  return {
      {t, OdometryIncrement{0.1, -0.2, 0.01, 0.001}},
      {t, OdometryIncrement{-0.0, 1e-300, -9.999, 0}},  // signed zero, subnormal-ish, near the bound
      {t, ImuIncrement{0.01, 0.02, -0.03}},
      {t, RfidScanEvent{{"T1-2", "T3-4"}}},
      {t, RfidScanEvent{}},  // "seen nothing"
      {t, WifiScanEvent{{{"ap1", -61.5}, {"02:00:00:00:00:01", -150}, {"ap3", 30}}}},
      {t, WifiScanEvent{}},
      {t, PoseFixOf(1.25, -3.5, std::nullopt, {0.0004, 0.0001, 0.0001, 0.0009})},
      {t, PoseFixOf(-0.0, 1e5, -3.14159, {0.01, 0, 0.001, 0, 0.01, 0, 0.001, 0, 0.0003})},
  };
}

TEST(ConvertEventTest, EveryKindRoundTripsBitForBit) {
  // Any time comes back as QuantizeTime(t), the time locsim replay uses, bit for bit.
  for (double t : {0.0, 0.003, 1.1, 12345.000000001, 1.234567891, 1.7e9 + 0.25, 1.7e9 + 0.123456789}) {
    uint64_t seq = 1;
    for (const Event& e : EveryKind(t)) {
      v1::Event p;
      EventToProto(e, "agv-1", seq, &p);
      EXPECT_EQ(p.device(), "agv-1");
      EXPECT_EQ(p.seq(), seq);
      int64_t t_ns = -1;
      auto back = EventFromProto(p, &t_ns);
      ASSERT_TRUE(back.ok()) << back.status().message();
      EXPECT_EQ(t_ns, NanosFromSeconds(t));
      Event q = e;
      q.t = QuantizeTime(t);
      ExpectSameEvent(*back, q);
      ++seq;
    }
  }
}

TEST(ConvertEventTest, DeviceClockTimesRoundTripExactlyBothWays) {
  // Below 2^51 ns (~26 days of device clock) a time of whole nanoseconds survives both
  // directions exactly: core -> wire -> core and wire -> core -> wire.
  std::vector<int64_t> ns = {0, 1, 3'000'000, 1'234'567'891, 86'400'000'000'001, (int64_t{1} << 51) - 1};
  uint64_t x = 88172645463325252ull;  // xorshift64
  for (int i = 0; i < 2000; ++i) {
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    ns.push_back(static_cast<int64_t>(x % (uint64_t{1} << 51)));
  }
  for (int64_t n : ns) {
    const Event e{SecondsFromNanos(n), OdometryIncrement{0.1, 0, 0, 0}};
    v1::Event p;
    EventToProto(e, "agv-1", 1, &p);
    ASSERT_EQ(TimestampNanos(p.time()), n);
    int64_t t_ns = -1;
    auto back = EventFromProto(p, &t_ns);
    ASSERT_TRUE(back.ok());
    ASSERT_EQ(t_ns, n);
    ASSERT_TRUE(SameBits(back->t, e.t)) << n;
    v1::Event again;
    EventToProto(*back, "agv-1", 1, &again);
    ASSERT_EQ(again.SerializeAsString(), p.SerializeAsString()) << n;
  }
  // Beyond, a double cannot hold nanoseconds: the wire's integer time (*t_ns) is the
  // authoritative one, and a record of a received event keeps it (the t_ns overload).
  const int64_t epoch = 1'700'000'000'250'000'001;
  EXPECT_NE(NanosFromSeconds(SecondsFromNanos(epoch)), epoch);
  v1::Event p;
  EventToProto({0.0, ImuIncrement{0.1, 0, 0}}, "hh", 3, &p);
  SetTimestampNanos(epoch, p.mutable_time());
  int64_t t_ns = 0;
  auto e = EventFromProto(p, &t_ns);
  ASSERT_TRUE(e.ok());
  ASSERT_EQ(t_ns, epoch);
  v1::Event record;
  EventToProto(*e, t_ns, "hh", 3, &record);
  EXPECT_EQ(record.SerializeAsString(), p.SerializeAsString());
  int64_t t2 = 0;
  auto again = EventFromProto(record, &t2);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(t2, epoch);
  ExpectSameEvent(*again, *e);  // the same double too
}

TEST(ConvertEventTest, WireFieldsAreTheCoreFields) {
  v1::Event p;
  EventToProto({2.0, WifiScanEvent{{{"ap1", -61.5}, {"ap2", -70}}}}, "hh", 7, &p);
  ASSERT_TRUE(p.has_wifi());
  ASSERT_EQ(p.wifi().readings_size(), 2);
  EXPECT_EQ(p.wifi().readings(0).ap_id(), "ap1");
  EXPECT_EQ(p.wifi().readings(0).rssi_dbm(), -61.5);
  EXPECT_EQ(p.time().seconds(), 2);
  EXPECT_EQ(p.time().nanos(), 0);
  EventToProto({0.5, OdometryIncrement{1, 2, 3, 4}}, "agv", 8, &p);
  ASSERT_TRUE(p.has_odometry());
  EXPECT_FALSE(p.has_wifi());
  EXPECT_EQ(p.odometry().dphi_e(), 4);
}

// A valid odometry event with one thing changed.
v1::Event Odometry(double dx) {
  v1::Event p;
  EventToProto({0.5, OdometryIncrement{dx, 0, 0, 0}}, "agv-1", 11, &p);
  return p;
}

std::string Message(const v1::Event& p) {
  int64_t t_ns = 0;
  auto e = EventFromProto(p, &t_ns);
  EXPECT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kInvalidArgument);
  return std::string(e.status().message());
}

// What the server's ingest rejects is rejected here with the same message (the server prefixes
// the event's position: tests/server/server_ingest_test.cc, ClientAndServerRejectWithOneMessage).
TEST(ConvertEventTest, RejectsWhatTheServerRejectsNamingTheField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_EQ(Message(Odometry(nan)), "odometry.dx: not finite");
  EXPECT_NE(Message(Odometry(11)).find("odometry.dx: |value| 11"), std::string::npos);
  {
    v1::Event p;
    EventToProto({0.5, ImuIncrement{0, inf, 0}}, "hh", 1, &p);
    EXPECT_EQ(Message(p), "imu.dvy: not finite");
  }
  {
    v1::Event p;
    EventToProto({0.5, WifiScanEvent{{{"ap1", -60}, {"ap2", nan}}}}, "hh", 1, &p);
    EXPECT_EQ(Message(p), "wifi.readings[1].rssi_dbm: not finite");
    p.mutable_wifi()->mutable_readings(1)->set_rssi_dbm(31);
    EXPECT_EQ(Message(p), "wifi.readings[1].rssi_dbm: 31 outside [-150, 30] dBm");
  }
  v1::Event p = Odometry(0.1);
  p.mutable_time()->set_seconds(-1);
  EXPECT_EQ(Message(p), "time: before 1970-01-01");
  p = Odometry(0.1);
  p.mutable_time()->set_nanos(1'000'000'000);
  EXPECT_EQ(Message(p), "time: nanos 1000000000 outside [0, 1e9)");
  p = Odometry(0.1);
  p.mutable_time()->set_nanos(-5);
  EXPECT_EQ(Message(p), "time: nanos -5 outside [0, 1e9)");
  p = Odometry(0.1);
  p.clear_time();
  EXPECT_EQ(Message(p), "time: required");
  p = Odometry(0.1);
  p.clear_odometry();
  EXPECT_EQ(Message(p), "payload: required (one of odometry, imu, rfid, wifi, pose_fix)");
  // Unknown ids need the map: accepted here, refused by Resolve() on the server.
  v1::Event r;
  EventToProto({0.5, RfidScanEvent{{"no-such-tag"}}}, "agv-1", 1, &r);
  EXPECT_TRUE(EventFromProto(r, nullptr).ok());
}

TEST(ConvertEventTest, TimeIsNotWrittenOnError) {
  v1::Event p = Odometry(std::numeric_limits<double>::quiet_NaN());
  int64_t t_ns = 42;
  EXPECT_FALSE(EventFromProto(p, &t_ns).ok());
  EXPECT_EQ(t_ns, 42);
}

// --- site maps ---

SiteMapSpec FullMap() {
  SiteMapSpec s;
  s.tags = {{"uid-1", Vec2(1.5, -2.25), 0.01}, {"G0-1", Vec2(9, 9), 0}};
  TagGrid g;
  g.id_prefix = "G";
  g.origin = Vec2(-1, 0.5);
  g.pitch = 0.3;
  g.rows = 4;
  g.cols = 7;
  g.sigma = 0.002;
  s.tag_grids = {g, TagGrid{}};
  s.tag_grids[1].rows = 2;
  s.tag_grids[1].cols = 2;
  s.removed_tags = {"G1-1", "T0-0"};
  AccessPoint ap;
  ap.id = "02:00:00:00:00:01";
  ap.pos = Vec2(3, 4);
  ap.a_dbm = -42.5;
  ap.n = 2.7;
  ap.r_db2 = 3.5;
  s.access_points = {ap, AccessPoint{"ap2", Vec2(0, 0)}};
  StorageArea a;
  a.id = "aisle-1";
  a.xmin = 0;
  a.xmax = 2;
  a.ymin = 1;
  a.ymax = 10;
  a.constrained = ConstrainedVelocity::kVx;
  a.sigma = 0.5;
  StorageArea b = a;
  b.id = "aisle-2";
  b.constrained = ConstrainedVelocity::kVy;
  s.storage_areas = {a, b};
  s.zones = {{"dock-3", {Vec2(0, 0), Vec2(1, 0), Vec2(1, 1), Vec2(0, 1)}}, {"tri", {Vec2(5, 5), Vec2(6, 5), Vec2(5, 7)}}};
  RadioMapSpec rm;
  rm.pitch = 1.5;
  for (int b = 0; b < 2; ++b)
    for (int a = 0; a < 3; ++a)
      rm.nodes.push_back({Vec2(-0.5 + 1.5 * a, 2 + 1.5 * b),
                          {{"ap2", -61.0 - 0.1 * a - 1.0 / 3, 2.25 + b, 4 + a}, {ap.id, -70.5 + b, 0.0, 1}}});
  rm.nodes[3].readings.pop_back();  // an AP not heard at a node
  s.radio_map = rm;
  return s;
}

void ExpectSameMap(const SiteMapSpec& a, const SiteMapSpec& b) {
  ASSERT_EQ(a.tags.size(), b.tags.size());
  for (size_t i = 0; i < a.tags.size(); ++i) {
    EXPECT_EQ(a.tags[i].id, b.tags[i].id);
    EXPECT_EQ(a.tags[i].pos, b.tags[i].pos);
    EXPECT_TRUE(SameBits(a.tags[i].sigma, b.tags[i].sigma));
  }
  ASSERT_EQ(a.tag_grids.size(), b.tag_grids.size());
  for (size_t i = 0; i < a.tag_grids.size(); ++i) {
    const TagGrid &x = a.tag_grids[i], &y = b.tag_grids[i];
    EXPECT_EQ(x.id_prefix, y.id_prefix);
    EXPECT_EQ(x.origin, y.origin);
    EXPECT_TRUE(SameBits(x.pitch, y.pitch));
    EXPECT_EQ(x.rows, y.rows);
    EXPECT_EQ(x.cols, y.cols);
    EXPECT_TRUE(SameBits(x.sigma, y.sigma));
  }
  EXPECT_EQ(a.removed_tags, b.removed_tags);
  ASSERT_EQ(a.access_points.size(), b.access_points.size());
  for (size_t i = 0; i < a.access_points.size(); ++i) {
    const AccessPoint &x = a.access_points[i], &y = b.access_points[i];
    EXPECT_EQ(x.id, y.id);
    EXPECT_EQ(x.pos, y.pos);
    EXPECT_TRUE(SameBits(x.a_dbm, y.a_dbm));
    EXPECT_TRUE(SameBits(x.n, y.n));
    EXPECT_TRUE(SameBits(x.r_db2, y.r_db2));
  }
  ASSERT_EQ(a.storage_areas.size(), b.storage_areas.size());
  for (size_t i = 0; i < a.storage_areas.size(); ++i) {
    const StorageArea &x = a.storage_areas[i], &y = b.storage_areas[i];
    EXPECT_EQ(x.id, y.id);
    EXPECT_TRUE(SameBits(x.xmin, y.xmin));
    EXPECT_TRUE(SameBits(x.xmax, y.xmax));
    EXPECT_TRUE(SameBits(x.ymin, y.ymin));
    EXPECT_TRUE(SameBits(x.ymax, y.ymax));
    EXPECT_EQ(x.constrained, y.constrained);
    EXPECT_TRUE(SameBits(x.sigma, y.sigma));
  }
  ASSERT_EQ(a.zones.size(), b.zones.size());
  for (size_t i = 0; i < a.zones.size(); ++i) {
    EXPECT_EQ(a.zones[i].id, b.zones[i].id);
    EXPECT_EQ(a.zones[i].polygon, b.zones[i].polygon);
  }
  ASSERT_EQ(a.radio_map.has_value(), b.radio_map.has_value());
  if (!a.radio_map) return;
  EXPECT_TRUE(SameBits(a.radio_map->pitch, b.radio_map->pitch));
  ASSERT_EQ(a.radio_map->nodes.size(), b.radio_map->nodes.size());
  for (size_t i = 0; i < a.radio_map->nodes.size(); ++i) {
    const RadioMapNode &x = a.radio_map->nodes[i], &y = b.radio_map->nodes[i];
    EXPECT_EQ(x.pos, y.pos);
    ASSERT_EQ(x.readings.size(), y.readings.size());
    for (size_t k = 0; k < x.readings.size(); ++k) {
      EXPECT_EQ(x.readings[k].ap_id, y.readings[k].ap_id);
      EXPECT_TRUE(SameBits(x.readings[k].mean_dbm, y.readings[k].mean_dbm));
      EXPECT_TRUE(SameBits(x.readings[k].var_db2, y.readings[k].var_db2));
      EXPECT_EQ(x.readings[k].count, y.readings[k].count);
    }
  }
}

TEST(ConvertSiteMapTest, RoundTripsEveryField) {
  const SiteMapSpec s = FullMap();
  v1::SiteMap m;
  SiteMapSpecToProto(s, &m);
  EXPECT_EQ(m.tags_size(), 2);
  EXPECT_EQ(m.tag_grids(0).id_prefix(), "G");
  EXPECT_EQ(m.storage_areas(1).constrained(), v1::CONSTRAINED_AXIS_VY);
  EXPECT_EQ(m.radio_map().nodes_size(), 6);
  EXPECT_EQ(m.radio_map().nodes(3).readings_size(), 1);
  auto back = SiteMapFromProto(m);
  ASSERT_TRUE(back.ok()) << back.status().message();
  ExpectSameMap(*back, s);
  // Replaces, never appends.
  SiteMapSpecToProto(s, &m);
  EXPECT_EQ(m.tags_size(), 2);
  EXPECT_EQ(m.zones_size(), 2);
  // The empty map.
  v1::SiteMap e;
  SiteMapSpecToProto(SiteMapSpec{}, &e);
  auto empty = SiteMapFromProto(e);
  ASSERT_TRUE(empty.ok());
  ExpectSameMap(*empty, SiteMapSpec{});
  // The map validates as a SiteMap after the round trip, with its radio map model.
  auto built = SiteMap::Create(*back);
  ASSERT_TRUE(built.ok()) << built.status().message();
  EXPECT_NE((*built)->radio_map(), nullptr);
  // Without a radio map the field stays unset (and the map has none).
  SiteMapSpec no_rm = s;
  no_rm.radio_map.reset();
  SiteMapSpecToProto(no_rm, &m);
  EXPECT_FALSE(m.has_radio_map());
  EXPECT_FALSE(SiteMapFromProto(m)->radio_map.has_value());
}

TEST(ConvertSiteMapTest, ServerChecksAndDefaults) {
  v1::SiteMap m;
  m.add_tag_grids()->set_rows(3);  // empty prefix: "T"
  auto s = SiteMapFromProto(m);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->tag_grids[0].id_prefix, "T");

  v1::SiteMap big;
  auto* g = big.add_tag_grids();
  g->set_rows(10'000);
  g->set_cols(1'001);
  EXPECT_EQ(SiteMapFromProto(big).status().message(), "map.tag_grids[0]: more than 10 million tags");

  v1::SiteMap area;
  area.add_storage_areas()->set_id("a1");
  auto st = SiteMapFromProto(area).status();
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(st.message(), "map.storage_areas[0] (id 'a1').constrained: required (CONSTRAINED_AXIS_VX or _VY)");
}

// --- devices ---

DeviceSpec FullDevice() {
  DeviceSpec d;
  d.display_name = "Forklift 7";
  d.kind = DeviceKind::kHandheld;
  DeviceConfig& c = d.config;
  c.reader.antenna = Pose2{0.3, -0.1, 0.25};
  c.reader.shape = DetectionShape::kRectangle;
  c.reader.radius = 0.07;
  c.reader.width = 0.3;
  c.reader.height = 0.15;
  c.reader.R << 2e-4, 1e-5, 1e-5, 3e-4;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) c.odometry.alpha(i, j) = 0.001 * (i * 4 + j + 1);
  c.imu.P_diag << 1e-7, 2e-7, 3e-9;
  c.imu.Q_diag << 1e-8, 2e-8, 3e-5, 4e-5, 5e-8;
  c.imu.sigma0_diag << 4, 5, 0.02, 0.03, 16;
  c.imu.nominal_dt = 0.05;
  c.filter.kind = "pf";
  c.filter.particles = 123;
  c.filter.speed_constraint = false;
  c.filter.seed = 9;
  c.filter.miss_reads = 3;
  c.filter.wifi_gate_chi2 = 9.5;
  c.filter.wifi_bias_fraction = 0.69;
  c.filter.wifi_bias_corr_m = 5.3;
  c.filter.wifi_bias_tau_s = 120;
  c.filter.wifi_use_radio_map = true;
  return d;
}

void ExpectSameDevice(const DeviceSpec& a, const DeviceSpec& b) {
  EXPECT_EQ(a.display_name, b.display_name);
  EXPECT_EQ(a.kind, b.kind);
  const DeviceConfig &x = a.config, &y = b.config;
  EXPECT_TRUE(SameBits(x.reader.antenna.x, y.reader.antenna.x));
  EXPECT_TRUE(SameBits(x.reader.antenna.y, y.reader.antenna.y));
  EXPECT_TRUE(SameBits(x.reader.antenna.theta, y.reader.antenna.theta));
  EXPECT_EQ(x.reader.shape, y.reader.shape);
  EXPECT_TRUE(SameBits(x.reader.radius, y.reader.radius));
  EXPECT_TRUE(SameBits(x.reader.width, y.reader.width));
  EXPECT_TRUE(SameBits(x.reader.height, y.reader.height));
  EXPECT_EQ(x.reader.R, y.reader.R);
  EXPECT_EQ(x.odometry.alpha, y.odometry.alpha);
  EXPECT_EQ(x.imu.P_diag, y.imu.P_diag);
  EXPECT_EQ(x.imu.Q_diag, y.imu.Q_diag);
  EXPECT_EQ(x.imu.sigma0_diag, y.imu.sigma0_diag);
  EXPECT_TRUE(SameBits(x.imu.nominal_dt, y.imu.nominal_dt));
  EXPECT_EQ(x.filter.kind, y.filter.kind);
  EXPECT_EQ(x.filter.particles, y.filter.particles);
  EXPECT_EQ(x.filter.speed_constraint, y.filter.speed_constraint);
  EXPECT_EQ(x.filter.seed, y.filter.seed);
  // The issue-9 options travel too (the daemon ran these kinds with the defaults before).
  EXPECT_EQ(x.filter.miss_reads, y.filter.miss_reads);
  EXPECT_EQ(x.filter.wifi_gate_chi2, y.filter.wifi_gate_chi2);
  EXPECT_TRUE(SameBits(x.filter.wifi_bias_fraction, y.filter.wifi_bias_fraction));
  EXPECT_TRUE(SameBits(x.filter.wifi_bias_corr_m, y.filter.wifi_bias_corr_m));
  EXPECT_TRUE(SameBits(x.filter.wifi_bias_tau_s, y.filter.wifi_bias_tau_s));
  EXPECT_EQ(x.filter.wifi_use_radio_map, y.filter.wifi_use_radio_map);
}

TEST(ConvertDeviceTest, SpecRoundTripsEveryField) {
  for (const DeviceSpec& d : {FullDevice(), DeviceSpec{}}) {
    v1::Device p;
    DeviceSpecToProto(d, &p);
    auto back = DeviceSpecFromProto(p);
    ASSERT_TRUE(back.ok()) << back.status().message();
    ExpectSameDevice(*back, d);
    DeviceSpecToProto(d, &p);  // replaces, never appends
    EXPECT_EQ(p.odometry_noise().alpha_size(), 12);
    EXPECT_EQ(p.rfid_reader().measurement_covariance_size(), 4);
  }
}

TEST(ConvertDeviceTest, ConfigToProtoSetsEveryFieldForTheClient) {
  const DeviceSpec d = FullDevice();
  v1::Device p;
  DeviceConfigToProto(d.config, v1::DEVICE_KIND_VEHICLE, &p);
  EXPECT_EQ(p.kind(), v1::DEVICE_KIND_VEHICLE);
  EXPECT_EQ(p.display_name(), "");
  EXPECT_EQ(p.filter().kind(), "pf");
  EXPECT_EQ(p.filter().particles(), 123);
  EXPECT_EQ(p.filter().seed(), 9u);
  EXPECT_TRUE(p.filter().has_speed_constraint());
  EXPECT_TRUE(p.rfid_reader().has_antenna_x());
  EXPECT_EQ(p.rfid_reader().shape(), v1::DETECTION_SHAPE_RECTANGLE);
  EXPECT_EQ(p.odometry_noise().alpha(11), 0.012);
  EXPECT_EQ(p.imu_noise().q_diag_size(), 5);
  EXPECT_EQ(p.imu_noise().nominal_dt(), 0.05);
  auto back = DeviceSpecFromProto(p);
  ASSERT_TRUE(back.ok());
  DeviceSpec want = d;
  want.display_name.clear();
  want.kind = DeviceKind::kVehicle;
  ExpectSameDevice(*back, want);
}

TEST(ConvertDeviceTest, AbsentFieldsTakeTheCoreDefaults) {
  v1::Device p;
  p.set_kind(v1::DEVICE_KIND_VEHICLE);
  p.mutable_rfid_reader()->set_radius(0.045);
  p.mutable_filter()->set_particles(50);
  auto d = DeviceSpecFromProto(p);
  ASSERT_TRUE(d.ok());
  DeviceSpec want;
  want.config.reader.radius = 0.045;
  want.config.filter.kind = "";  // the device kind's default, applied by the server
  want.config.filter.particles = 50;
  ExpectSameDevice(*d, want);
}

TEST(ConvertDeviceTest, BadDevicesNameTheField) {
  v1::Device p;
  EXPECT_EQ(DeviceSpecFromProto(p).status().message(),
            "device.kind: required (DEVICE_KIND_VEHICLE or DEVICE_KIND_HANDHELD)");
  p.set_kind(v1::DEVICE_KIND_HANDHELD);
  p.mutable_odometry_noise()->add_alpha(1);
  EXPECT_EQ(DeviceSpecFromProto(p).status().message(),
            "device.odometry_noise.alpha: expected 12 values (3x4 row-major), got 1");
  p.clear_odometry_noise();
  p.mutable_rfid_reader()->add_measurement_covariance(1);
  EXPECT_EQ(DeviceSpecFromProto(p).status().message(),
            "device.rfid_reader.measurement_covariance: expected 4 values (2x2 row-major), got 1");
  p.clear_rfid_reader();
  p.mutable_imu_noise()->add_q_diag(1);
  EXPECT_EQ(DeviceSpecFromProto(p).status().message(), "device.imu_noise.q_diag: expected 5 values");
  EXPECT_EQ(DeviceKindToProto(DeviceKind::kHandheld), v1::DEVICE_KIND_HANDHELD);
  EXPECT_EQ(*DeviceKindFromProto(v1::DEVICE_KIND_VEHICLE, "kind"), DeviceKind::kVehicle);
  EXPECT_FALSE(DeviceKindFromProto(v1::DEVICE_KIND_UNSPECIFIED, "kind").ok());
}

// --- filters ---

TEST(ConvertFilterTest, FilterSpecSetsOnlyTheGivenOptions) {
  v1::FilterConfig f;
  FilterSpecToProto(*ParseFilterSpec("cekf"), &f);
  EXPECT_EQ(f.kind(), "cekf");
  EXPECT_FALSE(f.has_particles());
  EXPECT_FALSE(f.has_speed_constraint());
  FilterSpecToProto(*ParseFilterSpec("pf:250"), &f);
  EXPECT_EQ(f.kind(), "pf");
  EXPECT_EQ(f.particles(), 250);
  v1::FilterConfig g;
  FilterSpecToProto(*ParseFilterSpec("ekf_wifi_mh:unconstrained"), &g);
  EXPECT_EQ(g.kind(), "ekf_wifi_mh");
  ASSERT_TRUE(g.has_speed_constraint());
  EXPECT_FALSE(g.speed_constraint());
  EXPECT_FALSE(g.has_particles());
  EXPECT_FALSE(g.has_wifi_radio_map());
  // "radio_map" travels (an apply file's spec string reached the server without it before).
  v1::FilterConfig r;
  FilterSpecToProto(*ParseFilterSpec("pf_wifi:300:radio_map"), &r);
  EXPECT_EQ(r.kind(), "pf_wifi");
  EXPECT_EQ(r.particles(), 300);
  ASSERT_TRUE(r.has_wifi_radio_map());
  EXPECT_TRUE(r.wifi_radio_map());
}

}  // namespace
}  // namespace locd::convert
