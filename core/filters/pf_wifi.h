// PfWifi (kind "pf_wifi"): a Rao-Blackwellized particle filter for a Wi-Fi RSSI + IMU handheld
// with spatially correlated shadowing (issue 9 §3). Not in paper 2: it keeps paper 2's motion
// model (eqs. 1-3) as its walking mode, beside a standing mode ((M1)-(M3)), its soft speed
// constraint (eqs. 14-18 as a likelihood), and the shadowing model of ekf_wifi_bias ((B1)-(B3),
// core/models/wifi_shadowing_model.h), but it represents the position by particles, so that a
// measurement model that is not smooth — the fingerprint radio map (R1), rough at the scale of
// its pitch — is used as it is instead of linearized, and the posterior may be multimodal (a
// scan that fits two places). Equations and figures: docs/accuracy.md "pf_wifi".
//
// Particle k: x_k = [r_x, r_y, V_x, V_y, θ] (ImuModel), a motion mode m_k ∈ {walking,
// standing}, log weight, and per bias slot j the Gaussian posterior N(b_kj, P_kj) of the
// shadowing of the slot's AP given that particle's path (the bias is linear-Gaussian given the
// path, so it is marginalized exactly, Rao-Blackwell):
//
//   modes       a switching (jump-Markov) motion model, the mode sampled per particle and step:
//               accelerations begin with probability β = 1 - exp(-λ_a Ts) per step (λ_a =
//               kAccelRate = 1/30 s: a person stands tens of seconds at a shelf, a walker
//               changes speed as rarely); an accelerating step is a walking one. Otherwise a
//               standing particle stays standing and a walker stops with probability
//               (1 - exp(-λ_s Ts)) exp(-|V_k|² / (2 v_s²)) (λ_s = kStopRate = 1/s, v_s =
//               kStopSpeed = 0.1 m/s: a walker slowed below a tenth of the walking pace is at
//               rest within about a second; a walker at speed cannot stop without the
//               deceleration the accelerometer would see)                                (M1)
//   IMU evidence the step accelerates with probability
//               α = β N(u_v; 0, P + σ_u² Ts²) / (β N(u_v; 0, P + σ_u² Ts²) + (1 - β) N(u_v; 0, P)),
//               u_v = (dV_x, dV_y) the velocity increment, P its noise (diag P of the IMU),
//               σ_u = kWalkAccel = 0.5 m/s² (a person's or the robot's acceleration); at rest
//               or coasting the increment is the accelerometer's noise only. α is the same for
//               every particle (u is in the device frame) and the increment's likelihood is the
//               same mixture under both modes, so the modes change no weight: they change the
//               dynamics. The simulated IMU (core/sim/imu_simulator.cc) is the true velocity
//               increment + white noise: it tells accelerating from not accelerating, not
//               standing from walking at constant speed (no step signature; a real handheld's
//               accelerometer has one, not used here)                                      (M2)
//   motion      standing: V_k = 0, r_k unchanged, θ_k += dθ + s_θ + w_θ (turning in place);
//               walking: ũ = u + s, s ~ N(0, diag P);  x_k ← f(x_k, ũ, dt) + w,
//               w ~ N(0, diag Q) (eqs. 1-3 sampled, as the EKF's eq. 8 linearizes them; a
//               walker that was standing sets off from V = 0)                           (P1 = M3)
//   bias motion ρ_k = exp(-|Δr_k| / L - dt / τ) with the particle's own displacement (0 while
//               standing);
//               b_kj ← ρ_k b_kj,  P_kj ← ρ_k² P_kj + σ_j² (1 - ρ_k²)                      (P2 = B3)
//   constraint  inside a storage area, log w_k += -V_c² / (2 σ_a²), V_c the constrained
//               velocity component (paper 2 eq. 14's pseudo-measurement as a likelihood),
//               once per IMU step                                                          (P3)
//   reading i   of AP a in slot j: ν = z - h_a(r_k) - b_kj, S = P_kj + σ_w,a²;
//               ℓ = (1 - ε) N(ν; 0, S) + ε / Δ   (a multipath spike or a moved AP is the
//               uniform part: ε = kOutlierProbability, Δ = kOutlierSpanDb)               (P4)
//               γ = (1 - ε) N / ℓ (the reading's inlier probability); the bias posterior is
//               the moment-matched mixture: K = P_kj / S, b ← b + γ K ν,
//               P ← P - γ K P_kj + γ (1 - γ) (K ν)²                                         (P5)
//               log w_k += log ℓ
//   resampling  systematic, when the effective sample size 1 / Σ w̄² < kResampleEss N; a copy
//               keeps its parent's bias posterior and mode. Then the headings only are jittered,
//               θ += h σ_θ n, n ~ N(0, 1), h = (4 / (3 N))^(1/5) (the Gaussian kernel width of
//               a regularized PF in 1 dimension, Musso et al. 2001), σ_θ the weighted heading
//               spread: the gyro noise is too small to restore the headings' diversity after
//               copies, and a collapsed heading set lies (3-DOF NEES). Positions and velocities
//               are not jittered: N(b_kj, P_kj) is the bias given particle k's path, and a
//               particle moved by a kernel is penalized by every later scan for a move its
//               bias did not make, which pulls the cloud together (measured in
//               docs/accuracy.md "pf_wifi": kernels on the position, velocity or both make the
//               static room over-confident)                                              (P6)
//   estimate    weighted mean and covariance of (r_x, r_y, θ) (θ: circular mean, deviations
//               wrapped), of (V_x, V_y)
//
// Initialization (no pose given), as EkfWifi's: readings are kept for kInitWindowS seconds (the
// latest per AP); once >= kMinInitReadings distinct APs were heard in the window, from them: the
// likelihood (P4) with b = 0, S = σ_w² + σ_b² on a lattice over the site (the radio map's grid,
// or the access points' and storage areas' bounding box + 2 m; pitch 0.5 m, coarser for a large
// site so that the lattice has <= kMaxLatticePoints), N lattice points drawn by systematic
// resampling of it, each moved uniformly within its lattice cell and weighted by its
// likelihood over the lattice point's (the proposal); the mode standing or walking with
// probability 1/2 each; a walker's V ~ N(0, Σ0_V) (the configured prior:
// EkfWifi's 1 m/s after a fix from scans made the static room's particles wander, 63-65% in the
// ellipse), θ ~ N(0, Σ0_θ) (the scans say nothing on the heading). The readings then update
// the biases (P5).
// SetPose: r, θ ~ N(pose, cov), the modes as above (V ~ N(0, Σ0_V) for a walker), biases at
// their prior.
//
// Pose fix: weights by the fix's likelihood (core/models/pose_fix_model.h); when that leaves
// fewer than kMinFixEss effective particles (a fix far more precise than the cloud: the
// particles cannot represent the product), the cloud's Gaussian moments are fused with the fix
// by the Kalman update and the particles drawn from the result, their biases back at the
// prior (they were conditioned on the old paths).
// Health: after every update the weighted moments (mean, pose and velocity covariance) must be
// finite with a positive semi-definite covariance; otherwise INTERNAL, status diverged with the
// reason, the last good estimate kept as the reported one, re-initialization from the next
// scan. Also a particle set whose weights all vanish, or that kLostScans scans in a row
// (of >= 3 readings) find far from where they fit — the likelihood-ratio test
// 2 (max_p log ℓ0(p) − log Σ w̄_k ℓ0(r_k)) > kElsewhereChi2, ℓ0 the likelihood (P4) with the
// biases at their prior, max over a lattice of >= 2 m pitch and the particles; the lattice is
// searched only when the bound of zero residuals does not already pass the test — is
// re-initialized from the next scans (the bias states cannot hide a wrong position from this
// test: it ignores what they learned); the status says
// why. The slot bookkeeping is ekf_wifi_bias's (16 slots, least recently heard replaced).
//
// Cost: O(N) per IMU step, O(N m) per scan of m readings; memory (5 + 1 + 2 kSlots) doubles
// and one byte (the mode) per particle, about 300 kB at N = 1000 (performance.md).
//
// Thread safety: not thread-safe (one device, one worker thread). The map is shared read-only.
#pragma once

#include <Eigen/Core>
#include <array>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/status.h"
#include "core/filters/device_config.h"
#include "core/filters/estimator.h"
#include "core/filters/pf_random.h"
#include "core/map/site_map.h"
#include "core/models/wifi_shadowing_model.h"

namespace locd {

class PfWifi : public Estimator {
 public:
  static constexpr int kSlots = 16;
  static constexpr double kOutlierProbability = 0.05;  // ε of (P4)
  static constexpr double kOutlierSpanDb = 100.0;      // Δ of (P4)
  static constexpr int kLostScans = 5;
  static constexpr double kElsewhereChi2 = 13.82;  // χ²₂(0.999): a 2-dof position test
  static constexpr int kMaxLatticePoints = 40000;
  static constexpr int kMinInitReadings = 3;
  static constexpr double kMinFixEss = 50;
  static constexpr double kResampleEss = 0.1;  // resample below N / 10 (P6)
  static constexpr double kInitWindowS = 10.0;
  // Motion modes (M1)-(M3) (header comment): the onset rate of accelerations (a standing device
  // setting off, a walker changing its speed), the walking acceleration the accelerometer sees,
  // the stop rate of a walker slower than kStopSpeed.
  static constexpr double kAccelRate = 1.0 / 30;  // λ_a, 1/s: stands ~30 s at a shelf
  static constexpr double kWalkAccel = 0.5;       // σ_u, m/s² per axis (device frame)
  static constexpr double kStopRate = 1.0;        // λ_s, 1/s: a walker at v_s is at rest within ~1 s
  static constexpr double kStopSpeed = 0.1;       // v_s, m/s: a tenth of the walking pace

  // cfg.filter: particles (N), seed, speed_constraint, wifi_bias_fraction, wifi_bias_corr_m,
  // wifi_bias_tau_s, wifi_use_radio_map (the map's radio map; spec "pf_wifi:N:radio_map").
  // INVALID_ARGUMENT as ValidateDeviceConfig; FAILED_PRECONDITION for a map without access
  // points or wifi_use_radio_map without a radio map of the map's access points.
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg);

  Estimate estimate() const override;
  std::string_view kind() const override { return "pf_wifi"; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override;
  // Readings whose inlier probability γ (P5), averaged over the particles, was below 1/2.
  uint64_t gated_readings() const override { return outliers_; }
  // The posterior probability of the standing mode (M1): the weight of the standing particles;
  // 0 while not tracking.
  double standing_probability() const;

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
  static constexpr uint8_t kWalking = 0, kStanding = 1;
  struct Slot {
    uint32_t ap = kNoAp;
    double last_t = -std::numeric_limits<double>::infinity();
  };
  using Particles = Eigen::Matrix<double, 5, Eigen::Dynamic>;  // columns: particles
  using Biases = Eigen::Matrix<double, kSlots, Eigen::Dynamic>;

  PfWifi(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg);

  WifiShadowingModel Model() const { return WifiShadowingModel{map_.get(), bias_fraction_, radio_map_.get()}; }
  // The slot of `ap`, assigning (and clearing to the prior (B2)) the least recently heard one.
  int SlotFor(uint32_t ap, double t);
  // Initialization from the readings of z (see the header comment); false if the particles
  // it drew carry no weight.
  bool InitFromScan(double t, const WifiScan& z);
  // Adds z to the initialization window; the window as a scan once it holds enough APs.
  std::optional<WifiScan> AddToWindow(double t, const WifiScan& z);
  // (P4)-(P5) for every reading of z on every particle.
  void UpdateReadings(double t, const WifiScan& z);
  // log ℓ0(p): (P4) over z's readings with the biases at their prior (S = σ_w² + σ_b²).
  double PriorLogLikelihood(const WifiScan& z, const Vec2& p) const;
  // The likelihood-ratio statistic of the health test (header comment).
  double ElsewhereRatio(const WifiScan& z) const;
  // Normalizes the weights; false if they all vanished. Resamples (P6) below kResampleEss N.
  bool NormalizeAndResample();
  void Lost(std::string why);
  // The moments of the particles into *e; INTERNAL if they are not finite or the pose
  // covariance is not positive definite.
  Status Moments(Estimate* e) const;
  // Moments() committed as the reported estimate, or (failure) diverged: INTERNAL naming what.
  Status Commit(std::string_view what);
  // Draws the particles from N(pose, cov) (velocity from Σ0), sample mean moved exactly onto
  // the pose; biases at their prior.
  Status DrawPose(double t, const Vec3& pose, const Mat3& cov, std::string reason);
  void Start(double t, std::string reason);

  // Constant after construction.
  std::shared_ptr<const SiteMap> map_;
  ImuNoiseConfig noise_;
  int n_ = 1000;
  uint64_t seed_ = 1;
  bool speed_constraint_ = true;
  double bias_fraction_ = 0.8, corr_m_ = 5.0, tau_s_ = std::numeric_limits<double>::infinity();
  std::shared_ptr<const RadioMapModel> radio_map_;
  std::array<double, 4> lattice_box_{};  // xmin, ymin, xmax, ymax
  double lattice_pitch_ = 0.5;

  // Filter state.
  PfRandom rng_;
  TrackStatus status_ = TrackStatus::kInitializing;
  std::string reason_;
  Particles x_;
  Eigen::VectorXd logw_;
  Biases b_, P_;
  std::vector<uint8_t> modes_;  // per particle: kWalking or kStanding (M1)
  std::array<Slot, kSlots> slots_{};
  int lost_scans_ = 0;
  double t_motion_ = -std::numeric_limits<double>::infinity();
  uint64_t outliers_ = 0;
  Estimate moments_;  // the reported estimate (status and reason from status_, reason_)
  std::vector<WifiReading> window_;       // while not tracking: the latest reading per AP ...
  std::vector<double> window_t_;          // ... and its time
};

}  // namespace locd
