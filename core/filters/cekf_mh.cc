#include "core/filters/cekf_mh.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <type_traits>
#include <variant>

#include "core/common/byte_io.h"
#include "core/filters/rfid_common.h"
#include "core/filters/state_io.h"
#include "core/models/detection_region.h"
#include "core/models/pose_fix_model.h"

namespace locd {
namespace {

struct Moments {
  Vec3 x = Vec3::Zero();
  Mat3 P = Mat3::Zero();
  double heading_spread = 0;  // circular std of the component means, rad
};

// Mixture moments: circular mean for theta, then mean and covariance with every component's
// theta expressed around it (sum_j w_j (P_j + (x_j - x)(x_j - x)^T)); only the heading spread
// if `spread_only` (x, P zero).
Moments Mix(const Vec3* const* xs_in, const Mat3* const* Ps, const std::vector<double>& w, bool spread_only = false) {
  const size_t n = w.size();
  double C = 0, S = 0;
  for (size_t j = 0; j < n; ++j) {
    C += w[j] * std::cos(xs_in[j]->z());
    S += w[j] * std::sin(xs_in[j]->z());
  }
  const double theta_bar = std::atan2(S, C);
  const double Rbar = std::min(1.0, std::hypot(C, S));
  Moments m;
  m.heading_spread = Rbar > 0 ? std::sqrt(std::max(0.0, -2.0 * std::log(Rbar))) : INFINITY;
  if (spread_only) return m;
  Vec3 xs[CekfMh::kHypotheses];
  for (size_t j = 0; j < n; ++j) {
    xs[j] = *xs_in[j];
    xs[j].z() = theta_bar + WrapAngle(xs[j].z() - theta_bar);
    m.x += w[j] * xs[j];
  }
  for (size_t j = 0; j < n; ++j) {
    const Vec3 d = xs[j] - m.x;
    m.P += w[j] * (*Ps[j] + d * d.transpose());
  }
  m.P = (0.5 * (m.P + m.P.transpose())).eval();
  m.x.z() = WrapAngle(m.x.z());
  return m;
}

}  // namespace

StatusOr<std::unique_ptr<Estimator>> CekfMh::Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg) {
  LOCD_ASSIGN_OR_RETURN(std::unique_ptr<Estimator> e, CekfHt::CreateOncePerPass(map, cfg));
  LOCD_ASSIGN_OR_RETURN(const DetectionRegion region, DetectionRegion::Create(cfg.reader));
  const size_t num_tags = map->tags().size();
  std::unique_ptr<CekfHt> f(static_cast<CekfHt*>(e.release()));
  const double lever = std::hypot(region.antenna().x, region.antenna().y);
  return std::unique_ptr<Estimator>(
      new CekfMh(std::move(f), 2.0 * region.BoundingRadius(), lever, num_tags, region.BoundingRadius() / kResplitDistance));
}

CekfMh::CekfMh(std::unique_ptr<CekfHt> first, double diameter, double lever, size_t num_tags, double resplit_std)
    : diameter_(diameter), lever_(lever), num_tags_(num_tags), resplit_std_(resplit_std) {
  comps_.reserve(kHypotheses);
  comps_.push_back({std::move(first), 0.0});
}

CekfMh::CekfMh(const CekfMh& o)
    : Estimator(o),
      diameter_(o.diameter_),
      lever_(o.lever_),
      num_tags_(o.num_tags_),
      resplit_std_(o.resplit_std_),
      lean_allowed_(o.lean_allowed_),
      lead_(o.lead_ ? CloneAs(*o.lead_) : nullptr),
      heads_(o.heads_),
      travel_(o.travel_),
      prev_tags_(o.prev_tags_) {
  comps_.reserve(kHypotheses);
  for (const Component& c : o.comps_) comps_.push_back({CloneAs(*c.f), c.logw});
}

std::unique_ptr<Estimator> CekfMh::Clone() const { return std::unique_ptr<Estimator>(new CekfMh(*this)); }

// Everything this instance owns: itself, its vectors' capacity, every full filter, the lead
// (its configuration, global localization and pass bookkeeping, counted once) and the heads.
// Not counted: the site map, shared with the catalog.
size_t CekfMh::MemoryBytes() const {
  size_t b = sizeof(*this) + comps_.capacity() * sizeof(Component) + heads_.capacity() * sizeof(LeanHypothesis) +
             (near_.capacity() + prev_tags_.capacity()) * sizeof(TagIndex);
  for (const Component& c : comps_) b += c.f->MemoryBytes();
  if (lead_) b += lead_->MemoryBytes();
  return b;
}

std::vector<double> CekfMh::weights() const { return lean() ? BankWeights(heads_) : BankWeights(comps_); }

std::vector<Vec3> CekfMh::means() const {
  std::vector<Vec3> v;
  for (size_t j = 0; j < size(); ++j) v.push_back(MeanOf(j));
  return v;
}

std::vector<Mat3> CekfMh::covariances() const {
  std::vector<Mat3> v;
  for (size_t j = 0; j < size(); ++j) v.push_back(CovOf(j));
  return v;
}

void CekfMh::InjectNumericalFailureForTest() {
  if (lean()) lead_->InjectNumericalFailureForTest();  // the heads' next commit (HealthCheck)
  for (Component& c : comps_) c.f->InjectNumericalFailureForTest();
}

void CekfMh::Normalize() { lean() ? NormalizeLogWeights(&heads_) : NormalizeLogWeights(&comps_); }

void CekfMh::Views(const Vec3** xs, const Mat3** Ps) const {
  for (size_t j = 0; j < size(); ++j) {
    xs[j] = &MeanOf(j);
    Ps[j] = &CovOf(j);
  }
}

// ---------------------------------------------------------------------------------------
// Shapes (header: full and lean).

std::unique_ptr<CekfHt> CekfMh::FilterOf(size_t j) const {
  return lean() ? lead_->WithHead(heads_[j].head) : CloneAs(*comps_[j].f);
}

void CekfMh::SetSingle(std::unique_ptr<CekfHt> f) {
  comps_.clear();
  comps_.push_back({std::move(f), 0.0});
  lead_.reset();
  heads_ = std::vector<LeanHypothesis>();
}

void CekfMh::Materialize() {
  comps_.clear();
  for (const LeanHypothesis& h : heads_) comps_.push_back({lead_->WithHead(h.head), h.logw});
  lead_.reset();
  heads_ = std::vector<LeanHypothesis>();
}

void CekfMh::MakeLeanIfLockstep() {
  if (lean() || comps_.size() < 2 || !lean_allowed_) return;
  // Hypothesis j shares everything but its head with hypothesis 0 iff hypothesis 0 with j's
  // head has j's complete state record.
  std::string a, b;
  for (const Component& c : comps_) {
    if (!c.f->tracking_consistently()) return;
    a.clear();
    b.clear();
    c.f->SaveState(&a);
    comps_[0].f->WithHead(c.f->head())->SaveState(&b);
    if (a != b) return;
  }
  std::vector<LeanHypothesis> heads;
  heads.reserve(kHypotheses);
  for (const Component& c : comps_) heads.push_back({c.f->head(), c.logw});
  lead_ = std::move(comps_[0].f);
  comps_.clear();
  heads_ = std::move(heads);
}

void CekfMh::KeepOnly(size_t j) {
  if (lean()) return SetSingle(lead_->WithHead(heads_[j].head));
  Component c = std::move(comps_[j]);
  comps_.clear();
  comps_.push_back(std::move(c));
  comps_[0].logw = 0;
}

// ---------------------------------------------------------------------------------------
// Split, prune, merge (docs/estimators.md, "Heading-hypothesis bank (cekf_mh)").

void CekfMh::MaybeSplit() {
  if (lean() || comps_.size() != 1) return;
  const CekfHt& f = *comps_[0].f;
  if (!f.tracking_consistently()) return;
  const Mat3 P = f.covariance();
  const double var = P(2, 2);
  if (!(var > kMinSplitStd * kMinSplitStd)) return;
  const double sigma = std::sqrt(var);
  const double delta = 2.0 * sigma / kSide;  // lattice covers +-2 sigma
  const double sigma_c = 0.5 * delta;
  const double var_c = sigma_c * sigma_c;
  const double var_lattice = var - var_c;
  const Vec3 x = f.state();
  // Conditioning on theta: x | theta = x + k (theta - theta^), P | theta = P - s s^T / var,
  // k = s / var; a component with heading std sigma_c: P_c = P|theta + var_c k k^T.
  const Vec3 s = P.col(2);
  const Vec3 k = s / var;
  Mat3 Pc = P - s * s.transpose() / var + var_c * (k * k.transpose());
  Pc = (0.5 * (Pc + Pc.transpose())).eval();
  // Every hypothesis is f with another pose and covariance (ReplaceState): lean shape, f leads.
  const CekfHt::Head h0 = f.head();
  std::vector<LeanHypothesis> split;
  split.reserve(kHypotheses);
  for (int j = -kSide; j <= kSide; ++j) {
    const double d = j * delta;
    Vec3 xj = x + k * d;
    xj.z() = WrapAngle(x.z() + d);
    LeanHypothesis c{h0, -0.5 * d * d / var_lattice};
    if (!RfidKalmanFilter::Replaced(xj, Pc, &c.head.x, &c.head.P).ok()) return;  // keep the single filter
    split.push_back(c);
  }
  lead_ = std::move(comps_[0].f);
  comps_.clear();
  heads_ = std::move(split);
  Normalize();
  if (!lean_allowed_) Materialize();
}

void CekfMh::PruneAndMerge() {
  if (size() <= 1) return;
  Normalize();
  const std::vector<double> w = weights();
  std::vector<double> kw;
  auto prune = [&](auto* bank) {
    if (std::all_of(w.begin(), w.end(), [](double v) { return v >= kPruneWeight; })) {
      kw = w;  // nothing to prune
      return;
    }
    std::remove_reference_t<decltype(*bank)> kept;
    kept.reserve(kHypotheses);
    for (size_t j = 0; j < bank->size(); ++j)
      if (w[j] >= kPruneWeight) {
        kept.push_back(std::move((*bank)[j]));
        kw.push_back(w[j]);
      }
    *bank = std::move(kept);
  };
  if (lean())
    prune(&heads_);
  else
    prune(&comps_);
  double sum = 0;
  for (double v : kw) sum += v;
  for (double& v : kw) v /= sum;
  const size_t best = std::max_element(kw.begin(), kw.end()) - kw.begin();
  if (size() == 1 || kw[best] > kCollapseWeight) return KeepOnly(best);
  const Vec3* xs[kHypotheses];
  const Mat3* Ps[kHypotheses];
  Views(xs, Ps);
  if (!(Mix(xs, Ps, kw, true).heading_spread < kMergeStd)) return;
  const Moments m = Mix(xs, Ps, kw);
  std::unique_ptr<CekfHt> f = FilterOf(best);
  if (f->ReplaceState(m.x, m.P).ok()) SetSingle(std::move(f));
}

void CekfMh::AfterEvent(bool single_started) {
  PruneAndMerge();
  // Split after a (re)initialization, or when the single filter's heading std has grown
  // beyond resplit_std_ (real odometry on turns).
  if (single_started || (size() == 1 && comps_[0].f->tracking_consistently() &&
                         comps_[0].f->covariance()(2, 2) > resplit_std_ * resplit_std_))
    MaybeSplit();
}

// ---------------------------------------------------------------------------------------
// Events

Status CekfMh::ApplyToAll(const ResolvedEvent& e, const RfidScan* z, const PoseFix* fix) {
  return lean() ? ApplyLean(e, z, fix) : ApplyFull(e, z, fix);
}

// Every hypothesis tracks consistently here (the bank is split only from a filter that does and
// keeps no other). ApplyFull's outcome when none fails and all still track consistently: each
// weight times its likelihood, nothing dropped, no (re)initialization.
Status CekfMh::ApplyLean(const ResolvedEvent& e, const RfidScan* z, const PoseFix* fix) {
  const size_t n = heads_.size();
  const OdometryIncrement* u = std::get_if<OdometryIncrement>(&e.payload);
  if (u) LOCD_RETURN_IF_ERROR(ValidateIncrement(*u));  // as the first hypothesis would
  const double kappa = std::min(1.0, travel_ / diameter_);
  double dll[kHypotheses] = {};
  CekfHt::Head* h[kHypotheses];
  for (size_t j = 0; j < n; ++j) {
    h[j] = &heads_[j].head;
    // Predictive likelihood at the prior.
    if (z) dll[j] = lead_->ReadLogLikelihood(h[j]->x, h[j]->P, *z, prev_tags_, kappa, &near_);
    if (fix) dll[j] = PoseFixModel::LogLikelihood<3>(h[j]->x, h[j]->P, PoseIndices{}, *fix);
  }
  // The heads (all or none changed); if one would leave the lockstep, the full shape from the
  // same prior.
  const int ni = static_cast<int>(n);
  const bool lockstep = u ? lead_->PredictHeads(*u, h, ni)
                          : z ? lead_->CorrectHeads(e.t, *z, h, ni) : lead_->CorrectHeads(*fix, h, ni);
  if (!lockstep) {
    Materialize();
    return ApplyFull(e, z, fix);
  }
  // The shared part. It cannot fail: the input was validated as Apply would (time, increment,
  // scan, fix), the lead tracks once per pass (or the heads' step was refused) and nothing
  // here charges the work budget; were it to, the bank would be inconsistent, so it resets.
  const Status st = lead_->Follow(e);
  if (!st.ok()) {
    Reset();
    return Status::Internal("cekf_mh: shared state: " + st.message());
  }
  for (size_t j = 0; j < n; ++j) heads_[j].logw += dll[j];
  if (z) {
    travel_ = 0;
    prev_tags_.assign(z->tags.begin(), z->tags.end());
  }
  AfterEvent(false);
  return Status::Ok();
}

Status CekfMh::ApplyFull(const ResolvedEvent& e, const RfidScan* z, const PoseFix* fix) {
  const size_t n = comps_.size();
  double dll[kHypotheses] = {};
  bool failed[kHypotheses] = {};
  bool was_tracking[kHypotheses] = {};
  Status internal;
  const double kappa = std::min(1.0, travel_ / diameter_);
  for (size_t j = 0; j < n; ++j) {
    CekfHt& f = *comps_[j].f;
    was_tracking[j] = f.tracking_consistently();
    // Predictive likelihood at the prior; computed before Apply, used only if Apply succeeds.
    double ll = 0.0;
    if (n > 1 && was_tracking[j]) {
      if (z) ll = f.ReadLogLikelihood(f.state(), f.covariance(), *z, prev_tags_, kappa, &near_);
      if (fix) ll = PoseFixModel::LogLikelihood<3>(f.state(), f.covariance(), PoseIndices{}, *fix);
    }
    Status st = f.Apply(e);
    if (!st.ok()) {
      // Input errors do not depend on the state: the first component reports them before any
      // other is touched.
      if (j == 0 && st.code() != StatusCode::kInternal) return st;
      failed[j] = true;
      if (internal.ok()) internal = st;
      continue;
    }
    dll[j] = ll;
  }
  if (z) {
    travel_ = 0;
    prev_tags_.assign(z->tags.begin(), z->tags.end());
  }
  size_t alive = 0, consistent = 0;
  for (size_t j = 0; j < n; ++j) {
    alive += failed[j] ? 0 : 1;
    consistent += !failed[j] && comps_[j].f->tracking_consistently() ? 1 : 0;
  }
  if (alive == 0) {
    // Every hypothesis failed (each kept its state and is diverged): keep the most likely one,
    // which re-runs global localization like cekf_pass, holding the mixture's moments (the
    // bank's last estimate, so that the reported pose does not change).
    size_t best = 0;
    for (size_t j = 1; j < n; ++j)
      if (comps_[j].logw > comps_[best].logw) best = j;
    if (n > 1) {
      const Vec3* xs[kHypotheses];
      const Mat3* Ps[kHypotheses];
      Views(xs, Ps);
      const Moments m = Mix(xs, Ps, weights());
      (void)comps_[best].f->ReplaceState(m.x, m.P);  // on failure: the component's own state
    }
    KeepOnly(best);
    return internal;
  }
  const bool single_started = n == 1 && !was_tracking[0] && consistent == 1;
  size_t best_alive = n;
  for (size_t j = 0; j < n; ++j) {
    if (failed[j]) continue;
    if (best_alive == n || comps_[j].logw + dll[j] > comps_[best_alive].logw + dll[best_alive]) best_alive = j;
  }
  size_t kept = 0;
  for (size_t j = 0; j < n; ++j) {
    if (failed[j]) continue;
    // While another hypothesis tracks consistently, one that does not is dropped; if none does,
    // the most likely is kept (it re-initializes from the next two-tag fix).
    const bool ok = comps_[j].f->tracking_consistently();
    if (consistent > 0 ? !ok : j != best_alive) continue;
    comps_[j].logw += dll[j];
    if (kept != j) comps_[kept] = std::move(comps_[j]);  // in place, order kept
    ++kept;
  }
  comps_.erase(comps_.begin() + static_cast<std::ptrdiff_t>(kept), comps_.end());
  AfterEvent(single_started);
  return Status::Ok();
}

Status CekfMh::Predict(double t, const OdometryIncrement& u) {
  const double travel = travel_ + std::hypot(u.dx, u.dy) + std::fabs(u.dtheta) * lever_;
  Status st = ApplyToAll({t, u}, nullptr, nullptr);
  // Input errors left everything unchanged; otherwise the motion happened.
  if (st.ok() || st.code() == StatusCode::kInternal) travel_ = travel;
  return st;
}

Status CekfMh::Correct(double t, const RfidScan& z) {
  // Validated here too: the likelihoods are evaluated before the first component sees z.
  LOCD_RETURN_IF_ERROR(ValidateScan(z, num_tags_));
  return ApplyToAll({t, z}, &z, nullptr);
}

// A pose fix: every hypothesis fuses it (each a cekf_pass: the Kalman update, or a restart
// from a fix with a heading) and is reweighted by its predictive likelihood p(z) — a fix with a
// heading settles the heading ambiguity at once.
Status CekfMh::Correct(double t, const PoseFix& z) {
  LOCD_RETURN_IF_ERROR(ValidatePoseFix(z));
  return ApplyToAll({t, z}, nullptr, &z);
}

Status CekfMh::DoSetPose(double t, const Vec3& pose, const Mat3& cov) {
  std::unique_ptr<CekfHt> f = FilterOf(0);
  LOCD_RETURN_IF_ERROR(f->SetPose(t, pose, cov));
  SetSingle(std::move(f));
  MaybeSplit();
  return Status::Ok();
}

void CekfMh::DoReset() {
  SetSingle(FilterOf(0));
  comps_[0].f->Reset();
  travel_ = 0;
  prev_tags_.clear();
}

// ---------------------------------------------------------------------------------------
// Snapshots. Record: travel (f64), previous read cycle's tags (u32 count + u32 each), u32 n
// (1..kHypotheses), then per hypothesis its log weight (f64) and its complete cekf_pass state
// record (str, Estimator::SaveState; of the lead with the hypothesis's head in the lean shape,
// so that both shapes write the same record).

void CekfMh::DoSaveState(ByteWriter& w) const {
  w.F64(travel_);
  WriteIndices(w, prev_tags_);
  if (!lean()) return SaveHypotheses(w, comps_);
  std::vector<Component> full;
  for (size_t j = 0; j < heads_.size(); ++j) full.push_back({FilterOf(j), heads_[j].logw});
  SaveHypotheses(w, full);
}

Status CekfMh::DoLoadState(ByteReader& r) {
  double travel = 0;
  if (!ReadFinite(r, &travel, "travel")) return r.status();
  if (travel < 0) return Status::InvalidArgument("travel: negative");
  std::vector<TagIndex> prev;
  if (!ReadIndices(r, num_tags_, &prev, "previous tags")) return r.status();
  std::vector<Component> comps;
  LOCD_RETURN_IF_ERROR(LoadHypotheses(r, kHypotheses, lean() ? *lead_ : *comps_[0].f, &comps));
  comps.reserve(kHypotheses);  // as a bank that was never saved
  comps_ = std::move(comps);
  lead_.reset();
  heads_ = std::vector<LeanHypothesis>();
  travel_ = travel;
  prev_tags_ = std::move(prev);
  MakeLeanIfLockstep();
  return Status::Ok();
}

Status CekfMh::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(CekfMh), loaded));
  *this = std::move(static_cast<CekfMh&>(loaded));
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Output

Estimate CekfMh::estimate() const {
  if (size() == 1) return comps_[0].f->estimate();
  const std::vector<double> w = weights();
  const Vec3* xs[kHypotheses];
  const Mat3* Ps[kHypotheses];
  Views(xs, Ps);
  const Moments m = Mix(xs, Ps, w);
  Estimate e = lean() ? lead_->estimate() : comps_[0].f->estimate();  // time
  e.pose = m.x;
  e.cov = m.P;
  e.status = TrackStatus::kTracking;
  e.reason = std::to_string(size()) + " heading hypotheses (best weight " +
             std::to_string(*std::max_element(w.begin(), w.end())) + ")";
  return e;
}

}  // namespace locd
