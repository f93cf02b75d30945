// The one filter-spec parser (core/filters/filter_spec.h) that locsim, locctl (apply, simulate)
// and the benchmarks share.
#include "core/filters/filter_spec.h"

#include <gtest/gtest.h>

#include <string>

namespace locd {
namespace {

std::string Error(std::string_view spec) {
  auto s = ParseFilterSpec(spec);
  EXPECT_FALSE(s.ok()) << spec;
  EXPECT_EQ(s.status().code(), StatusCode::kInvalidArgument);
  return std::string(s.status().message());
}

TEST(FilterSpecTest, EveryKnownKindParsesWithoutOptions) {
  for (const std::string& k : KnownFilterKinds()) {
    auto s = ParseFilterSpec(k);
    ASSERT_TRUE(s.ok()) << k;
    EXPECT_EQ(s->kind, k);
    EXPECT_FALSE(s->particles);
    EXPECT_FALSE(s->speed_constraint);
    EXPECT_TRUE(IsKnownFilterKind(k));
  }
  EXPECT_FALSE(IsKnownFilterKind("kalman"));
}

TEST(FilterSpecTest, Options) {
  EXPECT_EQ(*ParseFilterSpec("pf:1")->particles, 1);
  EXPECT_EQ(*ParseFilterSpec("pf:1000")->particles, 1000);
  EXPECT_EQ(*ParseFilterSpec("pf:1000000")->particles, kMaxParticles);
  EXPECT_TRUE(*ParseFilterSpec("ekf_wifi:constrained")->speed_constraint);
  EXPECT_FALSE(*ParseFilterSpec("ekf_wifi:unconstrained")->speed_constraint);
  // The multi-hypothesis variant takes the same option (the apply file used to refuse it).
  auto mh = ParseFilterSpec("ekf_wifi_mh:unconstrained");
  ASSERT_TRUE(mh.ok());
  EXPECT_EQ(mh->kind, "ekf_wifi_mh");
  EXPECT_FALSE(*mh->speed_constraint);
}

// miss_reads of the CEKF (issue 9: with 20% missed reads case 3 fired after one miss and it
// could not be configured).
TEST(FilterSpecTest, MissReads) {
  EXPECT_EQ(*ParseFilterSpec("cekf:miss_reads=3")->miss_reads, 3);
  EXPECT_EQ(*ParseFilterSpec("cekf_ht:miss_reads=1")->miss_reads, 1);
  EXPECT_FALSE(ParseFilterSpec("cekf")->miss_reads);
  EXPECT_NE(Error("cekf:miss_reads=0").find("miss_reads must be an integer in [1, 50]"), std::string::npos);
  EXPECT_NE(Error("cekf:miss_reads=51").find("miss_reads"), std::string::npos);
  EXPECT_NE(Error("cekf:miss_reads=x").find("miss_reads"), std::string::npos);
  EXPECT_NE(Error("qekf:miss_reads=3").find("takes no option"), std::string::npos);
  FilterConfig c;
  c.particles = 77;
  ASSERT_TRUE(ParseFilterSpec("cekf:miss_reads=4", &c).ok());
  EXPECT_EQ(c.kind, "cekf");
  EXPECT_EQ(c.miss_reads, 4);
  EXPECT_EQ(c.particles, 77);
}

TEST(FilterSpecTest, InvalidSpecsNameTheSpecAndWhy) {
  const std::string known = "(known: odometry, cekf, cekf_ht, cekf_pass, cekf_mh, qekf, pf, ekf_wifi, ekf_wifi_mh, ekf_wifi_bias, pf_wifi)";
  EXPECT_EQ(Error("kalman"), "filter 'kalman': unknown kind 'kalman' " + known);
  EXPECT_EQ(Error(""), "filter '': unknown kind '' " + known);
  EXPECT_EQ(Error("PF:10"), "filter 'PF:10': unknown kind 'PF' " + known);  // case-sensitive
  const std::string range = "particle count must be an integer in [1, 1000000]";
  EXPECT_EQ(Error("pf:0"), "filter 'pf:0': " + range);
  EXPECT_EQ(Error("pf:-3"), "filter 'pf:-3': " + range);
  EXPECT_EQ(Error("pf:1000001"), "filter 'pf:1000001': " + range);
  EXPECT_EQ(Error("pf:99999999999999999999"), "filter 'pf:99999999999999999999': " + range);
  EXPECT_EQ(Error("pf:12x"), "filter 'pf:12x': " + range);  // the apply file's stoi took 12
  EXPECT_EQ(Error("pf:"), "filter 'pf:': " + range);
  EXPECT_EQ(Error("pf: 5"), "filter 'pf: 5': " + range);
  EXPECT_EQ(Error("cekf:3"), "filter 'cekf:3': 'cekf' takes no option '3'");
  // locctl simulate used to accept any kind with ":constrained" and ignore it.
  EXPECT_EQ(Error("cekf:unconstrained"), "filter 'cekf:unconstrained': 'cekf' takes no option 'unconstrained'");
  EXPECT_EQ(Error("ekf_wifi:fast"), "filter 'ekf_wifi:fast': 'ekf_wifi' takes no option 'fast'");
  EXPECT_EQ(Error("ekf_wifi:"), "filter 'ekf_wifi:': 'ekf_wifi' takes no option ''");
}

TEST(FilterSpecTest, IntoFilterConfigKeepsWhatTheSpecDoesNotSay) {
  FilterConfig c;
  c.seed = 9;
  c.particles = 77;
  ASSERT_TRUE(ParseFilterSpec("ekf_wifi:unconstrained", &c).ok());
  EXPECT_EQ(c.kind, "ekf_wifi");
  EXPECT_FALSE(c.speed_constraint);
  EXPECT_EQ(c.particles, 77);
  EXPECT_EQ(c.seed, 9u);
  ASSERT_TRUE(ParseFilterSpec("pf:250", &c).ok());
  EXPECT_EQ(c.kind, "pf");
  EXPECT_EQ(c.particles, 250);
  EXPECT_FALSE(c.speed_constraint);
  const FilterConfig before = c;
  EXPECT_FALSE(ParseFilterSpec("pf:0", &c).ok());
  EXPECT_EQ(c.kind, before.kind);
  EXPECT_EQ(c.particles, before.particles);
}

TEST(FilterSpecTest, CheckHelpers) {
  EXPECT_TRUE(CheckParticleCount(1).ok());
  EXPECT_TRUE(CheckParticleCount(kMaxParticles).ok());
  EXPECT_EQ(CheckParticleCount(0).message(), "particle count must be an integer in [1, 1000000]");
  EXPECT_EQ(CheckParticleCount(int64_t{1} << 40).code(), StatusCode::kInvalidArgument);
  EXPECT_TRUE(CheckFilterKind("qekf").ok());
  EXPECT_EQ(CheckFilterKind("ukf").message().substr(0, 17), "unknown kind 'ukf");
}

}  // namespace
}  // namespace locd
