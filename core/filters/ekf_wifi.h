// EkfWifi: the Wi-Fi RSSI + IMU extended Kalman filter of paper 2 (Sircoulomb & Chafouk,
// Sensors 2022), with the storage-area speed constraint of its section 3.
//
//   state x = [r_x, r_y, V_x, V_y, theta] (site frame; m, m/s, rad), covariance Σ (5x5)
//   prediction  (7)-(8)   on every IMU increment, model in core/models/imu_model.h
//   correction  (9)-(11)  on every Wi-Fi scan, Joseph form, gamma_k = the APs heard,
//                         R_i = AccessPoint::r_db2, H from core/models/rssi_model.h (the
//                         derivative of eq. 4; eq. 13 as printed is wrong, see the seeds'
//                         errata)
//   constraint  (14)-(21) inside a storage area whose 3σ box test (15) holds: the soft
//                         constraint D x = ζ, ζ ~ N(0, σ²), D selecting V_x (eq. 14) or V_y
//                         (eq. 26), applied in the scalar fast form (19)-(21).
//
// Decisions (see also the .cc):
// * Jacobian of (8): Fx = df/dx (ImuModel::Fx), which has the heading column of G(x)u.
//   Paper 2 prints F. With F alone Σ never correlates θ with anything, so neither RSSI nor
//   the constraint could ever correct the heading (paper 2, section 5, says the constraint
//   improves the heading, which needs that correlation).
// * Time step: Ts = t_k - t_{k-1} of the IMU timestamps (cfg.imu.nominal_dt for the first
//   sample). P and Q are specified for the nominal Ts (paper 2 eq. 22: P = noise density² ·
//   Ts) and are scaled by Ts / nominal_dt; at the nominal rate this is the paper exactly.
// * When the constraint runs (ConstraintSchedule): paper 2's loop runs, at every time step
//   k, prediction, correction with gamma_k (the identity when nothing was heard:
//   "if no RSSI is detected then gamma_k is null and x^+ = x^-"), then the constraint on
//   x^+_k. The faithful schedule kEveryStep therefore applies the constraint once per time
//   step k, i.e. once per IMU sample, after all the scans that arrived before the next IMU
//   sample. It is applied lazily: the stored state is x^+_k, the constraint is applied at
//   the start of the next prediction, and estimate() returns the constrained x_k (computed
//   on the fly). kAfterScan (constraint only after a correction that heard >= 1 AP) is
//   kept for comparison. Overlapping areas: at most one constraint per axis per step
//   (areas tested in map order).
// * Innovation gate: none by default (paper 2 has none). Options::gate_chi2 > 0
//   (FilterConfig::wifi_gate_chi2, spec "ekf_wifi:gate=X") drops a reading whose normalized
//   innovation squared ν²/S_ii exceeds it (a χ² test with 1 degree of freedom per reading,
//   S_ii = H_i Σ H_i^T + R_i at x^-) and counts it (gated_readings()).
// * Options::second_order (off by default; not paper 2) adds the second-order terms of h to
//   the correction: the predicted RSSI gets ½ tr(∇²h Σp) and R_i gets ½ tr((∇²h Σp)²). It
//   matters where the position prior is wide compared to the distance to an AP, where the
//   EKF is overconfident. (An iterated EKF was also tried and made paper2_warehouse worse.)
// * Initialization:
//   - SetPose(t, (x, y, θ), 3x3 cov): position/heading and their covariance as given;
//     velocity 0 with Σ0's velocity variance, no cross covariance pose-velocity.
//   - From scans (while initializing or diverged): readings are kept for
//     Options::init_window (seconds); once >= Options::init_min_aps distinct APs were
//     heard within the window, a Levenberg-Marquardt weighted least-squares fix on eq. 4
//     (weights 1/R_i, started from the best of an RSSI-weighted centroid and a linear
//     trilateration) gives the position, with covariance (J^T R^-1 J)^-1 (via LDLT). The
//     heading is unknown: θ = 0 with Σ0's heading variance (25 rad² in eq. 25); velocity 0
//     with Options::init_velocity_var (default (1 m/s)²: a device found by its scans may be
//     walking; Σ0's 0.1 m/s assumes a start from rest). A fix that is ill-conditioned
//     (collinear APs), does not converge, or has a position std above kMaxInitStd is
//     refused and the filter keeps waiting. The readings used for the fix are not applied
//     again as a correction.
//   - IMU increments are ignored (OK) until the filter is tracking.
// * Health check after every update: finite state and CheckCovariance(Σ). On failure the
//   previous state is kept, INTERNAL is returned and the status becomes diverged with the
//   reason; a diverged filter ignores IMU increments and re-initializes from scans (or
//   SetPose).
// * Snapshots (SaveState / LoadState): status, reason, x^+ and Σ of the current step, the
//   pending-constraint flag, the motion/update times, the log-likelihood and the readings
//   buffered for the initial fix; the options and noise come from the configuration.
// * Bad input (non-finite increment or RSSI, AP index outside the map, duplicate AP in a
//   scan): INVALID_ARGUMENT naming the field, state unchanged. Zero or negative time steps
//   are rejected by Estimator::Apply.
//
// Thread safety: not thread-safe (one device, one worker thread). The SiteMap is shared
// read-only.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/status.h"
#include "core/filters/device_config.h"
#include "core/filters/estimator.h"
#include "core/map/site_map.h"
#include "core/models/imu_model.h"
#include "core/models/rssi_fix.h"

namespace locd {

class EkfWifi : public Estimator {
 public:
  using State = ImuModel::State;     // x, 5x1
  using StateCov = ImuModel::StateCov;  // Σ, 5x5

  enum class ConstraintSchedule {
    kEveryStep,  // once per time step k (IMU sample), after its corrections: paper 2
    kAfterScan,  // only after a correction that heard at least one AP
  };

  struct Options {
    bool speed_constraint = true;
    ConstraintSchedule schedule = ConstraintSchedule::kEveryStep;
    double gate_chi2 = 0;          // > 0: per-reading innovation gate; 0: off (paper 2)
    bool second_order = false;      // second-order terms of h in the correction (not paper 2)
    double init_window = 10.0;       // s, readings kept for the initial fix
    int init_min_aps = 3;            // distinct APs needed for the initial fix
    double init_velocity_var = 1.0;  // m²/s² after a fix from scans; <= 0: Σ0's
    std::string kind = "ekf_wifi";  // reported by kind()
  };

  // Readings used per batched correction; a larger scan is applied in consecutive batches
  // (exact for a linear h with diagonal R; an EKF relinearizes between batches).
  static constexpr int kMaxBatch = 16;
  // A fix from scans whose position std exceeds this (m) is refused.
  static constexpr double kMaxInitStd = kRssiFixMaxStd;

  // Creates the filter for `map` with the noise of cfg.imu and the options implied by
  // cfg.filter (speed_constraint, wifi_gate_chi2 (default 0: off, as paper 2); kind
  // "ekf_wifi"); cfg.filter is checked by ValidateWifiFilterConfig. FAILED_PRECONDITION "site map has no
  // Wi-Fi access points" for a map without APs; INVALID_ARGUMENT for a null map or a
  // non-positive / non-finite entry of P, Q, Σ0 or nominal_dt.
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map,
                                                     const DeviceConfig& cfg);
  // As above with explicit options (cfg.filter is ignored).
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map,
                                                     const DeviceConfig& cfg, const Options& opts);

  Estimate estimate() const override;
  std::string_view kind() const override { return opts_.kind; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override;

  // Full state and covariance, for tests and snapshots. Like estimate(), includes the
  // pending constraint update of the current step.
  State state() const;
  StateCov covariance() const;
  TrackStatus status() const { return status_; }
  // Readings dropped by Options::gate_chi2 since creation or Reset. Not part of the snapshot
  // (the ekf_wifi record stays as it was); a restored filter counts from 0.
  uint64_t gated_readings() const override { return gated_; }
  const Options& options() const { return opts_; }

  // Sum of the log-likelihoods of the updates applied since the last (re)initialization:
  // log N(ν; 0, H Σ H^T + R) per correction and log N(0; D x, D Σ D^T + σ²) per constraint
  // update (the constraint as the pseudo-measurement of eq. 14). Used to weight heading
  // hypotheses (EkfWifiMh). The pending constraint of the current step is not included yet.
  double log_likelihood() const { return loglik_; }

  // Replaces the state and covariance of a tracking filter (e.g. one hypothesis of a split);
  // the time bookkeeping is kept and the current step's constraint is dropped.
  // FAILED_PRECONDITION unless tracking; INVALID_ARGUMENT for a non-finite x or a Σ that
  // fails CheckCovariance.
  Status SetState(const State& x, const StateCov& Sigma);

  // ---- Speed constraint (paper 2, section 3). Exposed for tests and benchmarks. ----

  // Returns true iff the 3σ box of the position estimate lies inside `area` (eq. 15).
  static bool InsideWith3Sigma(const StorageArea& area, const State& x, const StateCov& Sigma);

  // Constraint update, scalar fast form (eqs. 19-21; 25 additions, 36 multiplications):
  // D selects V_x (eq. 14) or V_y (eq. 26), sigma2 = σ² > 0.
  static void ConstrainScalar(ConstrainedVelocity axis, double sigma2, State* x, StateCov* Sigma);
  // The same update in matrix form, eqs. 16-18 literally.
  static void ConstrainMatrix(ConstrainedVelocity axis, double sigma2, State* x, StateCov* Sigma);

  // Applies the constraint of every area whose test (15) holds, at most once per axis.
  // Returns the number of constraint updates applied; adds their log-likelihoods to
  // *loglik if given.
  int ApplyConstraints(State* x, StateCov* Sigma, double* loglik = nullptr) const;

  // Weighted least-squares fix on eq. 4 from readings (site-map AP indices), by
  // Levenberg-Marquardt from two starting points (weighted AP centroid, linear
  // trilateration). Exposed for tests.
  // The model lives in core/models/rssi_fix.h (SolveRssiFix); this is it on the filter's map.
  static constexpr int kFixMaxIterations = kRssiFixMaxIterations;
  using Fix = RssiFix;
  StatusOr<Fix> SolveFix(const std::vector<WifiReading>& readings) const;

  // Pose (x, y, θ) = state indices (0, 1, 4), its covariance, and the velocity (2, 3) of a
  // Wi-Fi state x (EkfWifi's, or one that starts with the same 5 states) into *e; t, status
  // and reason are the caller's.
  template <typename X, typename S>
  static void ToEstimate(const X& x, const S& Sigma, Estimate* e) {
    e->pose = Vec3(x(0), x(1), WrapAngle(x(4)));
    constexpr int idx[3] = {0, 1, 4};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) e->cov(i, j) = Sigma(idx[i], idx[j]);
    e->has_velocity = true;
    e->velocity = Vec2(x(2), x(3));
    e->velocity_cov = Sigma.template block<2, 2>(2, 2);
  }

  // OK iff every reading of `z` names an access point of `map`, has a finite RSSI and no AP
  // appears twice; else INVALID_ARGUMENT naming the reading ("wifi.readings[2].rssi_dbm: ...").
  static Status ValidateScan(const SiteMap& map, const WifiScan& z);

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
  EkfWifi(std::shared_ptr<const SiteMap> map, const ImuNoiseConfig& noise, const Options& opts);
  EkfWifi(const EkfWifi&) = default;
  EkfWifi& operator=(const EkfWifi&) = default;

  struct TimedReading {
    double t;
    WifiReading r;
  };

  // Correction (9)-(11) of x/Σ in place with the given readings (all heard APs).
  // Adds log N(ν; 0, S) to *loglik.
  // Adds the readings the gate dropped to *gated.
  Status CorrectInPlace(const WifiReading* readings, int m, State* x, StateCov* Sigma, double* loglik,
                        uint64_t* gated) const;
  Status TryInitializeFromScans(double t, const WifiScan& z);
  // Health check; on failure marks diverged and returns INTERNAL naming `what`.
  Status CheckHealth(const State& x, const StateCov& Sigma, std::string_view what);
  // Tracking from (x, Σ) at t (SetPose, a pose fix); the step's bookkeeping restarts.
  void StartTracking(double t, const State& x, const StateCov& Sigma, std::string reason);
  // Marks diverged because `what` failed with `st` (kept: the previous state); INTERNAL.
  Status Diverge(std::string_view what, const Status& st);
  // x, Σ with the pending constraint of the current step applied (if any).
  void Finalized(State* x, StateCov* Sigma) const;

  // Constant after construction.
  std::shared_ptr<const SiteMap> map_;
  Eigen::Vector3d P_diag_;   // IMU noise covariance P (eq. 22), at nominal_dt
  State Q_diag_;             // model noise covariance Q (eq. 24), at nominal_dt
  State sigma0_diag_;        // Σ0 (eq. 25)
  double nominal_dt_;
  Options opts_;

  // Filter state.
  TrackStatus status_ = TrackStatus::kInitializing;
  std::string reason_;
  State x_ = State::Zero();          // x^+ of the current step (before its constraint)
  StateCov Sigma_ = StateCov::Zero();
  bool constraint_pending_ = false;  // the current step's constraint is still to apply
  double t_motion_;                  // time the state's position refers to (last prediction
                                     // or initialization); -inf before
  double t_update_;                  // time of the last state change
  std::vector<TimedReading> init_buf_;  // readings for the initial fix
  double loglik_ = 0;                   // see log_likelihood()
  uint64_t gated_ = 0;                  // see gated_readings()
};

}  // namespace locd
