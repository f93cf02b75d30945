// Scenario: everything one simulated experiment needs — the site map, the device's
// configuration as the filters see it, the ground-truth motion and the sensor simulators'
// parameters (what the world does). Loaded from JSON or YAML; the schema is documented in
// docs/formats.md. Units: metres, seconds, radians; fields ending in _deg are degrees.
//
// Thread safety: value type.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/geometry.h"
#include "core/common/status.h"
#include "core/filters/device_config.h"
#include "core/map/site_map.h"

namespace locd::sim {

enum class HeadingMode {
  kConstant,  // heading fixed (omnidirectional / Mecanum vehicle, paper 1)
  kTangent,   // heading = direction of travel + offset; turns in place at corners
};

enum class TruthMode {
  kPlanned,         // the vehicle follows the planned path exactly; odometry measures it with noise
  kOdometryDriven,  // the vehicle is steered by its odometry: the encoders report the planned
                    // increments and the true pose integrates them with the alpha noise
};

// A path of straight legs (start -> waypoints, repeated `laps` times), each driven with a
// trapezoidal speed profile from standstill to standstill.
struct TrajectorySpec {
  Vec2 start{0, 0};
  std::vector<Vec2> waypoints;
  int laps = 1;
  double speed = 0.1;     // cruise speed, m/s
  double accel = 0.2;     // m/s^2
  double yaw_rate = 0.7853981633974483;   // turn-in-place rate limit, rad/s (45 deg/s)
  double yaw_accel = 1.5707963267948966;  // rad/s^2 (90 deg/s^2)
  HeadingMode heading_mode = HeadingMode::kConstant;
  double heading = 0;                     // kConstant
  double heading_offset = 0;              // kTangent
  std::optional<double> initial_heading;  // kTangent: heading at t = 0 (else the first leg's)
  double start_dwell = 0;                 // s standing still before the first leg
  double corner_dwell = 0;                // s standing still at every waypoint
  double end_dwell = 0;                   // s standing still at the end
  TruthMode truth = TruthMode::kPlanned;
};

// Real recording: the Labyrinth data set (TU Chemnitz), wheel odometry plus ground truth.
struct LabyrinthSpec {
  std::string input_path;         // file with odom2diff lines (resolved against the scenario's dir)
  std::string ground_truth_path;  // file with point2 lines
  // Conversion of one odom2diff sample (columns v3, v4, wheel distance b):
  //   v = (v3 + v4) / 2,  omega = yaw_sign * (v3 - v4) / (wheel_base_factor * b)
  // The data set's own software (libRSF) uses yaw_sign = -1, wheel_base_factor = 2.
  double yaw_sign = -1;
  double wheel_base_factor = 2;
  // Ground-truth heading (not recorded) from the direction of travel over +-window samples;
  // held while slower than min_speed.
  int heading_window = 2;
  double min_speed = 0.05;
};

struct OdometrySimSpec {
  bool enabled = false;
  int64_t period_ns = 3'000'000;
  OdometryNoiseConfig noise;  // alpha of the simulated vehicle (default: the device's)
};

struct RfidSimSpec {
  bool enabled = false;
  int64_t period_ns = 20'000'000;
  int64_t phase_ns = 0;          // first read at phase + period
  double delay_min = 0;          // s, uniform communication delay (read -> report)
  double delay_max = 0;
  double tag_sigma = -1;         // m, true tag position = nominal + N(0, tag_sigma^2 I) per axis;
                                 // < 0: each tag's placement sigma from the map
  double miss_probability = 0;   // per tag and read
  RfidReaderConfig reader;       // true reader geometry (default: the device's)
};

struct ImuSimSpec {
  bool enabled = false;
  int64_t period_ns = 100'000'000;
  Eigen::Vector3d P_diag{9.424e-8, 9.424e-8, 0.247e-8};  // IMU noise s_k (default: the device's)
};

// Absolute pose fixes (core/events/pose_fix.h): a laser localizer or camera every period_s,
// or, with stations, a docking station / fiducial marker that fixes the device only while its
// true position is within radius_m of the station. Each fix is the true pose plus Gaussian
// noise of std sigma_xy per axis (and sigma_theta, if given; else the fix has no heading),
// with that diagonal covariance.
struct PoseFixSimSpec {
  bool enabled = false;
  int64_t period_ns = 10'000'000'000;
  int64_t phase_ns = 0;
  double sigma_xy = 0.02;
  std::optional<double> sigma_theta;  // rad; absent: fixes without a heading
  struct Station {
    Vec2 pos{0, 0};
    double radius_m = 0.5;
  };
  std::vector<Station> stations;  // empty: everywhere
};

// Spatially correlated shadowing (core/sim/shadowing_field.h) plus a temporal AR(1) part,
// both per AP, added to the white shadowing of WifiSimSpec::shadowing_db. Opt-in: a scenario
// without "correlated_shadowing" draws no random number for it (its logs are unchanged).
struct CorrelatedShadowingSpec {
  bool enabled = false;
  double sigma_db = 4.0;           // σ_s of the spatial field (eq. S1)
  double correlation_m = 5.0;      // L of eq. S1
  double temporal_sigma_db = 0.0;  // σ_t of the AR(1) part (0: none)
  double temporal_tau_s = 30.0;    // its time constant τ
  int components = 256;            // M sinusoids per field (eq. S2)
};

// Access points of other networks heard in the scans (ids "foreign-NN", not in the map).
struct ForeignApSpec {
  int count = 0;              // distinct foreign APs
  double probability = 0.5;   // each is in a given scan with this probability
  double rssi_min_dbm = -92;  // RSSI uniform in [min, max]
  double rssi_max_dbm = -60;
};

// Multipath spikes: a reading is off by ±U[min_db, max_db] (random sign) with `probability`.
struct RssiOutlierSpec {
  double probability = 0;
  double min_db = 10;
  double max_db = 25;
};

// An access point whose true position changes at time at_s while the map keeps the old one.
struct MovedApSpec {
  std::string id;
  Vec2 pos{0, 0};
  double at_s = 0;
};

struct WifiSimSpec {
  bool enabled = false;
  int64_t period_ns = 4'000'000'000;
  int64_t phase_ns = 0;
  double shadowing_db = -1;           // std of the log-normal shadowing; < 0: sqrt(AP's r_db2)
  double scan_miss_probability = 0;   // whole scan lost
  double ap_miss_probability = 0;     // one AP not heard in a scan
  double min_rssi_dbm = -95;          // receiver sensitivity
  double quantize_db = 0;             // > 0: round RSSI to this step (real drivers report 1 dB)
  CorrelatedShadowingSpec correlated;  // "correlated_shadowing"
  ForeignApSpec foreign;               // "foreign_aps"
  RssiOutlierSpec outliers;            // "outliers"
  std::vector<MovedApSpec> moved_aps;  // "moved_aps"
};

// A radio survey of the site (`locsim survey`, `locsim static`): scans_per_point scans at
// every point of a grid with the given pitch over `area` (default: the bounding box of the
// access points), taken one Wi-Fi period apart, with the run's spatial shadowing field.
struct SurveySpec {
  double pitch_m = 2.0;
  int scans_per_point = 4;
  std::optional<std::array<double, 4>> area;  // xmin, ymin, xmax, ymax
};

struct InitialPose {
  Vec3 pose = Vec3::Zero();
  Mat3 cov = Mat3::Identity();
};

struct ScoringSpec {
  bool heading = true;       // false: truth heading unreliable; NEES over (x, y) only
  int64_t truth_period_ns = 0;  // 0: a truth line at every motion sample
};

struct Scenario {
  std::string name;
  std::string description;
  std::string source_path;  // file it was loaded from ("" if parsed from memory)
  std::string device_id = "agv-1";
  SiteMapSpec map;
  DeviceConfig device;
  std::optional<InitialPose> initial_pose;  // applied with SetPose before the first event
  std::vector<std::string> filters;         // default filter list for `locsim run`

  bool use_labyrinth = false;
  TrajectorySpec trajectory;
  LabyrinthSpec labyrinth;

  OdometrySimSpec odometry;
  RfidSimSpec rfid;
  ImuSimSpec imu;
  WifiSimSpec wifi;
  PoseFixSimSpec pose_fix;  // "sensors.pose_fix"
  ScoringSpec scoring;
  SurveySpec survey;
};

// Parses a scenario tree. `base_dir` resolves relative data paths. Errors name the JSON
// path: "trajectory.speed: expected a number, got string".
StatusOr<Scenario> ParseScenario(const nlohmann::json& root, const std::string& base_dir);

// Loads a .json, .yaml or .yml file. Parse errors give "file:line:column: ...", schema
// errors "file: json.path: ...".
StatusOr<Scenario> LoadScenarioFile(const std::string& path);

// A radio map as the document of a scenario's map.radio_map (and of a locctl apply file's
// map.radio_map: the same keys): {"pitch", "nodes": [{"x", "y", "readings": [{"ap_id",
// "mean_dbm", "variance_db2", "count"}]}]}.
nlohmann::ordered_json RadioMapToJson(const RadioMapSpec& spec);

}  // namespace locd::sim
