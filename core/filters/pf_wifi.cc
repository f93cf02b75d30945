#include "core/filters/pf_wifi.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "core/common/byte_io.h"
#include "core/common/work_budget.h"
#include "core/events/pose_fix.h"
#include "core/filters/ekf_wifi.h"
#include "core/filters/state_io.h"
#include "core/models/imu_model.h"
#include "core/models/pose_fix_model.h"
#include "core/models/radio_map_model.h"

namespace locd {
namespace {

// (P4) in the linear domain: ℓ = (1 - ε) exp(-ν²/(2S)) / sqrt(2πS) + ε/Δ (never below ε/Δ,
// so never 0), and the inlier probability γ.
constexpr double kInScale = (1.0 - PfWifi::kOutlierProbability) * 0.3989422804014327;  // / sqrt(2π)
constexpr double kOut = PfWifi::kOutlierProbability / PfWifi::kOutlierSpanDb;
inline double RobustLikelihood(double nu, double S, double* gamma) {
  const double in = kInScale * std::exp(-0.5 * nu * nu / S) / std::sqrt(S);
  const double l = in + kOut;
  *gamma = in / l;
  return l;
}
// Products of likelihoods are folded into a log below this (>= 40 readings of ε/Δ fit above).
constexpr double kFold = 1e-150;

}  // namespace

StatusOr<std::unique_ptr<Estimator>> PfWifi::Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg) {
  if (!map) return Status::InvalidArgument("no site map");
  LOCD_RETURN_IF_ERROR(ValidateDeviceConfig(cfg));
  if (map->access_points().empty()) return Status::FailedPrecondition("pf_wifi: the site map has no access points");
  if (cfg.filter.wifi_use_radio_map && !map->radio_map()) return Status::FailedPrecondition(NoRadioMap("pf_wifi"));
  return std::unique_ptr<Estimator>(new PfWifi(std::move(map), cfg));
}

PfWifi::PfWifi(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg)
    : map_(std::move(map)),
      noise_(cfg.imu),
      n_(cfg.filter.particles),
      seed_(cfg.filter.seed),
      speed_constraint_(cfg.filter.speed_constraint),
      bias_fraction_(cfg.filter.wifi_bias_fraction),
      corr_m_(cfg.filter.wifi_bias_corr_m),
      tau_s_(cfg.filter.wifi_bias_tau_s),
      rng_(cfg.filter.seed) {
  if (cfg.filter.wifi_use_radio_map) {
    radio_map_ = map_->radio_map();
    corr_m_ = radio_map_->pitch();  // the map's own error decorrelates over a grid cell
  }
  // The initialization lattice.
  if (radio_map_) {
    lattice_box_ = {radio_map_->lo().x(), radio_map_->lo().y(), radio_map_->hi().x(), radio_map_->hi().y()};
  } else {
    double x0 = std::numeric_limits<double>::infinity(), y0 = x0, x1 = -x0, y1 = -x0;
    for (const AccessPoint& ap : map_->access_points()) {
      x0 = std::min(x0, ap.pos.x()), y0 = std::min(y0, ap.pos.y());
      x1 = std::max(x1, ap.pos.x()), y1 = std::max(y1, ap.pos.y());
    }
    for (const StorageArea& a : map_->storage_areas()) {
      x0 = std::min(x0, a.xmin), y0 = std::min(y0, a.ymin);
      x1 = std::max(x1, a.xmax), y1 = std::max(y1, a.ymax);
    }
    lattice_box_ = {x0 - 2, y0 - 2, x1 + 2, y1 + 2};
  }
  const double area = (lattice_box_[2] - lattice_box_[0] + 1e-9) * (lattice_box_[3] - lattice_box_[1] + 1e-9);
  lattice_pitch_ = std::max(0.5, std::sqrt(area / kMaxLatticePoints));
  DoReset();
}

std::unique_ptr<Estimator> PfWifi::Clone() const { return std::unique_ptr<Estimator>(new PfWifi(*this)); }

size_t PfWifi::MemoryBytes() const {
  return sizeof(*this) + sizeof(double) * (x_.size() + logw_.size() + b_.size() + P_.size() + window_t_.capacity()) +
         modes_.capacity() +
         sizeof(WifiReading) * window_.capacity() + reason_.capacity();
}

void PfWifi::DoReset() {
  rng_ = PfRandom(seed_);
  status_ = TrackStatus::kInitializing;
  reason_ = "waiting for a Wi-Fi scan with at least 3 known access points";
  x_.resize(5, 0);
  logw_.resize(0);
  b_.resize(kSlots, 0);
  P_.resize(kSlots, 0);
  modes_.clear();
  slots_.fill(Slot{});
  lost_scans_ = 0;
  t_motion_ = -std::numeric_limits<double>::infinity();
  outliers_ = 0;
  moments_ = Estimate{};
  window_.clear();
  window_t_.clear();
}

void PfWifi::Start(double t, std::string reason) {
  // The modes standing or walking with probability 1/2 (M1); a standing particle is at rest.
  modes_.assign(n_, kWalking);
  for (int k = 0; k < n_; ++k)
    if (rng_.Uniform() < 0.5) {
      modes_[k] = kStanding;
      x_(2, k) = 0;
      x_(3, k) = 0;
    }
  b_.setZero(kSlots, n_);
  P_.setOnes(kSlots, n_);
  slots_.fill(Slot{});
  logw_.setConstant(n_, -std::log(static_cast<double>(n_)));
  status_ = TrackStatus::kTracking;
  reason_ = std::move(reason);
  lost_scans_ = 0;
  t_motion_ = t;
  window_.clear();
  window_t_.clear();
}

void PfWifi::Lost(std::string why) {
  status_ = TrackStatus::kDiverged;
  reason_ = std::move(why);
  x_.resize(5, 0);
  logw_.resize(0);
  b_.resize(kSlots, 0);
  P_.resize(kSlots, 0);
  modes_.clear();
  lost_scans_ = 0;
}

int PfWifi::SlotFor(uint32_t ap, double t) {
  int oldest = 0;
  for (int j = 0; j < kSlots; ++j) {
    if (slots_[j].ap == ap) return j;
    if (slots_[j].last_t < slots_[oldest].last_t) oldest = j;
  }
  slots_[oldest] = Slot{ap, t};
  b_.row(oldest).setZero();
  P_.row(oldest).setConstant(Model().BiasVar(ap));  // prior (B2)
  return oldest;
}

// ---------------------------------------------------------------------------------------
// Motion (P1)-(P3)

Status PfWifi::Predict(double t, double dt, const ImuIncrement& u) {
  if (!std::isfinite(u.dvx) || !std::isfinite(u.dvy) || !std::isfinite(u.dtheta))
    return Status::InvalidArgument("imu: increment is not finite");
  if (status_ != TrackStatus::kTracking) return Status::Ok();
  const double Ts = dt > 0 ? dt : noise_.nominal_dt;
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  const Eigen::Vector3d sp = noise_.P_diag.cwiseSqrt();
  const Eigen::Matrix<double, 5, 1> sq = noise_.Q_diag.cwiseSqrt();
  const WifiShadowingModel model = Model();
  std::array<double, kSlots> var{};
  for (int j = 0; j < kSlots; ++j) var[j] = slots_[j].ap == kNoAp ? 1.0 : model.BiasVar(slots_[j].ap);
  // (M2): the probability α that this step accelerates, from the velocity increment (u is in
  // the device frame, so α is the same for all particles): accelerations begin with probability
  // β = 1 - exp(-λ_a Ts) per step; at rest or coasting the increment is the accelerometer's noise.
  double l0 = 0, la = 0;
  const double aw = kWalkAccel * Ts * kWalkAccel * Ts;
  for (int i = 0; i < 2; ++i) {
    const double ui = i == 0 ? u.dvx : u.dvy, pi = std::max(noise_.P_diag(i), 1e-12);
    l0 += -0.5 * ui * ui / pi - 0.5 * std::log(pi);
    la += -0.5 * ui * ui / (pi + aw) - 0.5 * std::log(pi + aw);
  }
  const double beta = -std::expm1(-kAccelRate * Ts);
  const double alpha = 1.0 / (1.0 + std::exp(l0 + std::log1p(-beta) - la - std::log(beta)));
  const double stop = -std::expm1(-kStopRate * Ts);
  const double inv_vs2 = 1.0 / (kStopSpeed * kStopSpeed);
  for (int k = 0; k < n_; ++k) {
    // (M1): an accelerating step is a walking one; otherwise a standing particle stays, a
    // walker stops with the hazard λ_s exp(-|V|² / (2 v_s²)). The increment's likelihood is the
    // same under both modes (the mixture of (M2)), so the modes leave the weights alone.
    bool standing = false;
    if (!(rng_.Uniform() < alpha)) {
      standing = modes_[k] == kStanding ||
                 rng_.Uniform() < stop * std::exp(-0.5 * inv_vs2 * (x_(2, k) * x_(2, k) + x_(3, k) * x_(3, k)));
    }
    modes_[k] = standing ? kStanding : kWalking;
    if (standing) {  // (M3): at rest, turning with the gyro
      x_(2, k) = 0;
      x_(3, k) = 0;
      x_(4, k) = WrapAngle(x_(4, k) + u.dtheta + sp(2) * rng_.Normal() + sq(4) * rng_.Normal());
      continue;  // no displacement: ρ = exp(-dt/τ) = 1 (the filter's τ is ∞ unless configured)
    }
    ImuIncrement uk = u;
    uk.dvx += sp(0) * rng_.Normal();
    uk.dvy += sp(1) * rng_.Normal();
    uk.dtheta += sp(2) * rng_.Normal();
    ImuModel::State xk = ImuModel::f(x_.col(k), uk, Ts);
    for (int i = 0; i < 5; ++i) xk(i) += sq(i) * rng_.Normal();
    xk(4) = WrapAngle(xk(4));
    const double d = (xk.head<2>() - x_.col(k).head<2>()).norm();
    x_.col(k) = xk;
    const double rho = WifiShadowingModel::Correlation(d, Ts, corr_m_, tau_s_);  // (P2)
    for (int j = 0; j < kSlots; ++j) {
      if (slots_[j].ap == kNoAp) continue;
      b_(j, k) *= rho;
      P_(j, k) = rho * rho * P_(j, k) + var[j] * (1.0 - rho * rho);
    }
    if (speed_constraint_) {  // (P3); a standing particle has V_c = 0
      const Vec2 r = xk.head<2>();
      for (const StorageArea& a : map_->storage_areas())
        if (a.Contains(r)) {
          const double vc = a.constrained == ConstrainedVelocity::kVx ? xk(2) : xk(3);
          logw_(k) -= 0.5 * vc * vc / (a.sigma * a.sigma);
          break;
        }
    }
  }
  if (tau_s_ < std::numeric_limits<double>::infinity()) {  // (P2) for the standing particles: time only
    const double rho = WifiShadowingModel::Correlation(0.0, Ts, corr_m_, tau_s_);
    for (int k = 0; k < n_; ++k) {
      if (modes_[k] != kStanding) continue;
      for (int j = 0; j < kSlots; ++j) {
        if (slots_[j].ap == kNoAp) continue;
        b_(j, k) *= rho;
        P_(j, k) = rho * rho * P_(j, k) + var[j] * (1.0 - rho * rho);
      }
    }
  }
  t_motion_ = t;
  if (speed_constraint_ && !map_->storage_areas().empty() && !NormalizeAndResample()) {
    Lost("re-initializing from scans: the speed constraint left no particle weight");
    return Status::Ok();
  }
  return Commit("imu");
}

double PfWifi::standing_probability() const {
  if (status_ != TrackStatus::kTracking || modes_.empty()) return 0;
  double s = 0, all = 0;
  for (int k = 0; k < n_; ++k) {
    const double w = std::exp(logw_(k));
    all += w;
    if (modes_[k] == kStanding) s += w;
  }
  return all > 0 ? s / all : 0;
}

// ---------------------------------------------------------------------------------------
// Measurement (P4)-(P6)

void PfWifi::UpdateReadings(double t, const WifiScan& z) {
  const WifiShadowingModel model = Model();
  WorkBudget::Charge(static_cast<uint64_t>(n_) * (z.readings.size() + 1));
  Eigen::VectorXd loglik = Eigen::VectorXd::Zero(n_);
  Eigen::VectorXd prod = Eigen::VectorXd::Ones(n_);
  for (const WifiReading& rd : z.readings) {
    const int j = SlotFor(rd.ap, t);
    slots_[j].last_t = t;
    const double wv = model.WhiteVar(rd.ap);
    double mean_gamma = 0;
    for (int k = 0; k < n_; ++k) {
      const double nu = rd.rssi_dbm - model.h(rd.ap, x_.col(k).head<2>()) - b_(j, k);
      const double S = P_(j, k) + wv;
      double gamma;
      prod(k) *= RobustLikelihood(nu, S, &gamma);
      if (prod(k) < kFold) {
        loglik(k) += std::log(prod(k));
        prod(k) = 1;
      }
      const double K = P_(j, k) / S;  // (P5)
      const double kn = K * nu;
      b_(j, k) += gamma * kn;
      P_(j, k) = std::max(P_(j, k) - gamma * K * P_(j, k) + gamma * (1 - gamma) * kn * kn, 1e-9);
      mean_gamma += std::exp(logw_(k)) * gamma;
    }
    if (mean_gamma < 0.5) ++outliers_;
  }
  logw_ += loglik + prod.array().log().matrix();
}

double PfWifi::PriorLogLikelihood(const WifiScan& z, const Vec2& p) const {
  const WifiShadowingModel model = Model();
  double l = 0, prod = 1, gamma;
  for (const WifiReading& rd : z.readings) {
    prod *= RobustLikelihood(rd.rssi_dbm - model.h(rd.ap, p), model.WhiteVar(rd.ap) + model.BiasVar(rd.ap), &gamma);
    if (prod < kFold) {
      l += std::log(prod);
      prod = 1;
    }
  }
  return l + std::log(prod);
}

double PfWifi::ElsewhereRatio(const WifiScan& z) const {
  WorkBudget::Charge(static_cast<uint64_t>(n_) * z.readings.size());
  Eigen::VectorXd l(n_);
  for (int k = 0; k < n_; ++k) l(k) = logw_(k) + PriorLogLikelihood(z, x_.col(k).head<2>());
  const double m = l.maxCoeff();
  const double here = m + std::log((l.array() - m).exp().sum());
  if (!std::isfinite(here)) return std::numeric_limits<double>::infinity();
  // No place can fit better than zero residuals: if even that bound passes the test, the
  // lattice is not searched (the usual case for a filter that is where the scans say).
  const WifiShadowingModel model = Model();
  double bound = 0, gamma;
  for (const WifiReading& rd : z.readings)
    bound += std::log(RobustLikelihood(0.0, model.WhiteVar(rd.ap) + model.BiasVar(rd.ap), &gamma));
  if (2.0 * (bound - here) <= kElsewhereChi2) return 2.0 * (bound - here);
  const double pitch = std::max(2.0, lattice_pitch_);
  const int nx = 1 + static_cast<int>(std::floor((lattice_box_[2] - lattice_box_[0]) / pitch));
  const int ny = 1 + static_cast<int>(std::floor((lattice_box_[3] - lattice_box_[1]) / pitch));
  WorkBudget::Charge(static_cast<uint64_t>(nx) * ny * z.readings.size());
  double best = -std::numeric_limits<double>::infinity();
  for (int b = 0; b < ny; ++b)
    for (int a = 0; a < nx; ++a)
      best = std::max(best, PriorLogLikelihood(z, Vec2(lattice_box_[0] + a * pitch, lattice_box_[1] + b * pitch)));
  for (int k = 0; k < n_; ++k) best = std::max(best, l(k) - logw_(k));  // a particle is a place too
  return 2.0 * (best - here);
}

bool PfWifi::NormalizeAndResample() {
  const double m = logw_.maxCoeff();
  if (!std::isfinite(m)) return false;
  const double lse = m + std::log((logw_.array() - m).exp().sum());
  if (!std::isfinite(lse)) return false;
  logw_.array() -= lse;
  const Eigen::ArrayXd w = logw_.array().exp();
  const double ess = 1.0 / w.square().sum();
  if (ess >= kResampleEss * n_) return true;
  // The heading spread before resampling, for the kernel of (P6).
  double cs = 0, sn = 0;
  for (int k = 0; k < n_; ++k) {
    cs += w(k) * std::cos(x_(4, k));
    sn += w(k) * std::sin(x_(4, k));
  }
  const double th = std::atan2(sn, cs);
  double th_var = 0;
  for (int k = 0; k < n_; ++k) th_var += w(k) * std::pow(WrapAngle(x_(4, k) - th), 2);
  // Systematic resampling.
  Particles nx(5, n_);
  Biases nb(kSlots, n_), nP(kSlots, n_);
  std::vector<uint8_t> nm(n_);
  const double step = 1.0 / n_;
  double u = rng_.Uniform() * step, c = w(0);
  int i = 0;
  for (int k = 0; k < n_; ++k, u += step) {
    while (u > c && i < n_ - 1) c += w(++i);
    nx.col(k) = x_.col(i);
    nb.col(k) = b_.col(i);
    nP.col(k) = P_.col(i);
    nm[k] = modes_[i];
  }
  const double h = std::pow(4.0 / (3.0 * n_), 1.0 / 5.0) * std::sqrt(th_var);  // (P6), d = 1
  for (int k = 0; k < n_; ++k) nx(4, k) = WrapAngle(nx(4, k) + h * rng_.Normal());
  x_ = std::move(nx);
  b_ = std::move(nb);
  P_ = std::move(nP);
  modes_ = std::move(nm);
  logw_.setConstant(n_, -std::log(static_cast<double>(n_)));
  return true;
}

std::optional<WifiScan> PfWifi::AddToWindow(double t, const WifiScan& z) {
  size_t keep = 0;
  for (size_t i = 0; i < window_.size(); ++i)
    if (window_t_[i] >= t - kInitWindowS) {
      window_[keep] = window_[i];
      window_t_[keep++] = window_t_[i];
    }
  window_.resize(keep);
  window_t_.resize(keep);
  for (const WifiReading& rd : z.readings) {
    size_t i = 0;
    while (i < window_.size() && window_[i].ap != rd.ap) ++i;
    if (i == window_.size()) {
      window_.push_back(rd);
      window_t_.push_back(t);
    } else {
      window_[i] = rd;
      window_t_[i] = t;
    }
  }
  if (window_.size() < static_cast<size_t>(kMinInitReadings)) return std::nullopt;
  WifiScan all;
  all.readings = window_;
  std::sort(all.readings.begin(), all.readings.end(), [](const WifiReading& a, const WifiReading& b) { return a.ap < b.ap; });
  return all;
}

bool PfWifi::InitFromScan(double t, const WifiScan& z) {
  const double pitch = lattice_pitch_;
  const int nx = 1 + static_cast<int>(std::floor((lattice_box_[2] - lattice_box_[0]) / pitch));
  const int ny = 1 + static_cast<int>(std::floor((lattice_box_[3] - lattice_box_[1]) / pitch));
  WorkBudget::Charge(static_cast<uint64_t>(nx) * ny * z.readings.size() + n_);
  auto loglik0 = [&](const Vec2& p) { return PriorLogLikelihood(z, p); };
  std::vector<double> lat(static_cast<size_t>(nx) * ny);
  double m = -std::numeric_limits<double>::infinity();
  for (int b = 0; b < ny; ++b)
    for (int a = 0; a < nx; ++a) {
      const double l = loglik0(Vec2(lattice_box_[0] + a * pitch, lattice_box_[1] + b * pitch));
      lat[static_cast<size_t>(b) * nx + a] = l;
      m = std::max(m, l);
    }
  if (!std::isfinite(m)) return false;
  double sum = 0;
  for (double l : lat) sum += std::exp(l - m);
  // Systematic draw of n lattice points, each moved within its cell.
  x_.resize(5, n_);
  Eigen::VectorXd lw(n_);
  const double step = sum / n_;
  double u = rng_.Uniform() * step, c = std::exp(lat[0] - m);
  size_t i = 0;
  const double sv0 = std::sqrt(noise_.sigma0_diag(2)), sv1 = std::sqrt(noise_.sigma0_diag(3));
  const double sth = std::sqrt(noise_.sigma0_diag(4));
  for (int k = 0; k < n_; ++k, u += step) {
    while (u > c && i + 1 < lat.size()) c += std::exp(lat[++i] - m);
    const int a = static_cast<int>(i % nx), b = static_cast<int>(i / nx);
    const Vec2 p(lattice_box_[0] + (a + rng_.Uniform() - 0.5) * pitch, lattice_box_[1] + (b + rng_.Uniform() - 0.5) * pitch);
    x_.col(k) << p.x(), p.y(), sv0 * rng_.Normal(), sv1 * rng_.Normal(), WrapAngle(sth * rng_.Normal());
    lw(k) = loglik0(p) - lat[i];  // target over proposal
  }
  Start(t, "tracking (initialized from Wi-Fi scans)");
  // The scan's bias update (P5); its weights are lw (the likelihood is in the proposal).
  UpdateReadings(t, z);
  logw_ = lw;
  return NormalizeAndResample() && Commit("initialization from a scan").ok();
}

Status PfWifi::Correct(double t, const WifiScan& z) {
  LOCD_RETURN_IF_ERROR(EkfWifi::ValidateScan(*map_, z));
  if (status_ != TrackStatus::kTracking) {
      const std::optional<WifiScan> all = AddToWindow(t, z);
    if (!all) return Status::Ok();
    if (InitFromScan(t, *all)) {
      window_.clear();
      window_t_.clear();
    } else if (status_ == TrackStatus::kTracking) {
      Lost("re-initializing from scans: the particles drawn from the scans carry no weight");
    }
    return Status::Ok();
  }
  if (z.readings.empty()) return Status::Ok();
  const double lr = z.readings.size() >= static_cast<size_t>(kMinInitReadings) ? ElsewhereRatio(z) : 0.0;
  UpdateReadings(t, z);
  if (!NormalizeAndResample()) {
    Lost("re-initializing from scans: no particle explains the readings (all weights vanished)");
    return Status::Ok();
  }
  lost_scans_ = lr > kElsewhereChi2 ? lost_scans_ + 1 : 0;
  if (lost_scans_ >= kLostScans) {
    Lost("re-initializing from scans: " + std::to_string(kLostScans) +
         " scans in a row fit a place away from the particles far better (likelihood-ratio test)");
    return Status::Ok();
  }
  return Commit("wifi scan");
}

Status PfWifi::Correct(double t, const PoseFix& z) {
  LOCD_RETURN_IF_ERROR(ValidatePoseFix(z));
  Mat3 R = PoseFixModel::R3(z);
  if (status_ != TrackStatus::kTracking) {
    if (!z.has_theta) R(2, 2) = noise_.sigma0_diag(4);
    return DrawPose(t, Vec3(z.x, z.y, z.has_theta ? z.theta : 0.0), R, "tracking (started from a pose fix)");
  }
  const Mat3 L = PoseFixModel::Factor(z);
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  Eigen::VectorXd lw = logw_;
  for (int k = 0; k < n_; ++k) lw(k) += PoseFixModel::LogLikelihoodAt(z, L, x_(0, k), x_(1, k), x_(4, k));
  const double m = lw.maxCoeff();
  double ess = 0;
  if (std::isfinite(m)) {
    const Eigen::ArrayXd w = (lw.array() - m).exp();
    ess = w.sum() * w.sum() / w.square().sum();
  }
  if (ess >= kMinFixEss) {
    logw_ = lw;
    NormalizeAndResample();  // on failure (weights not finite) Commit reports it
    return Commit("pose fix");
  }
  // The particles cannot represent the product: fuse their Gaussian moments with the fix.
  Eigen::Matrix<double, 3, 1> x3 = moments_.pose;
  const Mat3 P3 = moments_.cov + Mat3::Identity() * 1e-9;
  auto fused = PoseFixModel::Update<3>(x3, P3, PoseIndices{0, 1, 2}, z);
  if (!fused.ok()) return Commit("pose fix");
  return DrawPose(t, fused->x, fused->P, "tracking (re-drawn around a precise pose fix)");
}

Status PfWifi::DrawPose(double t, const Vec3& pose, const Mat3& cov, std::string reason) {
  Eigen::LLT<Mat3> llt(0.5 * (cov + cov.transpose()));
  if (llt.info() != Eigen::Success) return Status::InvalidArgument("pf_wifi: pose covariance is not positive definite");
  const Mat3 L = llt.matrixL();
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  x_.resize(5, n_);
  const double sv0 = std::sqrt(noise_.sigma0_diag(2)), sv1 = std::sqrt(noise_.sigma0_diag(3));
  Vec2 mean = Vec2::Zero();
  double cs = 0, sn = 0;
  for (int k = 0; k < n_; ++k) {
    const Vec3 n(rng_.Normal(), rng_.Normal(), rng_.Normal());
    const Vec3 d = L * n;
    x_.col(k) << pose.x() + d.x(), pose.y() + d.y(), sv0 * rng_.Normal(), sv1 * rng_.Normal(), WrapAngle(pose.z() + d.z());
    mean += x_.col(k).head<2>();
    cs += std::cos(d.z());
    sn += std::sin(d.z());
  }
  // The sample's mean exactly on the pose (position and circular heading mean).
  const Vec2 shift = pose.head<2>() - mean / n_;
  const double turn = -std::atan2(sn, cs);
  for (int k = 0; k < n_; ++k) {
    x_.col(k).head<2>() += shift;
    x_(4, k) = WrapAngle(x_(4, k) + turn);
  }
  const Vec3 pose_w(pose.x(), pose.y(), WrapAngle(pose.z()));
  Start(t, std::move(reason));
  const Status st = Commit("pose");
  if (st.ok()) moments_.pose = pose_w;  // exactly, not up to the rounding of the mean
  return st;
}

Status PfWifi::DoSetPose(double t, const Vec3& pose, const Mat3& cov) {
  return DrawPose(t, pose, cov, "pose set manually");
}

// ---------------------------------------------------------------------------------------
// Estimate

Status PfWifi::Moments(Estimate* out) const {
  const Eigen::ArrayXd w = logw_.array().exp();
  const double ws = w.sum();
  if (!(ws > 0) || !std::isfinite(ws)) return Status::Internal("particle weights vanished");
  double cs = 0, sn = 0;
  Vec2 r = Vec2::Zero(), v = Vec2::Zero();
  for (int k = 0; k < n_; ++k) {
    r += w(k) * x_.col(k).head<2>();
    v += w(k) * x_.col(k).segment<2>(2);
    cs += w(k) * std::cos(x_(4, k));
    sn += w(k) * std::sin(x_(4, k));
  }
  r /= ws;
  v /= ws;
  const double th = std::atan2(sn, cs);
  Mat3 C = Mat3::Zero();
  Mat2 Cv = Mat2::Zero();
  for (int k = 0; k < n_; ++k) {
    const Vec3 d(x_(0, k) - r.x(), x_(1, k) - r.y(), WrapAngle(x_(4, k) - th));
    C += (w(k) / ws) * d * d.transpose();
    const Vec2 dv = x_.col(k).segment<2>(2) - v;
    Cv += (w(k) / ws) * dv * dv.transpose();
  }
  C = 0.5 * (C + C.transpose());
  Cv = 0.5 * (Cv + Cv.transpose());
  if (!r.allFinite() || !v.allFinite() || !std::isfinite(th)) return Status::Internal("particle mean is not finite");
  // Positive semi-definite (a single particle, or identical copies, have a zero spread).
  LOCD_RETURN_IF_ERROR(CheckCovariance(Mat3(C + Mat3::Identity() * 1e-12)).WithPrefix("pose"));
  LOCD_RETURN_IF_ERROR(CheckCovariance(Mat2(Cv + Mat2::Identity() * 1e-12)).WithPrefix("velocity"));
  out->pose = Vec3(r.x(), r.y(), WrapAngle(th));
  out->cov = C;
  out->has_velocity = true;
  out->velocity = v;
  out->velocity_cov = Cv;
  return Status::Ok();
}

Status PfWifi::Commit(std::string_view what) {
  Estimate e;
  const Status st = Moments(&e);
  if (st.ok()) {
    moments_ = e;
    return st;
  }
  Lost("diverged (" + std::string(what) + ": " + st.message() + "); re-initializing from scans");
  return Status::Internal("pf_wifi: " + std::string(what) + ": " + st.message());
}

Estimate PfWifi::estimate() const {
  Estimate e = moments_;
  e.t = std::isfinite(last_time()) ? last_time() : 0.0;
  e.status = status_;
  e.reason = reason_;
  if (status_ == TrackStatus::kInitializing) {
    e.pose.setZero();
    e.cov.setZero();
    e.has_velocity = false;
    e.velocity.setZero();
    e.velocity_cov.setZero();
  }
  return e;
}

// ---------------------------------------------------------------------------------------
// Snapshots. Record: n (u32), status (u8), reason (str), rng (4 u64), kSlots x {ap u32
// (0xffffffff: empty), last_t f64}, lost_scans (u32), t_motion, outliers (i64); while
// the reported estimate (pose 3, cov 9, has_velocity, velocity 2, velocity cov 4), the
// initialization window (u32 count <= APs, then {ap u32, rssi f64, t f64}); while
// tracking: x (5 n f64, column-major), log w (n), b (kSlots n), P (kSlots n), from version 4
// the modes (n u8: 0 walking, 1 standing; a version 3 record loads as all walking).

void PfWifi::DoSaveState(ByteWriter& w) const {
  w.U32(static_cast<uint32_t>(n_));
  WriteTrackStatus(w, status_);
  w.Str(reason_);
  for (uint64_t v : rng_.state()) w.U64(v);
  for (const Slot& s : slots_) {
    w.U32(s.ap);
    w.F64(s.last_t);
  }
  w.U32(static_cast<uint32_t>(lost_scans_));
  w.F64(t_motion_);
  w.I64(static_cast<int64_t>(outliers_));
  w.Mat(moments_.pose);
  w.Mat(moments_.cov);
  w.Bool(moments_.has_velocity);
  w.Mat(moments_.velocity);
  w.Mat(moments_.velocity_cov);
  w.U32(static_cast<uint32_t>(window_.size()));
  for (size_t i = 0; i < window_.size(); ++i) {
    w.U32(window_[i].ap);
    w.F64(window_[i].rssi_dbm);
    w.F64(window_t_[i]);
  }
  if (status_ != TrackStatus::kTracking) return;
  w.F64Array(x_.data(), static_cast<size_t>(x_.size()));
  w.F64Array(logw_.data(), static_cast<size_t>(logw_.size()));
  w.F64Array(b_.data(), static_cast<size_t>(b_.size()));
  w.F64Array(P_.data(), static_cast<size_t>(P_.size()));
  for (uint8_t m : modes_) w.U8(m);
}

Status PfWifi::DoLoadState(ByteReader& r) {
  uint32_t n = 0;
  if (!r.U32(&n)) return r.status();
  if (n != static_cast<uint32_t>(n_))
    return Status::InvalidArgument("state has " + std::to_string(n) + " particles, this filter has " +
                                   std::to_string(n_) + " (filter.particles)");
  ReadTrackStatus(r, &status_);
  r.Str(&reason_);
  PfRandom::State rng{};
  for (uint64_t& v : rng) r.U64(&v);
  if (r.ok() && !rng_.SetState(rng)) r.Fail("rng: all-zero engine state");
  for (int j = 0; j < kSlots && r.ok(); ++j) {
    uint32_t ap = kNoAp;
    if (!r.U32(&ap)) break;
    if (ap != kNoAp && ap >= map_->access_points().size())
      return Status::InvalidArgument("bias slot " + std::to_string(j) + ": access point index out of range");
    slots_[j].ap = ap;
    ReadTime(r, &slots_[j].last_t, "bias slot time");
  }
  ReadSmallInt(r, kLostScans, &lost_scans_, "lost scans");
  ReadTime(r, &t_motion_, "motion time");
  int64_t outliers = 0;
  ReadCounter(r, &outliers, "outlier readings");
  outliers_ = static_cast<uint64_t>(outliers);
  ReadFinite(r, &moments_.pose, "estimate pose");
  ReadFinite(r, &moments_.cov, "estimate covariance");
  r.Bool(&moments_.has_velocity);
  ReadFinite(r, &moments_.velocity, "estimate velocity");
  ReadFinite(r, &moments_.velocity_cov, "estimate velocity covariance");
  uint32_t nw = 0;
  if (!r.Count(&nw, static_cast<uint32_t>(map_->access_points().size()), 20, "initialization window")) return r.status();
  window_.assign(nw, WifiReading{});
  window_t_.assign(nw, 0.0);
  for (uint32_t i = 0; i < nw && r.ok(); ++i) {
    ReadIndex(r, map_->access_points().size(), &window_[i].ap, "initialization window access point");
    ReadFinite(r, &window_[i].rssi_dbm, "initialization window rssi");
    ReadFinite(r, &window_t_[i], "initialization window time");
  }
  if (!r.ok()) return r.status();
  if (status_ != TrackStatus::kTracking) {
    x_.resize(5, 0);
    logw_.resize(0);
    b_.resize(kSlots, 0);
    P_.resize(kSlots, 0);
    modes_.clear();
    return Status::Ok();
  }
  x_.resize(5, n_);
  logw_.resize(n_);
  b_.resize(kSlots, n_);
  P_.resize(kSlots, n_);
  if (!r.F64Array(x_.data(), static_cast<size_t>(x_.size())) || !r.F64Array(logw_.data(), n_) ||
      !r.F64Array(b_.data(), static_cast<size_t>(b_.size())) || !r.F64Array(P_.data(), static_cast<size_t>(P_.size())))
    return r.status();
  if (!x_.allFinite() || !b_.allFinite() || !P_.allFinite())
    return Status::InvalidArgument("particles: not finite");
  if (!(logw_.array() <= 1e-9).all() || !logw_.allFinite())
    return Status::InvalidArgument("particle weights: not finite log weights <= 0");
  if (!(P_.array() > 0).all()) return Status::InvalidArgument("bias variances: not positive");
  modes_.assign(n_, kWalking);  // version 3 had no modes: paper 2's walking model throughout
  if (loading_version() >= 4) {
    for (int k = 0; k < n_ && r.ok(); ++k) {
      r.U8(&modes_[k]);
      if (r.ok() && modes_[k] != kWalking && modes_[k] != kStanding)
        r.Fail("particle mode: not 0 (walking) or 1 (standing)");
    }
    if (!r.ok()) return r.status();
    for (int k = 0; k < n_; ++k)
      if (modes_[k] == kStanding && (x_(2, k) != 0 || x_(3, k) != 0))
        return Status::InvalidArgument("particles: a standing particle with a velocity");
  }
  return Status::Ok();
}

Status PfWifi::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(PfWifi), loaded));
  *this = std::move(static_cast<PfWifi&>(loaded));
  return Status::Ok();
}

}  // namespace locd
