#include "core/filters/ekf_wifi.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "core/common/byte_io.h"
#include "core/filters/filter_spec.h"
#include "core/filters/state_io.h"
#include "core/models/pose_fix_model.h"
#include "core/models/rssi_fix.h"
#include "core/models/rssi_model.h"
#include "core/models/speed_constraint.h"

namespace locd {
namespace {

constexpr double kNegInf = -std::numeric_limits<double>::infinity();
constexpr double kLog2Pi = 1.8378770664093453;  // log(2π)
// Bound on the readings kept for the initial fix (memory per device stays bounded).
constexpr size_t kMaxInitReadings = 64;

void Symmetrize(EkfWifi::StateCov* Sigma) { *Sigma = (0.5 * (*Sigma + Sigma->transpose())).eval(); }

// Bounded-size matrices for one batched correction: no heap allocation.
constexpr int kB = EkfWifi::kMaxBatch;
using HMat = Eigen::Matrix<double, Eigen::Dynamic, 5, Eigen::ColMajor, kB, 5>;
using MVec = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kB, 1>;
using SMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, kB, kB>;
using KMat = Eigen::Matrix<double, 5, Eigen::Dynamic, Eigen::ColMajor, 5, kB>;

}  // namespace

// ---------------------------------------------------------------------------------------
// Construction

StatusOr<std::unique_ptr<Estimator>> EkfWifi::Create(std::shared_ptr<const SiteMap> map,
                                                     const DeviceConfig& cfg) {
  Options o;
  o.speed_constraint = cfg.filter.speed_constraint;
  o.gate_chi2 = cfg.filter.wifi_gate_chi2.value_or(0.0);
  return Create(std::move(map), cfg, o);
}

StatusOr<std::unique_ptr<Estimator>> EkfWifi::Create(std::shared_ptr<const SiteMap> map,
                                                     const DeviceConfig& cfg, const Options& opts) {
  if (!map) return Status::InvalidArgument("ekf_wifi: site map is null");
  LOCD_RETURN_IF_ERROR(ValidateDeviceConfig(cfg));
  if (map->access_points().empty())
    return Status::FailedPrecondition("site map has no Wi-Fi access points");
  if (!std::isfinite(opts.init_window) || !(opts.init_window > 0))
    return Status::InvalidArgument("ekf_wifi options: init_window must be finite and > 0");
  if (opts.init_min_aps < 3)
    return Status::InvalidArgument("ekf_wifi options: init_min_aps must be >= 3");
  if (!std::isfinite(opts.gate_chi2) || opts.gate_chi2 < 0)
    return Status::InvalidArgument("ekf_wifi options: gate_chi2 must be finite and >= 0");
  if (!std::isfinite(opts.init_velocity_var))
    return Status::InvalidArgument("ekf_wifi options: init_velocity_var must be finite");
  return std::unique_ptr<Estimator>(new EkfWifi(std::move(map), cfg.imu, opts));
}

EkfWifi::EkfWifi(std::shared_ptr<const SiteMap> map, const ImuNoiseConfig& noise, const Options& opts)
    : map_(std::move(map)),
      P_diag_(noise.P_diag),
      Q_diag_(noise.Q_diag),
      sigma0_diag_(noise.sigma0_diag),
      nominal_dt_(noise.nominal_dt),
      opts_(opts) {
  DoReset();
}

std::unique_ptr<Estimator> EkfWifi::Clone() const { return std::unique_ptr<Estimator>(new EkfWifi(*this)); }

size_t EkfWifi::MemoryBytes() const {
  size_t b = sizeof(*this) + init_buf_.capacity() * sizeof(TimedReading);
  if (reason_.capacity() > 15) b += reason_.capacity() + 1;  // beyond the small-string buffer
  if (opts_.kind.capacity() > 15) b += opts_.kind.capacity() + 1;
  return b;
}

void EkfWifi::DoReset() {
  status_ = TrackStatus::kInitializing;
  reason_ = "waiting for Wi-Fi scans from " + std::to_string(opts_.init_min_aps) +
            " distinct access points";
  x_.setZero();
  Sigma_.setZero();
  constraint_pending_ = false;
  t_motion_ = kNegInf;
  t_update_ = kNegInf;
  init_buf_.clear();
  loglik_ = 0;
  gated_ = 0;
}

Status EkfWifi::DoSetPose(double t, const Vec3& pose, const Mat3& cov) {
  // Pose (x, y, θ) maps to state indices (0, 1, 4); velocity 0 with Σ0's variance.
  constexpr int idx[3] = {0, 1, 4};
  State x;
  x << pose.x(), pose.y(), 0.0, 0.0, WrapAngle(pose.z());
  StateCov Sigma = StateCov::Zero();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) Sigma(idx[i], idx[j]) = cov(i, j);
  Sigma(2, 2) = sigma0_diag_(2);
  Sigma(3, 3) = sigma0_diag_(3);
  Symmetrize(&Sigma);
  LOCD_RETURN_IF_ERROR(CheckCovariance(Sigma).WithPrefix("ekf_wifi: SetPose"));
  StartTracking(t, x, Sigma, "pose set manually");
  return Status::Ok();
}

void EkfWifi::StartTracking(double t, const State& x, const StateCov& Sigma, std::string reason) {
  x_ = x;
  Sigma_ = Sigma;
  status_ = TrackStatus::kTracking;
  reason_ = std::move(reason);
  constraint_pending_ = false;
  t_motion_ = t;
  t_update_ = t;
  init_buf_.clear();
  loglik_ = 0;
}

Status EkfWifi::SetState(const State& x, const StateCov& Sigma) {
  if (status_ != TrackStatus::kTracking)
    return Status::FailedPrecondition("ekf_wifi: SetState needs a tracking filter");
  if (!x.allFinite()) return Status::InvalidArgument("ekf_wifi: SetState: state not finite");
  Status st = CheckCovariance(Sigma);
  if (!st.ok()) return Status::InvalidArgument("ekf_wifi: SetState: " + st.message());
  x_ = x;
  x_(4) = WrapAngle(x_(4));
  Sigma_ = Sigma;
  constraint_pending_ = false;
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Snapshots. Record: status (u8), reason (str), x (5 f64), Σ (25), constraint_pending
// (bool), t_motion, t_update, loglik, init_buf (u32 n <= kMaxInitReadings, n x {t f64,
// ap u32, rssi f64}).

void EkfWifi::DoSaveState(ByteWriter& w) const {
  WriteTrackStatus(w, status_);
  w.Str(reason_);
  w.Mat(x_);
  w.Mat(Sigma_);
  w.Bool(constraint_pending_);
  w.F64(t_motion_);
  w.F64(t_update_);
  w.F64(loglik_);
  w.U32(static_cast<uint32_t>(init_buf_.size()));
  for (const TimedReading& e : init_buf_) {
    w.F64(e.t);
    w.U32(e.r.ap);
    w.F64(e.r.rssi_dbm);
  }
}

Status EkfWifi::DoLoadState(ByteReader& r) {
  ReadTrackStatus(r, &status_);
  r.Str(&reason_);
  ReadFinite(r, &x_, "state");
  ReadFinite(r, &Sigma_, "covariance");
  r.Bool(&constraint_pending_);
  ReadTime(r, &t_motion_, "motion time");
  ReadTime(r, &t_update_, "update time");
  ReadFinite(r, &loglik_, "log-likelihood");
  uint32_t n = 0;
  if (!r.Count(&n, kMaxInitReadings, 20, "init buffer")) return r.status();
  std::vector<TimedReading> buf(n);
  for (TimedReading& e : buf) {
    ReadFinite(r, &e.t, "init buffer time");
    ReadIndex(r, map_->access_points().size(), &e.r.ap, "init buffer access point");
    ReadFinite(r, &e.r.rssi_dbm, "init buffer rssi");
  }
  init_buf_ = std::move(buf);
  return r.status();
}

Status EkfWifi::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(EkfWifi), loaded));
  *this = static_cast<EkfWifi&>(loaded);
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Output

void EkfWifi::Finalized(State* x, StateCov* Sigma) const {
  *x = x_;
  *Sigma = Sigma_;
  if (constraint_pending_ && opts_.speed_constraint) ApplyConstraints(x, Sigma);
}

EkfWifi::State EkfWifi::state() const {
  State x;
  StateCov S;
  Finalized(&x, &S);
  return x;
}

EkfWifi::StateCov EkfWifi::covariance() const {
  State x;
  StateCov S;
  Finalized(&x, &S);
  return S;
}

Estimate EkfWifi::estimate() const {
  Estimate e;
  State x;
  StateCov S;
  Finalized(&x, &S);
  e.t = std::isfinite(last_time()) ? last_time() : 0.0;
  ToEstimate(x, S, &e);
  e.status = status_;
  e.reason = reason_;
  return e;
}

// ---------------------------------------------------------------------------------------
// Health

Status EkfWifi::CheckHealth(const State& x, const StateCov& Sigma, std::string_view what) {
  Status st = x.allFinite() ? CheckCovariance(Sigma) : Status::Internal("state is not finite");
  if (st.ok()) return st;
  return Diverge(what, st);
}

Status EkfWifi::Diverge(std::string_view what, const Status& st) {
  // Keep the previous state; mark diverged; re-initialize from scans from now on.
  status_ = TrackStatus::kDiverged;
  reason_ = "diverged in " + std::string(what) + ": " + st.message() +
            "; waiting for Wi-Fi scans to re-initialize";
  init_buf_.clear();
  return Status::Internal("ekf_wifi " + std::string(what) + ": " + st.message());
}

// ---------------------------------------------------------------------------------------
// Prediction, eqs. 7-8

Status EkfWifi::Predict(double t, double dt, const ImuIncrement& u) {
  if (!std::isfinite(u.dvx)) return Status::InvalidArgument("imu.dvx: not finite");
  if (!std::isfinite(u.dvy)) return Status::InvalidArgument("imu.dvy: not finite");
  if (!std::isfinite(u.dtheta)) return Status::InvalidArgument("imu.dtheta: not finite");
  if (!std::isfinite(dt) || dt < 0) return Status::InvalidArgument("imu: time step not finite or negative");
  if (status_ != TrackStatus::kTracking) return Status::Ok();  // no pose yet: nothing to predict

  // Ts of this step: the IMU sample interval (nominal for the first sample). The position
  // is integrated only from the time the state refers to (SetPose or a fix from scans may
  // lie inside the interval).
  const double Ts = dt > 0 ? dt : nominal_dt_;
  double Ts_pos = Ts;
  if (std::isfinite(t_motion_)) Ts_pos = std::clamp(t - t_motion_, 0.0, Ts);

  // x_{k-1}, Σ_{k-1}: the output of the previous step, constraint included.
  State x = x_;
  StateCov Sigma = Sigma_;
  double ll = 0;
  if (constraint_pending_ && opts_.speed_constraint) ApplyConstraints(&x, &Sigma, &ll);

  const StateCov F = ImuModel::Fx(x, u, Ts_pos);        // Jacobian of (3); paper prints F
  const ImuModel::InputGain G = ImuModel::G(x);          // eq. 2
  const double scale = Ts / nominal_dt_;                 // P, Q are given at nominal Ts
  const State x_pred = ImuModel::f(x, u, Ts_pos);        // eq. 7
  StateCov Sigma_pred = F * Sigma * F.transpose() +       // eq. 8
                        G * (scale * P_diag_).asDiagonal() * G.transpose();
  Sigma_pred.diagonal() += scale * Q_diag_;
  Symmetrize(&Sigma_pred);
  LOCD_RETURN_IF_ERROR(CheckHealth(x_pred, Sigma_pred, "prediction"));

  x_ = x_pred;
  Sigma_ = Sigma_pred;
  loglik_ += ll;
  constraint_pending_ = opts_.speed_constraint && opts_.schedule == ConstraintSchedule::kEveryStep;
  t_motion_ = t;
  t_update_ = t;
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Correction, eqs. 9-11

Status EkfWifi::ValidateScan(const SiteMap& map, const WifiScan& z) {
  const size_t n_aps = map.access_points().size();
  for (size_t i = 0; i < z.readings.size(); ++i) {
    const WifiReading& r = z.readings[i];
    auto field = [i] { return "wifi.readings[" + std::to_string(i) + "]"; };  // only on error
    if (r.ap >= n_aps)
      return Status::InvalidArgument(field() + ".ap: index " + std::to_string(r.ap) +
                                     " is not an access point of the site map (it has " +
                                     std::to_string(n_aps) + ")");
    if (!std::isfinite(r.rssi_dbm)) return Status::InvalidArgument(field() + ".rssi_dbm: not finite");
    for (size_t j = 0; j < i; ++j)
      if (z.readings[j].ap == r.ap)
        return Status::InvalidArgument(field() + ": duplicate access point '" +
                                       map.access_point(r.ap).id + "'");
  }
  return Status::Ok();
}

Status EkfWifi::CorrectInPlace(const WifiReading* readings, int m, State* x, StateCov* Sigma,
                               double* loglik, uint64_t* gated) const {
  // Readings used (gamma_k), after the optional gate at x^-.
  const Vec2 p0((*x)(0), (*x)(1));
  const AccessPoint* aps[kB];
  double z[kB];
  int used = 0;
  for (int i = 0; i < m; ++i) {
    const AccessPoint& ap = map_->access_point(readings[i].ap);
    if (opts_.gate_chi2 > 0) {
      const Vec2 Hi = RssiModel::H(ap, p0);
      const double nu_i = readings[i].rssi_dbm - RssiModel::h(ap, p0);
      const double s_ii = Hi.dot(Sigma->block<2, 2>(0, 0) * Hi) + ap.r_db2;
      if (nu_i * nu_i > opts_.gate_chi2 * s_ii) {  // gated out
        ++*gated;
        continue;
      }
    }
    aps[used] = &ap;
    z[used] = readings[i].rssi_dbm;
    ++used;
  }
  if (used == 0) return Status::Ok();  // gamma_k = 0: x^+ = x^-, Σ^+ = Σ^-

  HMat H(used, 5);
  MVec nu(used), R(used), h2(used);
  h2.setZero();
  for (int j = 0; j < used; ++j) R(j) = aps[j]->r_db2;
  if (opts_.second_order) {
    // Second-order terms of h at x^- (Gaussian prior on the position, Σp = Σ(0:2, 0:2)):
    // E[h] ≈ h + ½ tr(∇²h Σp), Var[h] ≈ H Σp H^T + ½ tr(∇²h Σp ∇²h Σp). The variance term is
    // added to R_i: it is large where the prior is wide compared to the distance to the AP.
    const Mat2 Sp = Sigma->block<2, 2>(0, 0);
    for (int j = 0; j < used; ++j) {
      const Vec2 r = p0 - aps[j]->pos;
      const double d2 = r.squaredNorm();
      if (d2 < RssiModel::kMinDistance * RssiModel::kMinDistance) continue;
      const Mat2 Hh = (-10.0 * aps[j]->n / std::numbers::ln10) *
                      (Mat2::Identity() / d2 - 2.0 * r * r.transpose() / (d2 * d2));
      const Mat2 A = Hh * Sp;
      h2(j) = 0.5 * A.trace();
      R(j) += 0.5 * (A * A).trace();
    }
  }
  for (int j = 0; j < used; ++j) {
    const Vec2 Hj = RssiModel::H(*aps[j], p0);      // row of H (eq. 13, corrected)
    H.row(j).setZero();
    H(j, 0) = Hj.x();
    H(j, 1) = Hj.y();
    nu(j) = z[j] - RssiModel::h(*aps[j], p0) - h2(j);  // y - h(x^-), eq. 10
  }
  const HMat HSigma = H * (*Sigma);                 // H Σ^-
  SMat S = HSigma * H.transpose();                  // H Σ^- H^T + R
  S.diagonal() += R;
  Eigen::LDLT<SMat> ldlt(S);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().array() > 0).all())
    return Status::Internal("innovation covariance H Σ H^T + R is not positive definite");
  const KMat K = ldlt.solve(HSigma).transpose();    // eq. 9: K = Σ H^T S^-1, S = S^T
  *loglik += -0.5 * (nu.dot(ldlt.solve(nu)) + ldlt.vectorD().array().log().sum() + used * kLog2Pi);
  *x += K * nu;                                     // eq. 10
  (*x)(4) = WrapAngle((*x)(4));
  const StateCov IKH = StateCov::Identity() - K * H;
  *Sigma = (IKH * (*Sigma) * IKH.transpose() + K * R.asDiagonal() * K.transpose()).eval();  // eq. 11
  Symmetrize(Sigma);
  return Status::Ok();
}

Status EkfWifi::Correct(double t, const WifiScan& z) {
  LOCD_RETURN_IF_ERROR(ValidateScan(*map_, z));
  if (status_ != TrackStatus::kTracking) return TryInitializeFromScans(t, z);
  if (z.readings.empty()) {  // gamma_k = 0: the correction is the identity
    t_update_ = t;
    return Status::Ok();
  }
  State x = x_;
  StateCov Sigma = Sigma_;
  double ll = 0;
  uint64_t gated = 0;
  const int m = static_cast<int>(z.readings.size());
  for (int b = 0; b < m; b += kMaxBatch) {
    Status st = CorrectInPlace(z.readings.data() + b, std::min(kMaxBatch, m - b), &x, &Sigma, &ll, &gated);
    if (!st.ok()) {
      status_ = TrackStatus::kDiverged;
      reason_ = "diverged in Wi-Fi correction: " + st.message() + "; waiting for Wi-Fi scans to re-initialize";
      init_buf_.clear();
      return Status::Internal("ekf_wifi Wi-Fi correction: " + st.message());
    }
  }
  LOCD_RETURN_IF_ERROR(CheckHealth(x, Sigma, "Wi-Fi correction"));
  x_ = x;
  Sigma_ = Sigma;
  loglik_ += ll;
  gated_ += gated;
  if (opts_.speed_constraint) constraint_pending_ = true;  // the step's constraint follows (15)
  t_update_ = t;
  return Status::Ok();
}

// An absolute pose fix (core/models/pose_fix_model.h) on the pose states (0, 1, 4): a
// correction of step k like a scan's (the step's constraint follows it), its log-likelihood
// added to log_likelihood(). Initializing or diverged, the fix initializes the filter as a fix
// from scans does: its position (and heading, if it has one; else 0 with Σ0's variance) with
// its covariance, velocity 0 with Options::init_velocity_var.
Status EkfWifi::Correct(double t, const PoseFix& z) {
  LOCD_RETURN_IF_ERROR(ValidatePoseFix(z));
  const PoseIndices at{0, 1, 4};
  if (status_ != TrackStatus::kTracking) {
    State x;
    x << z.x, z.y, 0.0, 0.0, z.has_theta ? WrapAngle(z.theta) : 0.0;
    StateCov Sigma = StateCov::Zero();
    const Mat3 R = PoseFixModel::R3(z);
    const int idx[3] = {at.x, at.y, at.theta};
    for (size_t i = 0; i < z.dim(); ++i)
      for (size_t j = 0; j < z.dim(); ++j) Sigma(idx[i], idx[j]) = R(static_cast<int>(i), static_cast<int>(j));
    if (!z.has_theta) Sigma(4, 4) = sigma0_diag_(4);
    const bool own_vvar = opts_.init_velocity_var > 0;
    Sigma(2, 2) = own_vvar ? opts_.init_velocity_var : sigma0_diag_(2);
    Sigma(3, 3) = own_vvar ? opts_.init_velocity_var : sigma0_diag_(3);
    LOCD_RETURN_IF_ERROR(CheckCovariance(Sigma).WithPrefix("ekf_wifi: pose fix"));
    StartTracking(t, x, Sigma,
                  z.has_theta ? "initialized from a pose fix" : "initialized from a pose fix (heading unknown)");
    return Status::Ok();
  }
  auto r = PoseFixModel::Update<5>(x_, Sigma_, at, z);
  if (!r.ok()) return Diverge("pose fix", r.status());
  r->x(4) = WrapAngle(r->x(4));
  LOCD_RETURN_IF_ERROR(CheckHealth(r->x, r->P, "pose fix"));
  x_ = r->x;
  Sigma_ = r->P;
  loglik_ += r->log_likelihood;
  if (opts_.speed_constraint) constraint_pending_ = true;  // the step's constraint follows (15)
  t_update_ = t;
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Speed constraint, eqs. 14-21

bool EkfWifi::InsideWith3Sigma(const StorageArea& area, const State& x, const StateCov& Sigma) {
  return SpeedConstraint::InsideWith3Sigma(area, x, Sigma);
}

void EkfWifi::ConstrainScalar(ConstrainedVelocity axis, double sigma2, State* x, StateCov* Sigma) {
  SpeedConstraint::ConstrainScalar<5>(SpeedConstraint::Index(axis), sigma2, x, Sigma);
}

void EkfWifi::ConstrainMatrix(ConstrainedVelocity axis, double sigma2, State* x, StateCov* Sigma) {
  SpeedConstraint::ConstrainMatrix<5>(SpeedConstraint::Index(axis), sigma2, x, Sigma);
}

int EkfWifi::ApplyConstraints(State* x, StateCov* Sigma, double* loglik) const {
  bool done[2] = {false, false};  // at most one constraint per axis and step
  int applied = 0;
  for (const StorageArea& a : map_->storage_areas()) {
    const int k = a.constrained == ConstrainedVelocity::kVx ? 0 : 1;
    if (done[k] || !InsideWith3Sigma(a, *x, *Sigma)) continue;
    if (loglik != nullptr) {  // pseudo-measurement 0 = D x + ζ: innovation -D x
      const int c = SpeedConstraint::Index(a.constrained);
      *loglik += SpeedConstraint::LogLikelihood((*x)(c), (*Sigma)(c, c), a.sigma * a.sigma);
    }
    ConstrainScalar(a.constrained, a.sigma * a.sigma, x, Sigma);
    done[k] = true;
    ++applied;
  }
  if (applied > 0) {
    Symmetrize(Sigma);
    (*x)(4) = WrapAngle((*x)(4));
  }
  return applied;
}

// ---------------------------------------------------------------------------------------
// Initialization from scans

StatusOr<EkfWifi::Fix> EkfWifi::SolveFix(const std::vector<WifiReading>& rs) const { return SolveRssiFix(*map_, rs); }

Status EkfWifi::TryInitializeFromScans(double t, const WifiScan& z) {
  // Keep the readings of the last init_window seconds.
  std::erase_if(init_buf_, [&](const TimedReading& e) { return e.t < t - opts_.init_window; });
  // Bounded: drop the oldest so that the new readings fit (capacity stays <= the bound).
  const size_t incoming = std::min(z.readings.size(), kMaxInitReadings);
  if (init_buf_.size() + incoming > kMaxInitReadings)
    init_buf_.erase(init_buf_.begin(), init_buf_.begin() + (init_buf_.size() + incoming - kMaxInitReadings));
  for (size_t i = z.readings.size() - incoming; i < z.readings.size(); ++i)
    init_buf_.push_back({t, z.readings[i]});
  t_update_ = t;

  std::vector<WifiReading> rs;
  rs.reserve(init_buf_.size());
  std::vector<ApIndex> distinct;
  for (const TimedReading& e : init_buf_) {
    rs.push_back(e.r);
    if (std::find(distinct.begin(), distinct.end(), e.r.ap) == distinct.end()) distinct.push_back(e.r.ap);
  }
  if (static_cast<int>(distinct.size()) < opts_.init_min_aps) {
    if (status_ == TrackStatus::kInitializing)
      reason_ = "waiting for Wi-Fi scans from " + std::to_string(opts_.init_min_aps) +
                " distinct access points (heard " + std::to_string(distinct.size()) + " in the last " +
                std::to_string(opts_.init_window) + " s)";
    return Status::Ok();
  }
  auto fix = SolveFix(rs);
  if (!fix.ok()) {
    if (status_ == TrackStatus::kInitializing) reason_ = "initial fix refused: " + fix.status().message();
    return Status::Ok();
  }
  State x;
  x << fix->p.x(), fix->p.y(), 0.0, 0.0, 0.0;  // heading unknown: 0 with Σ0's variance
  StateCov Sigma = StateCov::Zero();
  Sigma.block<2, 2>(0, 0) = fix->cov;
  const bool own_vvar = opts_.init_velocity_var > 0;
  Sigma(2, 2) = own_vvar ? opts_.init_velocity_var : sigma0_diag_(2);
  Sigma(3, 3) = own_vvar ? opts_.init_velocity_var : sigma0_diag_(3);
  Sigma(4, 4) = sigma0_diag_(4);
  if (!CheckCovariance(Sigma).ok()) return Status::Ok();  // keep waiting
  StartTracking(t, x, Sigma,
                "initialized from Wi-Fi scans (" + std::to_string(rs.size()) + " readings from " +
                    std::to_string(distinct.size()) + " access points)");  // t_update_ is t already
  return Status::Ok();
}

}  // namespace locd
