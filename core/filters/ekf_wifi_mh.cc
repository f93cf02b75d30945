#include "core/filters/ekf_wifi_mh.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

#include "core/common/byte_io.h"
#include "core/filters/state_io.h"

namespace locd {
namespace {

using State = EkfWifi::State;
using StateCov = EkfWifi::StateCov;


}  // namespace

StatusOr<std::unique_ptr<Estimator>> EkfWifiMh::Create(std::shared_ptr<const SiteMap> map,
                                                       const DeviceConfig& cfg) {
  EkfWifi::Options o;
  o.speed_constraint = cfg.filter.speed_constraint;
  o.gate_chi2 = cfg.filter.wifi_gate_chi2.value_or(0.0);
  return Create(std::move(map), cfg, o);
}

StatusOr<std::unique_ptr<Estimator>> EkfWifiMh::Create(std::shared_ptr<const SiteMap> map,
                                                       const DeviceConfig& cfg, EkfWifi::Options opts) {
  opts.kind = "ekf_wifi_mh";
  LOCD_ASSIGN_OR_RETURN(std::unique_ptr<Estimator> e, EkfWifi::Create(std::move(map), cfg, opts));
  std::unique_ptr<EkfWifi> f(static_cast<EkfWifi*>(e.release()));
  return std::unique_ptr<Estimator>(new EkfWifiMh(std::move(f)));
}

EkfWifiMh::EkfWifiMh(std::unique_ptr<EkfWifi> first) { comps_.push_back({std::move(first), 0.0}); }

EkfWifiMh::EkfWifiMh(const EkfWifiMh& o) : Estimator(o) {
  comps_.reserve(o.comps_.size());
  for (const Component& c : o.comps_) comps_.push_back({CloneAs(*c.f), c.logw});
}

std::unique_ptr<Estimator> EkfWifiMh::Clone() const { return std::unique_ptr<Estimator>(new EkfWifiMh(*this)); }

size_t EkfWifiMh::MemoryBytes() const {
  size_t b = sizeof(*this) + comps_.capacity() * sizeof(Component);
  for (const Component& c : comps_) b += c.f->MemoryBytes();
  return b;
}

std::vector<double> EkfWifiMh::weights() const { return BankWeights(comps_); }

void EkfWifiMh::Normalize() { NormalizeLogWeights(&comps_); }  // the best has log weight 0

// ---------------------------------------------------------------------------------------
// Mixture moments (circular mean for θ).

namespace {

struct Moments {
  State x;
  StateCov Sigma;
  double heading_spread;  // circular std of the component means, rad
};

Moments Mix(const std::vector<const EkfWifi*>& fs, const std::vector<double>& w) {
  double C = 0, S = 0;
  std::vector<State> xs(fs.size());
  std::vector<StateCov> Ss(fs.size());
  for (size_t j = 0; j < fs.size(); ++j) {
    xs[j] = fs[j]->state();
    Ss[j] = fs[j]->covariance();
    C += w[j] * std::cos(xs[j](4));
    S += w[j] * std::sin(xs[j](4));
  }
  const double theta_bar = std::atan2(S, C);
  const double Rbar = std::min(1.0, std::hypot(C, S));
  Moments m;
  m.heading_spread = Rbar > 0 ? std::sqrt(std::max(0.0, -2.0 * std::log(Rbar))) : INFINITY;
  // Means with θ expressed around theta_bar.
  m.x.setZero();
  for (size_t j = 0; j < fs.size(); ++j) {
    xs[j](4) = theta_bar + WrapAngle(xs[j](4) - theta_bar);
    m.x += w[j] * xs[j];
  }
  m.Sigma.setZero();
  for (size_t j = 0; j < fs.size(); ++j) {
    const State d = xs[j] - m.x;
    m.Sigma += w[j] * (Ss[j] + d * d.transpose());
  }
  m.Sigma = (0.5 * (m.Sigma + m.Sigma.transpose())).eval();
  m.x(4) = WrapAngle(m.x(4));
  return m;
}

}  // namespace

// ---------------------------------------------------------------------------------------
// Split, prune, merge

void EkfWifiMh::MaybeSplit() {
  if (comps_.size() != 1) return;
  const EkfWifi& f = *comps_[0].f;
  if (f.status() != TrackStatus::kTracking) return;
  const StateCov S = f.covariance();
  const double var = S(4, 4);
  if (!(var > kSplitStd * kSplitStd)) return;
  const State x = f.state();
  // Condition on θ: x_rest | θ = x_rest + k (θ - θ̂), Σ_rest|θ = Σ - s s^T / Σ(θ,θ), k = s / Σ(θ,θ).
  const State s = S.col(4);
  const State k = s / var;
  const StateCov S_cond = S - s * s.transpose() / var;
  const double var_c = kComponentStd * kComponentStd;
  StateCov S_j = S_cond + var_c * (k * k.transpose());  // component covariance, θ std 15°
  S_j = (0.5 * (S_j + S_j.transpose())).eval();
  std::vector<Component> split;
  split.reserve(kHypotheses);
  for (int j = 0; j < kHypotheses; ++j) {
    const double delta = WrapAngle(2.0 * std::numbers::pi * j / kHypotheses);
    State x_j = x + k * delta;
    x_j(4) = WrapAngle(x(4) + delta);
    std::unique_ptr<EkfWifi> c = CloneAs(f);
    if (!c->SetState(x_j, S_j).ok()) return;  // keep the single filter
    split.push_back({std::move(c), -0.5 * delta * delta / var});
  }
  comps_ = std::move(split);
  Normalize();
}

void EkfWifiMh::PruneAndMerge() {
  if (comps_.size() <= 1) return;
  Normalize();
  std::vector<double> w = weights();
  // Prune.
  std::vector<Component> kept;
  std::vector<double> kw;
  for (size_t j = 0; j < comps_.size(); ++j)
    if (w[j] >= kPruneWeight) {
      kept.push_back(std::move(comps_[j]));
      kw.push_back(w[j]);
    }
  comps_ = std::move(kept);
  double sum = 0;
  for (double v : kw) sum += v;
  for (double& v : kw) v /= sum;
  const size_t best = std::max_element(kw.begin(), kw.end()) - kw.begin();
  if (comps_.size() == 1 || kw[best] > kCollapseWeight) {
    Component c = std::move(comps_[best]);
    comps_.clear();
    comps_.push_back(std::move(c));
    comps_[0].logw = 0;
    return;
  }
  // Merge when the hypotheses agree on the heading.
  std::vector<const EkfWifi*> fs;
  for (const Component& c : comps_) fs.push_back(c.f.get());
  const Moments m = Mix(fs, kw);
  if (m.heading_spread < kMergeStd && comps_[best].f->SetState(m.x, m.Sigma).ok()) {
    Component c = std::move(comps_[best]);
    comps_.clear();
    comps_.push_back(std::move(c));
    comps_[0].logw = 0;
  }
}

// ---------------------------------------------------------------------------------------
// Events

Status EkfWifiMh::ApplyToAll(const ResolvedEvent& e) {
  const size_t n = comps_.size();
  std::vector<double> dll(n, 0.0);
  std::vector<bool> failed(n, false);
  Status internal;
  for (size_t j = 0; j < n; ++j) {
    EkfWifi& f = *comps_[j].f;
    const bool was_tracking = f.status() == TrackStatus::kTracking;
    const double before = f.log_likelihood();
    Status st = f.Apply(e);
    if (!st.ok()) {
      // Input errors do not depend on the state: the first component reports them before any
      // other component is touched.
      if (j == 0 && st.code() != StatusCode::kInternal) return st;
      failed[j] = true;
      if (internal.ok()) internal = st;
      continue;
    }
    if (was_tracking && f.status() == TrackStatus::kTracking) dll[j] = f.log_likelihood() - before;
  }
  size_t alive = 0;
  for (size_t j = 0; j < n; ++j) alive += failed[j] ? 0 : 1;
  if (alive == 0) {
    // Every hypothesis failed (each kept its previous state and is diverged): keep the most
    // likely one, which re-initializes like EkfWifi.
    size_t best = 0;
    for (size_t j = 1; j < n; ++j)
      if (comps_[j].logw > comps_[best].logw) best = j;
    Component c = std::move(comps_[best]);
    comps_.clear();
    comps_.push_back(std::move(c));
    comps_[0].logw = 0;
    return internal;
  }
  std::vector<Component> next;
  next.reserve(alive);
  for (size_t j = 0; j < n; ++j) {
    if (failed[j]) continue;
    comps_[j].logw += dll[j];
    next.push_back(std::move(comps_[j]));
  }
  comps_ = std::move(next);
  PruneAndMerge();
  MaybeSplit();
  return Status::Ok();
}

Status EkfWifiMh::Predict(double t, double dt, const ImuIncrement& u) { return ApplyToAll({t, u}); }

Status EkfWifiMh::Correct(double t, const WifiScan& z) { return ApplyToAll({t, z}); }
// Each hypothesis fuses the fix (EkfWifi::Correct) and gains its log-likelihood: a fix with a
// heading reweights the heading hypotheses at once.
Status EkfWifiMh::Correct(double t, const PoseFix& z) { return ApplyToAll({t, z}); }

Status EkfWifiMh::DoSetPose(double t, const Vec3& pose, const Mat3& cov) {
  std::unique_ptr<EkfWifi> f = CloneAs(*comps_[0].f);
  LOCD_RETURN_IF_ERROR(f->SetPose(t, pose, cov));
  comps_.clear();
  comps_.push_back({std::move(f), 0.0});
  MaybeSplit();
  return Status::Ok();
}

void EkfWifiMh::DoReset() {
  comps_.resize(1);
  comps_[0].f->Reset();
  comps_[0].logw = 0;
}

// ---------------------------------------------------------------------------------------
// Snapshots. Record: u32 n (1..kHypotheses), then per hypothesis its log weight (f64) and
// its EkfWifi's state record (str, Estimator::SaveState).

void EkfWifiMh::DoSaveState(ByteWriter& w) const { SaveHypotheses(w, comps_); }

Status EkfWifiMh::DoLoadState(ByteReader& r) {
  std::vector<Component> comps;
  LOCD_RETURN_IF_ERROR(LoadHypotheses(r, kHypotheses, *comps_[0].f, &comps));
  comps_ = std::move(comps);
  return Status::Ok();
}

Status EkfWifiMh::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(EkfWifiMh), loaded));
  *this = std::move(static_cast<EkfWifiMh&>(loaded));
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Output

Estimate EkfWifiMh::estimate() const {
  if (comps_.size() == 1) return comps_[0].f->estimate();
  const std::vector<double> w = weights();
  std::vector<const EkfWifi*> fs;
  for (const Component& c : comps_) fs.push_back(c.f.get());
  const Moments m = Mix(fs, w);
  Estimate e = comps_[0].f->estimate();  // time, status
  e.pose = Vec3(m.x(0), m.x(1), m.x(4));
  constexpr int idx[3] = {0, 1, 4};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) e.cov(i, j) = m.Sigma(idx[i], idx[j]);
  e.velocity = Vec2(m.x(2), m.x(3));
  e.velocity_cov = m.Sigma.block<2, 2>(2, 2);
  e.status = TrackStatus::kTracking;
  e.reason = std::to_string(comps_.size()) + " heading hypotheses (best weight " +
             std::to_string(*std::max_element(w.begin(), w.end())) + ")";
  return e;
}

uint64_t EkfWifiMh::gated_readings() const {
  uint64_t g = 0;
  for (const Component& c : comps_) g = std::max(g, c.f->gated_readings());
  return g;
}

}  // namespace locd
