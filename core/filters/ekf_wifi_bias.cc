#include "core/filters/ekf_wifi_bias.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/common/byte_io.h"
#include "core/filters/filter_spec.h"
#include "core/filters/state_io.h"
#include "core/models/imu_model.h"
#include "core/models/pose_fix_model.h"
#include "core/models/radio_map_model.h"
#include "core/models/rssi_model.h"
#include "core/models/speed_constraint.h"
#include "core/models/wifi_shadowing_model.h"

namespace locd {
namespace {

constexpr int kS = EkfWifiBias::kSlots;
constexpr int kN = EkfWifiBias::kN;
using HMat = Eigen::Matrix<double, Eigen::Dynamic, kN, Eigen::RowMajor, kS, kN>;
using MVec = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kS, 1>;
using SMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, kS, kS>;
using KMat = Eigen::Matrix<double, kN, Eigen::Dynamic, Eigen::ColMajor, kN, kS>;

void Symmetrize(EkfWifiBias::StateCov* S) { *S = (0.5 * (*S + S->transpose())).eval(); }

std::unique_ptr<EkfWifi> CloneInit(const EkfWifi& f) {
  return std::unique_ptr<EkfWifi>(static_cast<EkfWifi*>(f.Clone().release()));
}

}  // namespace

// ---------------------------------------------------------------------------------------
// Construction

StatusOr<std::unique_ptr<Estimator>> EkfWifiBias::Create(std::shared_ptr<const SiteMap> map,
                                                         const DeviceConfig& cfg) {
  LOCD_RETURN_IF_ERROR(ValidateWifiFilterConfig(cfg.filter));
  EkfWifi::Options io;  // the initial fix: paper 2's, no constraint or gate before tracking
  io.speed_constraint = false;
  io.kind = "ekf_wifi_bias/init";
  LOCD_ASSIGN_OR_RETURN(std::unique_ptr<Estimator> init, EkfWifi::Create(map, cfg, io));
  Options o;
  o.speed_constraint = cfg.filter.speed_constraint;
  o.gate_chi2 = cfg.filter.wifi_gate_chi2.value_or(kDefaultWifiBiasGate);
  o.bias_fraction = cfg.filter.wifi_bias_fraction;
  o.corr_m = cfg.filter.wifi_bias_corr_m;
  o.tau_s = cfg.filter.wifi_bias_tau_s;
  if (cfg.filter.wifi_use_radio_map) {
    if (!map->radio_map()) return Status::FailedPrecondition(NoRadioMap("ekf_wifi_bias"));
    o.radio_map = map->radio_map();
    o.corr_m = o.radio_map->pitch();
  }
  std::unique_ptr<EkfWifi> init_f(static_cast<EkfWifi*>(init.release()));
  return std::unique_ptr<Estimator>(new EkfWifiBias(std::move(map), cfg.imu, o, std::move(init_f)));
}

EkfWifiBias::EkfWifiBias(std::shared_ptr<const SiteMap> map, const ImuNoiseConfig& noise, const Options& opts,
                         std::unique_ptr<EkfWifi> init)
    : map_(std::move(map)),
      P_diag_(noise.P_diag),
      Q_diag_(noise.Q_diag),
      sigma0_diag_(noise.sigma0_diag),
      nominal_dt_(noise.nominal_dt),
      opts_(opts),
      init_(std::move(init)) {
  DoReset();
}

EkfWifiBias::EkfWifiBias(const EkfWifiBias& o)
    : Estimator(o),
      map_(o.map_),
      P_diag_(o.P_diag_),
      Q_diag_(o.Q_diag_),
      sigma0_diag_(o.sigma0_diag_),
      nominal_dt_(o.nominal_dt_),
      opts_(o.opts_),
      init_(CloneInit(*o.init_)),
      status_(o.status_),
      reason_(o.reason_),
      x_(o.x_),
      Sigma_(o.Sigma_),
      slots_(o.slots_),
      constraint_pending_(o.constraint_pending_),
      t_motion_(o.t_motion_),
      t_update_(o.t_update_),
      gated_(o.gated_) {}

std::unique_ptr<Estimator> EkfWifiBias::Clone() const { return std::unique_ptr<Estimator>(new EkfWifiBias(*this)); }

size_t EkfWifiBias::MemoryBytes() const {
  size_t b = sizeof(*this) + init_->MemoryBytes();
  if (reason_.capacity() > 15) b += reason_.capacity() + 1;
  return b;
}

void EkfWifiBias::ClearSlot(int j, State* x, StateCov* Sigma) {
  const int i = 5 + j;
  (*x)(i) = 0;
  Sigma->row(i).setZero();
  Sigma->col(i).setZero();
  (*Sigma)(i, i) = 1.0;
}

void EkfWifiBias::DoReset() {
  init_->Reset();
  status_ = TrackStatus::kInitializing;
  reason_ = init_->estimate().reason;
  x_.setZero();
  Sigma_.setIdentity();
  slots_.fill(Slot{});
  constraint_pending_ = false;
  t_motion_ = -std::numeric_limits<double>::infinity();
  t_update_ = -std::numeric_limits<double>::infinity();
  gated_ = 0;
}

WifiShadowingModel EkfWifiBias::Model() const { return WifiShadowingModel{map_.get(), opts_.bias_fraction, opts_.radio_map.get()}; }
double EkfWifiBias::BiasVar(ApIndex ap) const { return Model().BiasVar(ap); }
double EkfWifiBias::WhiteVar(ApIndex ap) const { return Model().WhiteVar(ap); }
double EkfWifiBias::Predicted(ApIndex ap, const Vec2& p) const { return Model().h(ap, p); }
Vec2 EkfWifiBias::Jacobian(ApIndex ap, const Vec2& p) const { return Model().H(ap, p); }

int EkfWifiBias::SlotOf(ApIndex ap) const {
  for (int j = 0; j < kSlots; ++j)
    if (slots_[j].ap == ap) return j;
  return -1;
}

double EkfWifiBias::Correlation(double d, double dt, double corr_m, double tau_s) {
  return WifiShadowingModel::Correlation(d, dt, corr_m, tau_s);  // eq. B3
}

void EkfWifiBias::StartTracking(double t, const EkfWifi::State& x5, const EkfWifi::StateCov& S5,
                                std::string reason) {
  x_.setZero();
  x_.head<5>() = x5;
  Sigma_.setIdentity();
  Sigma_.topLeftCorner<5, 5>() = S5;
  slots_.fill(Slot{});
  status_ = TrackStatus::kTracking;
  reason_ = std::move(reason);
  constraint_pending_ = false;
  t_motion_ = t;
  t_update_ = t;
}

Status EkfWifiBias::DoSetPose(double t, const Vec3& pose, const Mat3& cov) {
  constexpr int idx[3] = {0, 1, 4};
  EkfWifi::State x;
  x << pose.x(), pose.y(), 0.0, 0.0, WrapAngle(pose.z());
  EkfWifi::StateCov S = EkfWifi::StateCov::Zero();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) S(idx[i], idx[j]) = cov(i, j);
  S(2, 2) = sigma0_diag_(2);
  S(3, 3) = sigma0_diag_(3);
  S = (0.5 * (S + S.transpose())).eval();
  LOCD_RETURN_IF_ERROR(CheckCovariance(S).WithPrefix("ekf_wifi_bias: SetPose"));
  init_->Reset();
  StartTracking(t, x, S, "pose set manually");
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Snapshots. Record: status (u8), reason (str), x (21 f64), Σ (441), kSlots x {ap u32
// (0xffffffff: empty), last_t f64}, constraint_pending (bool), t_motion, t_update, gated
// (i64), the initializer's EkfWifi record (str).

void EkfWifiBias::DoSaveState(ByteWriter& w) const {
  WriteTrackStatus(w, status_);
  w.Str(reason_);
  w.Mat(x_);
  w.Mat(Sigma_);
  for (const Slot& s : slots_) {
    w.U32(s.ap);
    w.F64(s.last_t);
  }
  w.Bool(constraint_pending_);
  w.F64(t_motion_);
  w.F64(t_update_);
  w.I64(static_cast<int64_t>(gated_));
  std::string rec;
  init_->SaveState(&rec);
  w.Str(rec);
}

Status EkfWifiBias::DoLoadState(ByteReader& r) {
  ReadTrackStatus(r, &status_);
  r.Str(&reason_);
  ReadFinite(r, &x_, "state");
  ReadFinite(r, &Sigma_, "covariance");
  for (int j = 0; j < kSlots && r.ok(); ++j) {
    uint32_t ap = kNoAp;
    if (!r.U32(&ap)) break;
    if (ap != kNoAp && ap >= map_->access_points().size())
      return Status::InvalidArgument("bias slot " + std::to_string(j) + ": access point index out of range");
    slots_[j].ap = ap;
    ReadTime(r, &slots_[j].last_t, "bias slot time");
  }
  r.Bool(&constraint_pending_);
  ReadTime(r, &t_motion_, "motion time");
  ReadTime(r, &t_update_, "update time");
  int64_t gated = 0;
  ReadCounter(r, &gated, "gated readings");
  gated_ = static_cast<uint64_t>(gated);
  std::string rec;
  if (!r.Str(&rec)) return r.status();
  LOCD_RETURN_IF_ERROR(r.status());
  if (status_ == TrackStatus::kTracking) LOCD_RETURN_IF_ERROR(CheckCovariance(Sigma_).WithPrefix("covariance"));
  return init_->LoadState(rec).WithPrefix("initializer");
}

Status EkfWifiBias::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(EkfWifiBias), loaded));
  *this = std::move(static_cast<EkfWifiBias&>(loaded));
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Output

void EkfWifiBias::Finalized(State* x, StateCov* Sigma) const {
  *x = x_;
  *Sigma = Sigma_;
  if (constraint_pending_ && opts_.speed_constraint) ApplyConstraints(x, Sigma);
}

EkfWifiBias::State EkfWifiBias::state() const {
  State x;
  StateCov S;
  Finalized(&x, &S);
  return x;
}

EkfWifiBias::StateCov EkfWifiBias::covariance() const {
  State x;
  StateCov S;
  Finalized(&x, &S);
  return S;
}

Estimate EkfWifiBias::estimate() const {
  if (status_ != TrackStatus::kTracking) {
    Estimate e = init_->estimate();
    e.status = status_;
    if (status_ == TrackStatus::kDiverged) e.reason = reason_;
    return e;
  }
  Estimate e;
  State x;
  StateCov S;
  Finalized(&x, &S);
  e.t = std::isfinite(last_time()) ? last_time() : 0.0;
  EkfWifi::ToEstimate(x, S, &e);
  e.status = status_;
  e.reason = reason_;
  return e;
}

Status EkfWifiBias::CheckHealth(const State& x, const StateCov& Sigma, std::string_view what) {
  Status st = x.allFinite() ? CheckCovariance(Sigma) : Status::Internal("state is not finite");
  if (st.ok()) return st;
  return Diverge(what, st);
}

Status EkfWifiBias::Diverge(std::string_view what, const Status& st) {
  status_ = TrackStatus::kDiverged;
  reason_ = "diverged in " + std::string(what) + ": " + st.message() +
            "; waiting for Wi-Fi scans to re-initialize";
  init_->Reset();
  return Status::Internal("ekf_wifi_bias " + std::string(what) + ": " + st.message());
}

// ---------------------------------------------------------------------------------------
// Prediction: eqs. 7-8 on the kinematic states, (B3) on the biases.

Status EkfWifiBias::Predict(double t, double dt, const ImuIncrement& u) {
  if (!std::isfinite(u.dvx) || !std::isfinite(u.dvy) || !std::isfinite(u.dtheta))
    return Status::InvalidArgument("imu: increment not finite");
  if (!std::isfinite(dt) || dt < 0) return Status::InvalidArgument("imu: time step not finite or negative");
  if (status_ != TrackStatus::kTracking) return Status::Ok();

  const double Ts = dt > 0 ? dt : nominal_dt_;
  double Ts_pos = Ts;
  if (std::isfinite(t_motion_)) Ts_pos = std::clamp(t - t_motion_, 0.0, Ts);

  State x = x_;
  StateCov Sigma = Sigma_;
  if (constraint_pending_ && opts_.speed_constraint) ApplyConstraints(&x, &Sigma);

  const EkfWifi::State x5 = x.head<5>();
  const EkfWifi::StateCov F5 = ImuModel::Fx(x5, u, Ts_pos);  // as EkfWifi: df/dx of (3)
  const ImuModel::InputGain G = ImuModel::G(x5);              // eq. 2
  const double scale = Ts / nominal_dt_;
  // ρ of (B3) from the estimated displacement of this step; empty slots keep ρ = 1.
  const double rho = Correlation(Ts_pos * x5.segment<2>(2).norm(), Ts, opts_.corr_m, opts_.tau_s);
  Eigen::Matrix<double, kSlots, 1> r = Eigen::Matrix<double, kSlots, 1>::Ones();
  for (int j = 0; j < kSlots; ++j)
    if (slots_[j].ap != kNoAp) r(j) = rho;
  // Σ^- = F Σ F^T + W with F = blockdiag(F5, diag(r)), by blocks (eq. 8 and B3).
  State xp;
  xp.head<5>() = ImuModel::f(x5, u, Ts_pos);  // eq. 7
  xp.tail<kSlots>() = r.asDiagonal() * x.tail<kSlots>();
  StateCov Sp;
  Sp.topLeftCorner<5, 5>() = F5 * Sigma.topLeftCorner<5, 5>() * F5.transpose() +
                             G * (scale * P_diag_).asDiagonal() * G.transpose();
  Sp.diagonal().head<5>() += scale * Q_diag_;
  Sp.topRightCorner<5, kSlots>() = F5 * Sigma.topRightCorner<5, kSlots>() * r.asDiagonal();
  Sp.bottomLeftCorner<kSlots, 5>() = Sp.topRightCorner<5, kSlots>().transpose();
  Sp.bottomRightCorner<kSlots, kSlots>() = r.asDiagonal() * Sigma.bottomRightCorner<kSlots, kSlots>() * r.asDiagonal();
  for (int j = 0; j < kSlots; ++j)
    if (slots_[j].ap != kNoAp) Sp(5 + j, 5 + j) += BiasVar(slots_[j].ap) * (1.0 - rho * rho);
  Symmetrize(&Sp);
  LOCD_RETURN_IF_ERROR(CheckHealth(xp, Sp, "prediction"));
  x_ = xp;
  Sigma_ = Sp;
  constraint_pending_ = opts_.speed_constraint;
  t_motion_ = t;
  t_update_ = t;
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Correction (B1), Joseph form (eqs. 9-11), with the χ² gate.

Status EkfWifiBias::CorrectBatch(double t, const WifiReading* readings, int m, State* x, StateCov* Sigma,
                                 std::array<Slot, kSlots>* slots, uint64_t* gated) const {
  const Vec2 p0((*x)(0), (*x)(1));
  auto slot_of = [&](ApIndex ap) {
    for (int j = 0; j < kSlots; ++j)
      if ((*slots)[j].ap == ap) return j;
    return -1;
  };
  // Gate at x^- (a new AP's bias has its prior (B2), uncorrelated with the rest). The gate
  // drops a minority of the readings only: when most of a scan fails it, the scan says that the
  // estimate is wrong, not the readings, and all of them are used (so a filter that is far
  // off is not kept off by its own gate).
  bool fails[kS];
  int n_fail = 0;
  for (int i = 0; i < m; ++i) {
    const ApIndex ap = readings[i].ap;
    const Vec2 Hp = Jacobian(ap, p0);
    const int j = slot_of(ap);
    const double b = j >= 0 ? (*x)(5 + j) : 0.0;
    double s = Hp.dot(Sigma->block<2, 2>(0, 0) * Hp) + WhiteVar(ap);
    if (j >= 0) s += 2.0 * Hp.dot(Sigma->block<2, 1>(0, 5 + j)) + (*Sigma)(5 + j, 5 + j);
    else s += BiasVar(ap);
    const double nu = readings[i].rssi_dbm - Predicted(ap, p0) - b;
    fails[i] = opts_.gate_chi2 > 0 && nu * nu > opts_.gate_chi2 * s;
    n_fail += fails[i];
  }
  const bool gate = 2 * n_fail < m;  // a strict minority
  WifiReading use[kS];
  int n = 0;
  for (int i = 0; i < m; ++i) {
    if (gate && fails[i]) {
      ++*gated;
      continue;
    }
    use[n++] = readings[i];
  }
  if (n == 0) return Status::Ok();
  // Slots for the readings used: their own, else an empty one, else the one heard longest ago
  // that this batch does not use (its bias is forgotten).
  int slot[kS];
  for (int i = 0; i < n; ++i) {
    int j = slot_of(use[i].ap);
    if (j < 0) {
      double oldest = std::numeric_limits<double>::infinity();
      for (int k = 0; k < kSlots; ++k) {
        bool taken = false;  // by a reading of this batch
        for (int q = 0; q < i; ++q) taken = taken || slot[q] == k;
        for (int q = i + 1; q < n; ++q) taken = taken || (*slots)[k].ap == use[q].ap;
        if (taken) continue;
        const double lt = (*slots)[k].ap == kNoAp ? -std::numeric_limits<double>::infinity() : (*slots)[k].last_t;
        if (j < 0 || lt < oldest) {
          j = k;
          oldest = lt;
        }
      }
      ClearSlot(j, x, Sigma);
      (*slots)[j].ap = use[i].ap;
      (*Sigma)(5 + j, 5 + j) = BiasVar(use[i].ap);  // prior (B2)
    }
    slot[i] = j;
    (*slots)[j].last_t = t;
  }
  HMat H = HMat::Zero(n, kN);
  MVec nu(n), R(n);
  for (int i = 0; i < n; ++i) {
    const Vec2 Hp = Jacobian(use[i].ap, p0);  // eq. 13 corrected (seeds' errata), or R2
    H(i, 0) = Hp.x();
    H(i, 1) = Hp.y();
    H(i, 5 + slot[i]) = 1.0;
    nu(i) = use[i].rssi_dbm - Predicted(use[i].ap, p0) - (*x)(5 + slot[i]);  // (B1)
    R(i) = WhiteVar(use[i].ap);
  }
  const HMat HS = H * (*Sigma);
  SMat S = HS * H.transpose();
  S.diagonal() += R;
  Eigen::LDLT<SMat> ldlt(S);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().array() > 0).all())
    return Status::Internal("innovation covariance H Σ H^T + R is not positive definite");
  const KMat K = ldlt.solve(HS).transpose();  // eq. 9
  *x += K * nu;                                // eq. 10
  (*x)(4) = WrapAngle((*x)(4));
  const StateCov IKH = StateCov::Identity() - K * H;
  *Sigma = (IKH * (*Sigma) * IKH.transpose() + K * R.asDiagonal() * K.transpose()).eval();  // eq. 11
  Symmetrize(Sigma);
  return Status::Ok();
}

// An absolute pose fix (core/models/pose_fix_model.h) on the pose states (0, 1, 4) of the
// full state, so that the bias cross covariances follow. Not tracking: the internal EkfWifi
// initializes from it (EkfWifi::Correct), the bias slots start empty.
Status EkfWifiBias::Correct(double t, const PoseFix& z) {
  LOCD_RETURN_IF_ERROR(ValidatePoseFix(z));
  if (status_ != TrackStatus::kTracking) {
    LOCD_RETURN_IF_ERROR(init_->Apply(ResolvedEvent{t, z}));
    t_update_ = t;
    StartTracking(t, init_->state(), init_->covariance(), init_->estimate().reason);
    init_->Reset();
    return Status::Ok();
  }
  auto r = PoseFixModel::Update<kN>(x_, Sigma_, PoseIndices{0, 1, 4}, z);
  if (!r.ok()) return Diverge("pose fix", r.status());
  r->x(4) = WrapAngle(r->x(4));
  LOCD_RETURN_IF_ERROR(CheckHealth(r->x, r->P, "pose fix"));
  x_ = r->x;
  Sigma_ = r->P;
  t_update_ = t;
  if (opts_.speed_constraint) constraint_pending_ = true;
  return Status::Ok();
}

Status EkfWifiBias::Correct(double t, const WifiScan& z) {
  LOCD_RETURN_IF_ERROR(EkfWifi::ValidateScan(*map_, z));
  if (status_ != TrackStatus::kTracking) {
    ResolvedEvent e;
    e.t = t;
    e.payload = z;
    LOCD_RETURN_IF_ERROR(init_->Apply(e));
    t_update_ = t;
    if (init_->status() == TrackStatus::kTracking) {
      EkfWifi::State x5 = init_->state();
      EkfWifi::StateCov S5 = init_->covariance();
      std::string why = init_->estimate().reason;
      if (opts_.radio_map) {
        // The fingerprint field is rough at the scale of its correlation length: start at the
        // best point of the map for this scan (a search over the nodes and cell centres,
        // RadioMapModel::BestMatch) rather than at the path-loss fix, with the cell's
        // uniform variance pitch²/12 plus the fix's covariance.
        const Vec2 p = opts_.radio_map->BestMatch(z);
        x5.head<2>() = p;
        why += "; position from the radio map";
      }
      StartTracking(t, x5, S5, why);
      init_->Reset();
    } else if (status_ == TrackStatus::kInitializing) {
      reason_ = init_->estimate().reason;
    }
    return Status::Ok();
  }
  t_update_ = t;
  if (z.readings.empty()) return Status::Ok();
  State x = x_;
  StateCov Sigma = Sigma_;
  std::array<Slot, kSlots> slots = slots_;
  uint64_t gated = 0;
  const int m = static_cast<int>(z.readings.size());
  for (int b = 0; b < m; b += kSlots) {
    Status st = CorrectBatch(t, z.readings.data() + b, std::min(kSlots, m - b), &x, &Sigma, &slots, &gated);
    if (!st.ok()) {
      status_ = TrackStatus::kDiverged;
      reason_ = "diverged in Wi-Fi correction: " + st.message() + "; waiting for Wi-Fi scans to re-initialize";
      init_->Reset();
      return Status::Internal("ekf_wifi_bias Wi-Fi correction: " + st.message());
    }
  }
  LOCD_RETURN_IF_ERROR(CheckHealth(x, Sigma, "Wi-Fi correction"));
  gated_ += gated;
  x_ = x;
  Sigma_ = Sigma;
  slots_ = slots;
  if (opts_.speed_constraint) constraint_pending_ = true;
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Speed constraint (paper 2, eqs. 14-18) on the full state.

int EkfWifiBias::ApplyConstraints(State* x, StateCov* Sigma) const {
  bool done[2] = {false, false};
  int applied = 0;
  for (const StorageArea& a : map_->storage_areas()) {
    const int k = a.constrained == ConstrainedVelocity::kVx ? 0 : 1;
    if (done[k] || !SpeedConstraint::InsideWith3Sigma(a, *x, *Sigma)) continue;  // eq. 15
    SpeedConstraint::ConstrainRankOne<kN>(SpeedConstraint::Index(a.constrained), a.sigma * a.sigma, x, Sigma);
    done[k] = true;
    ++applied;
  }
  if (applied > 0) {
    Symmetrize(Sigma);
    (*x)(4) = WrapAngle((*x)(4));
  }
  return applied;
}

}  // namespace locd
