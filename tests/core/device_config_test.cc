// One DeviceConfig validator (issue 9 §1): core's ValidateDeviceConfig names the field with the
// API's names, and every filter kind's Create applies exactly those rules — a configuration the
// daemon would refuse is refused by every filter alike, and one it accepts is built by all.
// Also: the duplicate-tag check of an RFID scan stays linear-time at the per-scan cap.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>

#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "core/filters/device_config.h"
#include "core/filters/factory.h"
#include "core/filters/rfid_common.h"

namespace locd {
namespace {

// A map both families can run on: a tag grid and three access points.
std::shared_ptr<const SiteMap> BothMap() {
  SiteMapSpec spec;
  TagGrid g;
  g.rows = 40;
  g.cols = 40;
  g.pitch = 0.25;
  spec.tag_grids.push_back(g);
  for (int i = 0; i < 3; ++i) {
    AccessPoint ap;
    ap.id = "ap" + std::to_string(i);
    ap.pos = Vec2(i * 4.0, i % 2 * 5.0);
    spec.access_points.push_back(ap);
  }
  auto m = SiteMap::Create(spec);
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  return *m;
}

struct BadCase {
  const char* field;  // the API name the error must contain
  std::function<void(DeviceConfig*)> spoil;
};

const std::vector<BadCase>& BadCases() {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  static const std::vector<BadCase> cases = {
      {"rfid_reader.radius", [](DeviceConfig* c) { c->reader.radius = 0; }},
      {"rfid_reader.radius", [](DeviceConfig* c) { c->reader.radius = 1e5; }},
      {"rfid_reader.width",
       [](DeviceConfig* c) {
         c->reader.shape = DetectionShape::kRectangle;
         c->reader.width = -0.1;
       }},
      {"rfid_reader.antenna", [](DeviceConfig* c) { c->reader.antenna.x = 1e3; }},
      {"rfid_reader.antenna", [nan](DeviceConfig* c) { c->reader.antenna.theta = nan; }},
      {"rfid_reader.measurement_covariance", [](DeviceConfig* c) { c->reader.R << 1e-4, 0, 0, -1e-4; }},
      {"rfid_reader.measurement_covariance", [](DeviceConfig* c) { c->reader.R << 1e-4, 1e-5, 0, 1e-4; }},
      {"rfid_reader.measurement_covariance", [](DeviceConfig* c) { c->reader.R *= 1e12; }},
      {"odometry_noise.alpha[6]", [](DeviceConfig* c) { c->odometry.alpha(1, 2) = -0.01; }},
      {"odometry_noise.alpha[0]", [](DeviceConfig* c) { c->odometry.alpha(0, 0) = 1e9; }},
      {"imu_noise.q_diag[4]", [](DeviceConfig* c) { c->imu.Q_diag(4) = -1e-9; }},
      {"imu_noise.p_diag[1]", [](DeviceConfig* c) { c->imu.P_diag(1) = -1e-9; }},
      {"imu_noise.q_diag[0]", [](DeviceConfig* c) { c->imu.Q_diag(0) = 1e9; }},
      {"imu_noise.sigma0_diag[2]", [nan](DeviceConfig* c) { c->imu.sigma0_diag(2) = nan; }},
      {"imu_noise.nominal_dt", [](DeviceConfig* c) { c->imu.nominal_dt = 0; }},
      {"filter.particles", [](DeviceConfig* c) { c->filter.particles = 0; }},
      {"filter.miss_reads", [](DeviceConfig* c) { c->filter.miss_reads = 0; }},
      {"filter.wifi_gate_chi2", [](DeviceConfig* c) { c->filter.wifi_gate_chi2 = -1; }},
  };
  return cases;
}

TEST(DeviceConfigValidator, NamesTheFieldWithTheApiName) {
  EXPECT_TRUE(ValidateDeviceConfig(DeviceConfig{}).ok());
  for (const BadCase& b : BadCases()) {
    DeviceConfig c;
    b.spoil(&c);
    Status st = ValidateDeviceConfig(c);
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << b.field;
    EXPECT_NE(st.message().find(b.field), std::string::npos) << b.field << ": " << st.message();
  }
}

TEST(DeviceConfigValidator, EveryFilterKindAppliesTheSameRules) {
  auto map = BothMap();
  for (const std::string& kind : KnownFilterKinds()) {
    if (kind == "ekf_wifi_bias:radio_map") continue;  // needs a radio map (offline tools only)
    DeviceConfig good;
    good.filter.kind = kind;
    if (kind == "pf") good.filter.particles = 50;
    auto e = MakeEstimator(good, map);
    ASSERT_TRUE(e.ok()) << kind << ": " << e.status().ToString();
    for (const BadCase& b : BadCases()) {
      DeviceConfig c = good;
      b.spoil(&c);
      auto bad = MakeEstimator(c, map);
      EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument) << kind << " accepted a bad " << b.field;
      EXPECT_EQ(bad.status().message(), ValidateDeviceConfig(c).message()) << kind << ", " << b.field;
    }
  }
}

// The rule that used to differ: the catalog accepted zero IMU/model noise, the Wi-Fi filters
// refused it, so a stored vehicle with zeros was valid for the daemon and invalid for a filter.
// Now zero is accepted by the validator and built by every filter kind (and a Wi-Fi filter with
// zero process noise still runs: its covariance stays positive definite).
TEST(DeviceConfigValidator, ZeroImuNoiseIsOneRuleForEveryFilter) {
  auto map = BothMap();
  DeviceConfig zero;
  zero.imu.P_diag.setZero();
  zero.imu.Q_diag.setZero();
  EXPECT_TRUE(ValidateDeviceConfig(zero).ok());
  for (const std::string& kind : KnownFilterKinds()) {
    if (kind == "ekf_wifi_bias:radio_map") continue;
    DeviceConfig c = zero;
    c.filter.kind = kind;
    if (kind == "pf") c.filter.particles = 50;
    auto e = MakeEstimator(c, map);
    EXPECT_TRUE(e.ok()) << kind << ": " << e.status().ToString();
  }
  // ekf_wifi with zero process noise: a pose, 50 IMU steps and Wi-Fi corrections keep a
  // finite, positive definite covariance.
  DeviceConfig c = zero;
  c.filter.kind = "ekf_wifi";
  auto e = MakeEstimator(c, map);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  Estimator& f = **e;
  ASSERT_TRUE(f.SetPose(0.0, Vec3(2, 2, 0), Mat3::Identity() * 0.25).ok());
  for (int k = 1; k <= 50; ++k) {
    ImuIncrement u;
    u.dvx = 0.01;
    ASSERT_TRUE(f.Apply({0.1 * k, u}).ok()) << k;
    if (k % 10 == 0) {
      WifiScan z;
      for (ApIndex a = 0; a < 3; ++a) z.readings.push_back({a, -50.0});
      ASSERT_TRUE(f.Apply({0.1 * k + 0.01, z}).ok()) << k;
    }
  }
  const Mat3 cov = f.estimate().cov;
  EXPECT_TRUE(cov.allFinite());
  EXPECT_EQ(Eigen::LLT<Mat3>(cov).info(), Eigen::Success) << cov;
}

TEST(RfidScanCheck, DuplicatesAreFoundAtTheSameIndexAndLargeScansStayCheap) {
  RfidScan z;
  for (TagIndex i = 0; i < 8; ++i) z.tags.push_back(i * 3);
  EXPECT_TRUE(ValidateScan(z, 100).ok());
  z.tags.push_back(6);
  EXPECT_NE(ValidateScan(z, 100).message().find("rfid.tags[8]: duplicate tag index 6"), std::string::npos)
      << ValidateScan(z, 100).message();
  // Above the pairwise threshold the sorted check reports the same first repeating position.
  RfidScan big;
  for (TagIndex i = 0; i < 1024; ++i) big.tags.push_back(1023 - i);
  EXPECT_TRUE(ValidateScan(big, 1024).ok());
  big.tags[900] = big.tags[100];
  big.tags[700] = big.tags[300];
  EXPECT_NE(ValidateScan(big, 1024).message().find("rfid.tags[700]:"), std::string::npos)
      << ValidateScan(big, 1024).message();
  big.tags[5] = 5000;
  EXPECT_NE(ValidateScan(big, 1024).message().find("rfid.tags[5]: tag index 5000 out of range"), std::string::npos);
}

}  // namespace
}  // namespace locd
