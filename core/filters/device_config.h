// Per-device configuration: sensors, noise and filter choice (DESIGN.md, "Device").
// Units are SI: metres, radians, seconds, dBm.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <string>

#include "core/common/geometry.h"
#include "core/common/status.h"

namespace locd {

class RadioMapModel;  // core/models/radio_map_model.h

enum class DetectionShape { kCircle, kRectangle };

// HF RFID reader (paper 1, sections II and IV-A).
struct RfidReaderConfig {
  Pose2 antenna;  // (x_A, y_A, phi): antenna frame in the vehicle frame
  DetectionShape shape = DetectionShape::kCircle;
  double radius = 0.1;  // circle: detection radius r, m (reader 2: 0.1, reader 1: 0.045)
  double width = 0.2;   // rectangle: extent along the antenna x axis, m
  double height = 0.2;  // rectangle: extent along the antenna y axis, m
  // Covariance of the measurement noise v (paper 1, eq. 5): tag placement and the position
  // error from communication delays, in the antenna frame, m^2.
  Mat2 R = Mat2::Identity() * (0.01 * 0.01);
};

// Odometry noise (paper 1, eq. 18): sigma = alpha * |u| with u = (dx, dy, dtheta, dphi_e),
// taken per axis in absolute value (the seeds' erratum). Rows: sigma_x, sigma_y, sigma_theta.
struct OdometryNoiseConfig {
  Eigen::Matrix<double, 3, 4> alpha = (Eigen::Matrix<double, 3, 4>() <<
      0.02, 0.005, 0.005, 0.0,
      0.005, 0.02, 0.005, 0.0,
      0.003, 0.003, 0.02, 0.0).finished();
};

// IMU and model noise (paper 2, eqs. 3, 8, 22, 24, 25).
struct ImuNoiseConfig {
  Eigen::Vector3d P_diag{9.424e-8, 9.424e-8, 0.247e-8};  // covariance of s_k (eq. 22)
  Eigen::Matrix<double, 5, 1> Q_diag =
      (Eigen::Matrix<double, 5, 1>() << 0.01e-6, 0.01e-6, 25e-6, 25e-6, 0.04e-6).finished();  // eq. 24
  // Initial covariance Sigma_0 (eq. 25) used with a given initial pose.
  Eigen::Matrix<double, 5, 1> sigma0_diag =
      (Eigen::Matrix<double, 5, 1>() << 9.0, 9.0, 0.01, 0.01, 25.0).finished();
  double nominal_dt = 0.1;  // Ts, used for the first IMU sample
};

inline constexpr int kMaxMissReads = 50;

struct FilterConfig {
  // "odometry", "cekf", "qekf", "pf", "ekf_wifi" (and improved variants under their own names).
  std::string kind = "cekf";
  int particles = 1000;          // pf
  bool speed_constraint = true;  // ekf_wifi: storage-area speed constraint on/off
  // cekf, cekf_ht: consecutive read cycles without a tag before it counts as no longer
  // detected (case 3 / the chord exit); in [1, kMaxMissReads]. 1 is the paper's.
  int miss_reads = 1;
  uint64_t seed = 1;             // pf: per-device RNG seed (replays are reproducible)
  // Wi-Fi kinds: per-reading χ² innovation gate, a reading is dropped (and counted, see
  // Estimator::gated_readings) when ν²/S_ii > wifi_gate_chi2; 0 = off (paper 2 has none).
  // 10.83 = χ²₁(0.999). ekf_wifi_bias's default is kDefaultWifiBiasGate.
  std::optional<double> wifi_gate_chi2;
  // ekf_wifi_bias (core/filters/ekf_wifi_bias.h): the shadowing model of the filter.
  //   wifi_bias_fraction  share of each AP's R_i (r_db2) that is spatially correlated
  //                       shadowing (a bias state), in [0, 1); the rest is white
  //   wifi_bias_corr_m    correlation length L of that shadowing, m (> 0)
  //   wifi_bias_tau_s     its temporal time constant τ, s (> 0; +inf: static radio)
  double wifi_bias_fraction = 0.8;
  double wifi_bias_corr_m = 5.0;
  double wifi_bias_tau_s = std::numeric_limits<double>::infinity();
  // ekf_wifi_bias, pf_wifi: use the fingerprint measurement model of the site map's radio map
  // (SiteMap::radio_map; spec "pf_wifi:radio_map") instead of the path-loss model of eq. 4.
  // Building the filter over a map without a radio map is FAILED_PRECONDITION.
  bool wifi_use_radio_map = false;
};

inline constexpr double kDefaultWifiBiasGate = 10.83;  // χ²₁(0.999)

// Magnitude limits of a DeviceConfig. They bound what one event can cost (a reader of 1e5 m
// radius, or a prior of 1e12, makes every tag of the map a candidate) and what one device holds.
inline constexpr double kMaxReaderSize = 10;      // m: radius, width, height
inline constexpr double kMaxAntennaOffset = 100;  // m from the vehicle origin
inline constexpr double kMaxVariance = 1e6;       // any variance or noise factor of the config

// The one validator of the filter part of a DeviceConfig's Wi-Fi options: INVALID_ARGUMENT
// naming the field ("filter.wifi_gate_chi2: must be finite and >= 0, got -1").
Status ValidateWifiFilterConfig(const FilterConfig& f);

struct DeviceConfig {
  RfidReaderConfig reader;
  OdometryNoiseConfig odometry;
  ImuNoiseConfig imu;
  FilterConfig filter;
};

// The one validator of a DeviceConfig: every filter's Create, the daemon's catalog (before a
// device is created or changed) and the offline tools apply the same rules. INVALID_ARGUMENT
// naming the field with the API's names ("rfid_reader.radius: must be finite and > 0",
// "imu_noise.q_diag[4]: ..."). Rules: finite everywhere; reader size in (0, kMaxReaderSize],
// antenna offset <= kMaxAntennaOffset; measurement covariance symmetric positive definite;
// odometry alpha >= 0; IMU and model noise (p_diag, q_diag) >= 0, the prior sigma0_diag > 0; every variance
// <= kMaxVariance; nominal_dt in (0, 10] s; particles in [1, kMaxParticles]; miss_reads in
// [1, kMaxMissReads]; the Wi-Fi options (ValidateWifiFilterConfig). A server may add tighter
// policy on top (the per-device particle cap, tenant quotas) but never looser rules.
Status ValidateDeviceConfig(const DeviceConfig& cfg);

}  // namespace locd
