// EkfWifiBias (kind "ekf_wifi_bias"): paper 2's constrained Wi-Fi RSSI + IMU EKF with the
// spatially correlated shadowing of each access point as a bias state, and a χ² innovation
// gate. An improvement over the faithful EkfWifi (issue 9 §3), not in paper 2; the
// equations and why a bias state rather than an inflated R are in docs/accuracy.md
// ("Wi-Fi that survives real radio").
//
// Why: real shadowing is a spatial field (Gudmundson 1991): a device that stands still sees
// the same error in every scan. EkfWifi treats scans as independent (R_i white), so its
// covariance shrinks like 1/k with k scans while the error stays: after a minute it is
// confidently wrong.
//
//   state x = [r_x, r_y, V_x, V_y, θ, b_1 .. b_S]   (S = kSlots bias slots)
//   b_j: the shadowing of the AP that slot j holds, at the device's position (dB)
//   measurement   RSSI_i = h_i(r) + b_j(i) + v_i,   v_i ~ N(0, (1 - f) R_i)           (B1)
//                 h_i = eq. 4; f = FilterConfig::wifi_bias_fraction: the share of the AP's
//                 R_i (calibrated total residual variance) that is correlated shadowing
//   bias prior    b_j ~ N(0, σ_j²),  σ_j² = f R_i   when the slot is (re)assigned      (B2)
//   bias motion   b_j,k = ρ_k b_j,k-1 + w_j,  w_j ~ N(0, σ_j² (1 - ρ_k²)),
//                 ρ_k = exp(-|Δr_k| / L - Ts / τ)                                        (B3)
//                 a first-order Gauss-Markov process along the path: exactly the
//                 exponential spatial covariance σ² exp(-d/L) of eq. S1 for a device moving
//                 in a straight line, times an exponential temporal decorrelation;
//                 |Δr_k| = Ts |V̂| (the estimated displacement; ρ is treated as known, no
//                 Jacobian term for V)
//   prediction    eqs. 7-8 of paper 2 on the first 5 states (ImuModel, with df/dx as in
//                 EkfWifi), (B3) on the bias slots
//   correction    eqs. 9-11 (Joseph form) with H_i = [dh_i/dr, 0, 0, 0, e_j(i)]
//   gate          a reading with ν_i² / S_ii > gate (χ² with 1 dof; S_ii = H_i Σ H_i^T +
//                 (1 - f) R_i at x^-) is dropped and counted (gated_readings()), if such
//                 readings are a strict minority of the scan (below); default
//                 kDefaultWifiBiasGate = χ²₁(0.999) = 10.83, FilterConfig::wifi_gate_chi2
//   constraint    eqs. 14-18 (the speed constraint of paper 2 as a scalar Kalman update on the
//                 full state, so that the bias cross covariances follow), at most once per
//                 axis per time step, on the schedule of EkfWifi's kEveryStep, test (15) on the
//                 position block.
//
// Slots: at most kSlots APs carry a bias at a time. An AP heard while every slot is taken
// replaces the one heard longest ago; the evicted AP's bias is forgotten (back to its prior
// (B2) when heard again), which loses information but never claims any that is not there.
//
// Initialization: from scans by an internal EkfWifi (paper 2's fix, Levenberg-Marquardt on
// eq. 4 with the map's total R_i, so the fix covariance already counts the shadowing of one
// scan), then the bias slots start empty; or SetPose. Heading after a fix from scans: θ = 0
// with Σ0's variance, as EkfWifi (no heading-hypothesis bank: see EkfWifiMh).
//
// Gate, majority rule: the gate drops a strict minority of a batch's readings only; when at
// least half of them fail it, all are used (a filter that is far off would otherwise gate
// every reading and stay lost; with 1 or 2 readings nothing is gated).
// Health: finite state and CheckCovariance(Σ) after every update; on failure the previous
// state is kept, INTERNAL, status diverged with the reason, re-initialization from scans.
// Bad input: as EkfWifi (INVALID_ARGUMENT naming the field, state unchanged).
//
// Thread safety: not thread-safe (one device, one worker thread). The SiteMap is shared
// read-only.
#pragma once

#include <Eigen/Core>
#include <array>
#include <memory>
#include <string>
#include <string_view>

#include "core/common/status.h"
#include "core/filters/device_config.h"
#include "core/filters/ekf_wifi.h"
#include "core/filters/estimator.h"
#include "core/map/site_map.h"
#include "core/models/wifi_shadowing_model.h"

namespace locd {

class EkfWifiBias : public Estimator {
 public:
  static constexpr int kSlots = 16;  // bias states; also the readings per batched correction
  static constexpr int kN = 5 + kSlots;
  using State = Eigen::Matrix<double, kN, 1>;
  using StateCov = Eigen::Matrix<double, kN, kN>;

  struct Options {
    bool speed_constraint = true;
    double gate_chi2 = kDefaultWifiBiasGate;  // 0: off
    double bias_fraction = 0.8;               // f of (B1), [0, 1)
    double corr_m = 5.0;                      // L of (B3), > 0
    double tau_s = std::numeric_limits<double>::infinity();  // τ of (B3), > 0
    // Fingerprint model instead of eq. 4 (null: path loss). Then h_i, dh_i/dr are (R1)-(R2),
    // the white variance is (R3), σ_j² of (B2) is (R4) and L is the map's pitch.
    std::shared_ptr<const RadioMapModel> radio_map;
  };

  // The filter for `map` with the noise of cfg.imu and the options of cfg.filter
  // (speed_constraint, wifi_gate_chi2 (default kDefaultWifiBiasGate), wifi_bias_fraction,
  // wifi_bias_corr_m, wifi_bias_tau_s, wifi_use_radio_map (the map's radio map); checked by
  // ValidateWifiFilterConfig). Errors as EkfWifi::Create; FAILED_PRECONDITION for
  // wifi_use_radio_map without a radio map of the map's access points.
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map,
                                                     const DeviceConfig& cfg);

  Estimate estimate() const override;
  std::string_view kind() const override { return "ekf_wifi_bias"; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override;
  uint64_t gated_readings() const override { return gated_; }

  // Full state and covariance with the pending constraint of the current step applied.
  State state() const;
  StateCov covariance() const;
  TrackStatus status() const { return status_; }
  const Options& options() const { return opts_; }
  // Slot holding access point `ap`, or -1.
  int SlotOf(ApIndex ap) const;

  // ρ of (B3) for a displacement d (m) over dt (s).
  static double Correlation(double d, double dt, double corr_m, double tau_s);

 protected:
  Status Predict(double t, double dt, const ImuIncrement& u) override;
  Status Correct(double t, const WifiScan& z) override;
  Status Correct(double t, const PoseFix& z) override;
  Status DoSetPose(double t, const Vec3& pose, const Mat3& cov) override;
  void DoReset() override;
  void DoSaveState(ByteWriter& w) const override;
  Status DoLoadState(ByteReader& r) override;
  Status AdoptState(Estimator& loaded) override;

 private:
  static constexpr uint32_t kNoAp = 0xffffffffu;
  struct Slot {
    uint32_t ap = kNoAp;
    double last_t = -std::numeric_limits<double>::infinity();  // last time it was updated
  };

  EkfWifiBias(std::shared_ptr<const SiteMap> map, const ImuNoiseConfig& noise, const Options& opts,
              std::unique_ptr<EkfWifi> init);
  EkfWifiBias(const EkfWifiBias& o);
  EkfWifiBias& operator=(EkfWifiBias&&) = default;

  // σ_j² of (B2) and the white variance (1 - f) R_i of (B1) for access point `ap` (with a
  // radio map: (R4) and (R3)); the measurement model h_i and dh_i/dr (eq. 4 or R1-R2).
  WifiShadowingModel Model() const;
  double BiasVar(ApIndex ap) const;
  double WhiteVar(ApIndex ap) const;
  double Predicted(ApIndex ap, const Vec2& p) const;
  Vec2 Jacobian(ApIndex ap, const Vec2& p) const;
  // Puts slot j into its empty state (b = 0, unit variance, no correlation, no AP).
  static void ClearSlot(int j, State* x, StateCov* Sigma);
  // Correction (B1) with readings[0..m) (m <= kSlots, distinct APs) into x, Σ, slots.
  Status CorrectBatch(double t, const WifiReading* readings, int m, State* x, StateCov* Sigma,
                      std::array<Slot, kSlots>* slots, uint64_t* gated) const;
  int ApplyConstraints(State* x, StateCov* Sigma) const;
  void Finalized(State* x, StateCov* Sigma) const;
  Status CheckHealth(const State& x, const StateCov& Sigma, std::string_view what);
  Status Diverge(std::string_view what, const Status& st);  // the previous state kept; INTERNAL
  void StartTracking(double t, const EkfWifi::State& x5, const EkfWifi::StateCov& S5, std::string reason);

  // Constant after construction.
  std::shared_ptr<const SiteMap> map_;
  Eigen::Vector3d P_diag_;
  EkfWifi::State Q_diag_;
  EkfWifi::State sigma0_diag_;
  double nominal_dt_;
  Options opts_;

  // Filter state.
  std::unique_ptr<EkfWifi> init_;  // initialization from scans (while not tracking)
  TrackStatus status_ = TrackStatus::kInitializing;
  std::string reason_;
  State x_ = State::Zero();
  StateCov Sigma_ = StateCov::Identity();
  std::array<Slot, kSlots> slots_{};
  bool constraint_pending_ = false;
  double t_motion_ = -std::numeric_limits<double>::infinity();
  double t_update_ = -std::numeric_limits<double>::infinity();
  uint64_t gated_ = 0;
};

}  // namespace locd
