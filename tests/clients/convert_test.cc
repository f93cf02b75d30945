// CLI helpers of the client library (times, names, kinds) and the synthetic fleet. The core <->
// proto conversions are tested in tests/proto/convert_test.cc.
#include "clients/client/convert.h"

#include <gtest/gtest.h>

#include "clients/client/connection.h"
#include "clients/client/synthetic_fleet.h"

namespace locd::client {
namespace {

TEST(ConvertTest, ParseTimeAcceptsSecondsAndRfc3339) {
  auto a = ParseTime("1714564800.5", "--at");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->seconds(), 1714564800);
  EXPECT_EQ(a->nanos(), 500'000'000);
  auto b = ParseTime("2024-05-01T12:00:00Z", "--at");
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(b->seconds(), 1714564800);
  auto c = ParseTime("yesterday", "--at");
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("--at"), std::string::npos);
  EXPECT_EQ(FormatTimestamp(*b), "2024-05-01T12:00:00.000000000Z");
}

TEST(ConvertTest, NamesAndKinds) {
  std::string t, s;
  EXPECT_TRUE(ParseSiteName("tenants/acme/sites/hall-3", "--site", &t, &s).ok());
  EXPECT_EQ(t, "acme");
  EXPECT_EQ(s, "hall-3");
  EXPECT_FALSE(ParseSiteName("tenants/acme", "--site", &t, &s).ok());
  EXPECT_FALSE(ParseSiteName("tenants/acme/sites/x/devices/y", "--site", &t, &s).ok());
  EXPECT_EQ(TenantOf("tenants/acme/sites/x"), "acme");
  EXPECT_EQ(TenantOf("tenants/acme"), "acme");
  EXPECT_EQ(TenantOf("sites/x"), "");
  EXPECT_EQ(*ParseKind("Vehicle", "--kind"), locd::v1::DEVICE_KIND_VEHICLE);
  EXPECT_EQ(*ParseKind("handheld", "--kind"), locd::v1::DEVICE_KIND_HANDHELD);
  EXPECT_FALSE(ParseKind("truck", "--kind").ok());
}

TEST(SyntheticFleetTest, NativeRatesAndTimeOrder) {
  SyntheticSite site;
  const int64_t t0 = 1'700'000'000'000'000'000;
  SyntheticDevice v(site.spec(), SyntheticKind::kVehicle, 1, 1, t0);
  SyntheticDevice h(site.spec(), SyntheticKind::kHandheld, 1, 1, t0);
  google::protobuf::RepeatedPtrField<locd::v1::Event> ev, eh;
  uint64_t sv = 1, sh = 1;
  v.Generate(t0 + 10'000'000'000, "veh", &sv, &ev);
  h.Generate(t0 + 10'000'000'000, "hh", &sh, &eh);
  int odo = 0, rfid = 0, tags = 0, imu = 0, wifi = 0;
  int64_t prev = 0;
  for (const auto& e : ev) {
    const int64_t t = convert::TimestampNanos(e.time());
    EXPECT_GE(t, prev);
    prev = t;
    odo += e.has_odometry();
    rfid += e.has_rfid();
    if (e.has_rfid()) tags += e.rfid().tag_ids_size();
  }
  for (const auto& e : eh) {
    imu += e.has_imu();
    wifi += e.has_wifi();
  }
  EXPECT_EQ(odo, 3333);  // 333 Hz for 10 s
  EXPECT_EQ(rfid, 500);  // 50 Hz
  EXPECT_GT(tags, 20);   // drives over the tag rows
  EXPECT_EQ(imu, 100);   // 10 Hz
  EXPECT_GE(wifi, 9);    // ~1 Hz
  EXPECT_LE(wifi, 10);
  EXPECT_EQ(sv, static_cast<uint64_t>(odo + rfid + 1));
  // Generation continues where it stopped.
  google::protobuf::RepeatedPtrField<locd::v1::Event> more;
  v.Generate(t0 + 10'100'000'000, "veh", &sv, &more);
  ASSERT_GT(more.size(), 0);
  EXPECT_GT(convert::TimestampNanos(more.Get(0).time()), prev);
}

}  // namespace
}  // namespace locd::client
