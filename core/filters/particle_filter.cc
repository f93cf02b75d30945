#include "core/filters/particle_filter.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/common/byte_io.h"
#include "core/common/work_budget.h"
#include "core/filters/rfid_common.h"
#include "core/filters/state_io.h"
#include "core/models/pose_fix_model.h"

namespace locd {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kTwoPi = 2.0 * std::numbers::pi;
constexpr double kTinyWeight = 1e-12;
constexpr double kCovFloor = 1e-12;
constexpr double kRoughening = 0.2;

// Phi(-q) = P(N(0,1) > q) on [-8, 8], tabulated once (std::erfc) and interpolated linearly
// (error < 1e-5): std::erfc per particle dominated the measurement update.
struct UpperTailTable {
  static constexpr int kN = 4096;
  static constexpr double kQ = 8.0;
  double v[kN + 1];
  UpperTailTable() {
    for (int i = 0; i <= kN; ++i) {
      const double q = -kQ + 2.0 * kQ * i / kN;
      v[i] = 0.5 * std::erfc(q * std::numbers::sqrt2 * 0.5);
    }
  }
};
const UpperTailTable& TailTable() {
  static const UpperTailTable t;
  return t;
}

// Probability that a tag at z (antenna frame) is read: Phi(-g / sigma), sigma^2 = V R V^T.
inline double ReadProbability(double gval, double gx, double gy, const Mat2& R, const UpperTailTable& tab) {
  const double var = gx * gx * R(0, 0) + 2.0 * gx * gy * R(0, 1) + gy * gy * R(1, 1);
  const double q = gval / std::sqrt(var);
  if (q >= UpperTailTable::kQ) return 0.0;
  if (q <= -UpperTailTable::kQ) return 1.0;
  const double u = (q + UpperTailTable::kQ) * (UpperTailTable::kN / (2.0 * UpperTailTable::kQ));
  const int i = static_cast<int>(u);
  const double f = u - i;
  return tab.v[i] + f * (tab.v[i + 1] - tab.v[i]);
}

}  // namespace

void ParticleFilter::Particles::Resize(int n) {
  for (auto* v : {&x, &y, &th, &c, &s, &w}) v->resize(n);
}

void ParticleFilter::Particles::Swap(Particles& o) {
  x.swap(o.x);
  y.swap(o.y);
  th.swap(o.th);
  c.swap(o.c);
  s.swap(o.s);
  w.swap(o.w);
}

size_t ParticleFilter::Particles::Bytes() const {
  return sizeof(double) * (x.capacity() + y.capacity() + th.capacity() + c.capacity() + s.capacity() + w.capacity());
}

StatusOr<std::unique_ptr<Estimator>> ParticleFilter::Create(std::shared_ptr<const SiteMap> map,
                                                            const DeviceConfig& cfg) {
  LOCD_RETURN_IF_ERROR(ValidateRfidSetup(map.get(), cfg));  // with the particle count
  LOCD_ASSIGN_OR_RETURN(DetectionRegion region, DetectionRegion::Create(cfg.reader));
  return std::unique_ptr<Estimator>(new ParticleFilter(std::move(map), cfg, region));
}

ParticleFilter::ParticleFilter(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg,
                               const DetectionRegion& region)
    : map_(std::move(map)),
      region_(region),
      fit_(QuantizedFit::Of(region)),
      odometry_(cfg.odometry),
      R_(cfg.reader.R),
      n_(cfg.filter.particles),
      seed_(cfg.filter.seed),
      rng_(cfg.filter.seed),
      gl_(region_, fit_, odometry_, cfg.reader.R) {
  p_.Resize(n_);
  q_.Resize(n_);
  noise_.resize(3 * static_cast<size_t>(n_));
  w_save_.resize(n_);
  near_.reserve(16);
}

std::unique_ptr<Estimator> ParticleFilter::Clone() const {
  return std::unique_ptr<Estimator>(new ParticleFilter(*this));
}

size_t ParticleFilter::MemoryBytes() const {
  return sizeof(*this) + p_.Bytes() + q_.Bytes() + sizeof(double) * (noise_.capacity() + w_save_.capacity()) +
         sizeof(TagIndex) * near_.capacity() + reason_.capacity();
}

Estimate ParticleFilter::estimate() const {
  Estimate e;
  e.t = t_;
  e.status = status_;
  if (status_ == TrackStatus::kInitializing) {
    e.reason = gl_.reason(*map_);
    return e;
  }
  e.pose = m_.mean;
  e.cov = m_.cov;
  e.reason = status_ == TrackStatus::kDiverged ? reason_ + "; " + gl_.reason(*map_) : reason_;
  if (status_ == TrackStatus::kTracking && monitor_.inconsistent()) {
    e.status = TrackStatus::kDiverged;
    e.reason = monitor_.reason();
  }
  return e;
}

ParticleFilter::Moments ParticleFilter::ComputeMoments(const Particles& p) const {
  return ComputeMoments(p, p.w.data());
}

ParticleFilter::Moments ParticleFilter::ComputeMoments(const Particles& p, const double* wt) const {
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  double sw = 0, sx = 0, sy = 0, sc = 0, ss = 0;
  for (int j = 0; j < n_; ++j) {
    const double w = wt[j];
    sw += w;
    sx += w * p.x[j];
    sy += w * p.y[j];
    sc += w * p.c[j];
    ss += w * p.s[j];
  }
  Moments m;
  const double mx = sx / sw, my = sy / sw;
  const double mth = std::atan2(ss, sc);  // circular mean
  double cxx = 0, cxy = 0, cxt = 0, cyy = 0, cyt = 0, ctt = 0;
  for (int j = 0; j < n_; ++j) {
    const double w = wt[j];
    const double dx = p.x[j] - mx, dy = p.y[j] - my;
    double dt = p.th[j] - mth;
    if (dt >= kPi) dt -= kTwoPi;
    else if (dt < -kPi) dt += kTwoPi;
    cxx += w * dx * dx;
    cxy += w * dx * dy;
    cxt += w * dx * dt;
    cyy += w * dy * dy;
    cyt += w * dy * dt;
    ctt += w * dt * dt;
  }
  m.mean = Vec3(mx, my, WrapAngle(mth));
  m.cov << cxx, cxy, cxt, cxy, cyy, cyt, cxt, cyt, ctt;
  m.cov /= sw;
  m.cov.diagonal().array() += kCovFloor;
  return m;
}

Status ParticleFilter::Check(const Moments& m, const std::string& what) {
  Status st;
  if (inject_failure_) {
    inject_failure_ = false;
    st = Status::Internal("particle state is not finite (injected)");
  } else if (!m.mean.allFinite()) {
    st = Status::Internal("particle state is not finite");
  } else {
    st = CheckCovariance(m.cov);
  }
  if (st.ok()) return st;
  status_ = TrackStatus::kDiverged;
  reason_ = "diverged: " + what + ": " + st.message() + "; re-running global localization";
  gl_.Reset();
  monitor_.Reset();
  return Status::Internal("pf: " + what + ": " + st.message());
}

void ParticleFilter::DrawGaussian(const Vec3& x0, const Mat3& P0, Particles& out) {
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  const Eigen::LLT<Mat3> llt(P0);
  const Mat3 L = llt.matrixL();
  const double w = 1.0 / n_;
  for (int j = 0; j < n_; ++j) {
    const Vec3 e(rng_.Normal(), rng_.Normal(), rng_.Normal());
    const Vec3 v = x0 + L * e;
    out.x[j] = v.x();
    out.y[j] = v.y();
    out.th[j] = WrapAngle(v.z());
    out.c[j] = std::cos(out.th[j]);
    out.s[j] = std::sin(out.th[j]);
    out.w[j] = w;
  }
}

void ParticleFilter::StartTrackingFrom(double t, const Vec3& pose, const Mat3& cov, const char* reason) {
  DrawGaussian(pose, cov, p_);
  m_ = ComputeMoments(p_);
  t_ = t;
  status_ = TrackStatus::kTracking;
  reason_ = reason;
  gl_.Reset();
  monitor_.Reset();
}

Status ParticleFilter::Predict(double t, const OdometryIncrement& u) {
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  LOCD_RETURN_IF_ERROR(ValidateIncrement(u));
  if (status_ != TrackStatus::kTracking) {
    gl_.Predict(u);
    t_ = t;
    return Status::Ok();
  }
  const Vec3 sigma = odometry_.Sigma(u);  // eq. 18
  // Noise of every particle (eq. 17), drawn in a fixed order: particle by particle, x y theta;
  // components with sigma = 0 draw nothing.
  double* nz = noise_.data();
  for (int j = 0; j < n_; ++j) {
    nz[3 * j] = sigma.x() > 0 ? sigma.x() * rng_.Normal() : 0.0;
    nz[3 * j + 1] = sigma.y() > 0 ? sigma.y() * rng_.Normal() : 0.0;
    nz[3 * j + 2] = sigma.z() > 0 ? sigma.z() * rng_.Normal() : 0.0;
  }
  // Eq. 20 per particle: the motion model's f for the whole set.
  OdometryModel::PropagateSet(u, nz, n_, {p_.x.data(), p_.y.data(), p_.th.data(), p_.c.data(), p_.s.data()},
                              {q_.x.data(), q_.y.data(), q_.th.data(), q_.c.data(), q_.s.data()});
  q_.w.swap(p_.w);  // weights unchanged: move them over (swapped back on failure)
  const Moments m = ComputeMoments(q_);
  Status st = Check(m, "motion update");
  if (!st.ok()) {
    q_.w.swap(p_.w);
    return st;
  }
  p_.Swap(q_);
  m_ = m;
  gl_.Predict(u);  // rolling two-tag fixes while tracking
  t_ = t;
  return Status::Ok();
}

void ParticleFilter::Weigh(const Particles& p, TagIndex i, bool read, std::vector<double>* wv) const {
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  const Vec2 t = map_->tag(i).pos;
  const Mat2 R = TagNoise(R_, map_->tag(i));
  const Pose2& a = region_.antenna();
  const double ca = std::cos(a.theta), sa = std::sin(a.theta);
  const bool circle = region_.shape() == DetectionShape::kCircle;
  const double r = region_.radius();
  // Beyond this distance from the antenna a tag is unreadable (q > 8 for every direction).
  const double far = region_.BoundingRadius() + 8.0 * std::sqrt(R.trace()) + 1e-9;
  const UpperTailTable& tab = TailTable();
  // Isotropic R: V R V^T = R(0,0) for every unit gradient V.
  const bool iso = R(0, 1) == 0.0 && R(0, 0) == R(1, 1);
  const double inv_sigma = 1.0 / std::sqrt(std::max(R(0, 0), R(1, 1)));
  const double inner = r - 8.0 * std::sqrt(R.trace());  // sigma of any direction <= sqrt(trace R)
  const double near2 = inner > 0 ? inner * inner : -1.0;
  double* w = wv->data();
  for (int j = 0; j < n_; ++j) {
    const double dx = t.x() - p.x[j], dy = t.y() - p.y[j];
    const double c = p.c[j], s = p.s[j];
    const double vx = c * dx + s * dy - a.x, vy = -s * dx + c * dy - a.y;
    const double zx = ca * vx + sa * vy, zy = -sa * vx + ca * vy;
    const double d2 = zx * zx + zy * zy;
    double pr;
    if (d2 > far * far) {
      pr = 0.0;
    } else if (circle && d2 < near2) {
      pr = 1.0;  // deeper inside than 8 sigma
    } else if (circle && iso) {
      const double q = (std::sqrt(d2) - r) * inv_sigma;
      if (q >= UpperTailTable::kQ) {
        pr = 0.0;
      } else if (q <= -UpperTailTable::kQ) {
        pr = 1.0;
      } else {
        const double u = (q + UpperTailTable::kQ) * (UpperTailTable::kN / (2.0 * UpperTailTable::kQ));
        const int i = static_cast<int>(u);
        pr = tab.v[i] + (u - i) * (tab.v[i + 1] - tab.v[i]);
      }
    } else if (circle) {
      const double nz = std::sqrt(d2);
      const double gx = nz > 1e-12 ? zx / nz : 1.0, gy = nz > 1e-12 ? zy / nz : 0.0;
      pr = ReadProbability(nz - r, gx, gy, R, tab);
    } else {
      const Vec2 z(zx, zy);
      const RowVec2 gz = region_.dg_dz(z);
      pr = ReadProbability(region_.g(z), gz.x(), gz.y(), R, tab);
    }
    w[j] *= read ? pr : 1.0 - pr;
  }
}

void ParticleFilter::Resample() {
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  // Roughening (Gordon, Salmond & Smith 1993): after resampling every particle is jittered by
  // N(0, sigma_k^2) per dimension, sigma_k = K E_k N^(-1/3), E_k = sqrt(12) x the weighted
  // standard deviation (the range of a uniform with that spread), K = 0.2. It keeps the set
  // from collapsing onto a few ancestors when the odometry noise per read cycle is tiny.
  // Spread: the moments of the set before this cycle's weighting (m_), already known.
  const Moments& before = m_;
  const double k = kRoughening * std::sqrt(12.0) * std::cbrt(1.0 / n_);
  const double sx = k * std::sqrt(before.cov(0, 0)), sy = k * std::sqrt(before.cov(1, 1));
  const double sth = k * std::sqrt(before.cov(2, 2));
  // Systematic (low-variance) resampling of p_ with weights w_save_ into q_.
  const double step = 1.0 / n_;
  double u = rng_.Uniform() * step;
  double cum = w_save_[0];
  int i = 0;
  for (int j = 0; j < n_; ++j) {
    while (u > cum && i < n_ - 1) cum += w_save_[++i];
    q_.x[j] = p_.x[i];
    q_.y[j] = p_.y[i];
    q_.th[j] = p_.th[i];
    q_.c[j] = p_.c[i];
    q_.s[j] = p_.s[i];
    q_.w[j] = step;
    u += step;
  }
  for (int j = 0; j < n_; ++j) {
    q_.x[j] += sx * rng_.Normal();
    q_.y[j] += sy * rng_.Normal();
    const double dth = sth * rng_.Normal();
    double ch, sh;
    if (std::fabs(dth) < 0.05) {
      OdometryModel::SmallCosSin(dth, &ch, &sh);
    } else {
      ch = std::cos(dth);
      sh = std::sin(dth);
    }
    const double c = q_.c[j], s = q_.s[j];
    q_.c[j] = c * ch - s * sh;
    q_.s[j] = s * ch + c * sh;
    q_.th[j] = OdometryModel::WrapFast(q_.th[j] + dth);
  }
}

void ParticleFilter::ReinitInRegion(TagIndex i) {
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  const Vec2 t = map_->tag(i).pos;
  const double w = 1.0 / n_;
  const std::optional<GlobalLocalization::Carried> fix = gl_.CarriedFix();
  const double th0 = fix ? fix->x.z() : 0.0;
  const double sth = fix ? std::sqrt(fix->P(2, 2)) : 0.0;
  for (int j = 0; j < n_; ++j) {
    // Heading: from the latest two-tag fix carried forward (the particles' own headings may be
    // far off after a divergence); only without any fix the particle keeps its heading.
    const double th = fix ? WrapAngle(th0 + sth * rng_.Normal()) : p_.th[j];
    const double u1 = rng_.Uniform(), u2 = rng_.Uniform();
    const Vec2 pos = region_.VehiclePositionFor(t, th, region_.SampleArea(u1, u2));
    q_.x[j] = pos.x();
    q_.y[j] = pos.y();
    q_.th[j] = th;
    q_.c[j] = fix ? std::cos(th) : p_.c[j];
    q_.s[j] = fix ? std::sin(th) : p_.s[j];
    q_.w[j] = w;
  }
}

Status ParticleFilter::Correct(double t, const RfidScan& z) {
  LOCD_RETURN_IF_ERROR(ValidateScan(z, map_->tags().size()));
  // The two-tag fix of this cycle, if any: starts tracking, re-draws headings at a
  // re-initialization, re-initializes after a divergence. Nothing below fails before the
  // fix is used, except the health check, which restarts localization anyway.
  const std::optional<GlobalLocalization::Result> fix = gl_.Correct(z, *map_);
  const bool tracking = status_ == TrackStatus::kTracking;
  if (tracking) monitor_.Observe(z, m_.mean, m_.cov, *map_, region_, R_);  // at the prior
  if (!tracking || (monitor_.inconsistent() && fix)) {
    t_ = t;
    if (!fix) return Status::Ok();
    DrawGaussian(fix->x, fix->P, p_);
    m_ = ComputeMoments(p_);
    status_ = TrackStatus::kTracking;
    reason_ = monitor_.StartTracking(*fix, *map_, tracking);
    return Status::Ok();
  }
  std::vector<double>& w = q_.w;
  std::copy(p_.w.begin(), p_.w.end(), w.begin());
  for (TagIndex i : z.tags) Weigh(p_, i, true, &w);
  double sum = 0;
  for (int j = 0; j < n_; ++j) sum += w[j];
  const bool read = !z.tags.empty();
  bool positions_in_q = false;  // true iff q_ holds a complete new particle set
  if (read && !(sum >= kTinyWeight)) {
    ReinitInRegion(z.tags.front());
    positions_in_q = true;
    ++stats_.reinits;
  } else {
    // "Seen nothing": tags near the cloud that were not read.
    double xmin = p_.x[0], xmax = xmin, ymin = p_.y[0], ymax = ymin;
    for (int j = 1; j < n_; ++j) {
      xmin = std::min(xmin, p_.x[j]);
      xmax = std::max(xmax, p_.x[j]);
      ymin = std::min(ymin, p_.y[j]);
      ymax = std::max(ymax, p_.y[j]);
    }
    const Vec2 center(0.5 * (xmin + xmax), 0.5 * (ymin + ymax));
    const double radius = 0.5 * std::hypot(xmax - xmin, ymax - ymin) + region_.VehicleReach() +
                          8.0 * std::sqrt(R_.trace());
    near_.clear();
    // A cloud so wide that more than kMaxNegativeTags tags lie around it gains little from
    // "seen nothing" and would cost particles x tags: skipped this cycle (counted).
    const bool complete = map_->TagsNear(center, radius, &near_, kMaxNegativeTags + 1);
    if (!complete) {
      near_.clear();
      ++stats_.ignored_negative;
    }
    bool any = false;
    const double reach = region_.VehicleReach() + 8.0 * std::sqrt(R_.trace());
    for (TagIndex k : near_) {
      if (ScanHas(z, k)) continue;
      // Skip tags whose region cannot reach any particle (distance to the cloud's box).
      const Vec2& tp = map_->tag(k).pos;
      const double ox = std::max({xmin - tp.x(), 0.0, tp.x() - xmax});
      const double oy = std::max({ymin - tp.y(), 0.0, tp.y() - ymax});
      if (ox * ox + oy * oy > reach * reach) continue;
      if (!any) std::copy(w.begin(), w.end(), w_save_.begin());
      any = true;
      Weigh(p_, k, false, &w);
    }
    if (any) {
      double sum2 = 0;
      for (int j = 0; j < n_; ++j) sum2 += w[j];
      if (!(sum2 >= kTinyWeight * std::max(sum, 1e-300)) || !(sum2 > 0)) {
        std::copy(w_save_.begin(), w_save_.end(), w.begin());  // ignore "seen nothing" this cycle
        ++stats_.ignored_negative;
      } else {
        sum = sum2;
      }
    }
    if (!(sum > 0)) {  // cannot happen with normalized weights; keep the set as it is
      t_ = t;
      return Status::Ok();
    }
    positions_in_q = NormalizeAndResample(sum, read);
  }
  LOCD_RETURN_IF_ERROR(CommitUpdate(positions_in_q, "measurement update"));
  t_ = t;
  return Status::Ok();
}

bool ParticleFilter::NormalizeAndResample(double sum, bool force) {
  std::vector<double>& w = q_.w;
  double ss = 0;
  const double inv = 1.0 / sum;
  for (int j = 0; j < n_; ++j) {
    w[j] *= inv;
    ss += w[j] * w[j];
  }
  if (!force && !(1.0 / ss < 0.5 * n_)) return false;
  std::copy(w.begin(), w.end(), w_save_.begin());
  Resample();
  ++stats_.resamples;
  return true;
}

Status ParticleFilter::CommitUpdate(bool positions_in_q, const char* what) {
  if (positions_in_q) {
    const Moments m = ComputeMoments(q_);
    LOCD_RETURN_IF_ERROR(Check(m, what));
    p_.Swap(q_);
    m_ = m;
    return Status::Ok();
  }
  q_.w.swap(p_.w);
  const Moments m = ComputeMoments(p_);
  Status st = Check(m, what);
  if (!st.ok()) {
    q_.w.swap(p_.w);
    return st;
  }
  m_ = m;
  return Status::Ok();
}

// An absolute pose fix (core/models/pose_fix_model.h): each particle's weight times
// N(z; its pose, R) (log-likelihoods shifted by their maximum before exp: no underflow), then
// resampled when the effective sample size falls below N/2. If not even the best particle
// explains the fix (its squared Mahalanobis distance beyond the chi-square quantile 1 - 1e-6),
// the set is drawn from the fix instead: all of it with a heading, the positions only (each
// particle keeps its heading) without. Initializing or inconsistent, a fix with a heading
// draws the set from N(z, R) as SetPose does; one without a heading waits while initializing.
Status ParticleFilter::Correct(double t, const PoseFix& z) {
  LOCD_RETURN_IF_ERROR(ValidatePoseFix(z));
  const bool tracking = status_ == TrackStatus::kTracking;
  const Vec3 zpose(z.x, z.y, WrapAngle(z.theta));
  if (z.has_theta && (!tracking || monitor_.inconsistent())) {
    StartTrackingFrom(t, zpose, PoseFixModel::R3(z), "tracking from a pose fix");
    return Status::Ok();
  }
  if (!tracking) {
    t_ = t;
    return Status::Ok();
  }
  WorkBudget::Charge(static_cast<uint64_t>(n_));
  const Mat3 L = PoseFixModel::Factor(z);
  std::vector<double>& w = q_.w;
  double best = -INFINITY;
  for (int j = 0; j < n_; ++j) {
    w[j] = PoseFixModel::LogLikelihoodAt(z, L, p_.x[j], p_.y[j], p_.th[j]);
    best = std::max(best, w[j]);
  }
  constexpr double kMissChi2[2] = {27.631, 30.664};  // chi-square quantiles 1 - 1e-6, 2 and 3 dof
  bool positions_in_q = false;
  if (!(-2.0 * best <= kMissChi2[z.has_theta ? 1 : 0])) {
    if (z.has_theta) {
      DrawGaussian(zpose, PoseFixModel::R3(z), q_);  // checked before it replaces p_
    } else {
      const Eigen::LLT<Mat2> llt(PoseFixModel::R3(z).topLeftCorner<2, 2>());
      const Mat2 L = llt.matrixL();
      const double wq = 1.0 / n_;
      for (int j = 0; j < n_; ++j) {
        const Vec2 e(rng_.Normal(), rng_.Normal());
        const Vec2 v = Vec2(z.x, z.y) + L * e;
        q_.x[j] = v.x();
        q_.y[j] = v.y();
        q_.th[j] = p_.th[j];
        q_.c[j] = p_.c[j];
        q_.s[j] = p_.s[j];
        q_.w[j] = wq;
      }
    }
    positions_in_q = true;
  } else {
    double sum = 0;
    for (int j = 0; j < n_; ++j) {
      w[j] = p_.w[j] * std::exp(w[j] - best);
      sum += w[j];
    }
    if (!(sum > 0)) {  // every prior weight 0: cannot happen with normalized weights
      t_ = t;
      return Status::Ok();
    }
    positions_in_q = NormalizeAndResample(sum, /*force=*/false);
  }
  LOCD_RETURN_IF_ERROR(CommitUpdate(positions_in_q, "pose fix"));
  t_ = t;
  return Status::Ok();
}

Status ParticleFilter::DoSetPose(double t, const Vec3& pose, const Mat3& cov) {
  StartTrackingFrom(t, pose, cov, "tracking from a manually set pose");
  return Status::Ok();
}

void ParticleFilter::DoReset() {
  t_ = 0;
  status_ = TrackStatus::kInitializing;
  gl_.Reset();
  reason_.clear();
  inject_failure_ = false;
  m_ = Moments();
  rng_ = PfRandom(seed_);
  stats_ = Stats();
  monitor_ = InnovationMonitor();
}

// State record: particle count (u32), t, status (u8), reason (str), global localization,
// stats (3 i64), RNG engine state (4 u64), moments (mean 3 f64, cov 9), innovation monitor,
// then while tracking the particle arrays x, y, th, c, s, w (N f64 each).
void ParticleFilter::DoSaveState(ByteWriter& w) const {
  w.U32(static_cast<uint32_t>(n_));
  w.F64(t_);
  WriteTrackStatus(w, status_);
  w.Str(reason_);
  gl_.SaveState(w);
  w.I64(stats_.resamples);
  w.I64(stats_.reinits);
  w.I64(stats_.ignored_negative);
  for (uint64_t v : rng_.state()) w.U64(v);
  w.Mat(m_.mean);
  w.Mat(m_.cov);
  monitor_.SaveState(w);
  if (status_ != TrackStatus::kTracking) return;
  for (const std::vector<double>* v : {&p_.x, &p_.y, &p_.th, &p_.c, &p_.s, &p_.w}) w.F64Array(v->data(), n_);
}

Status ParticleFilter::DoLoadState(ByteReader& r) {
  uint32_t n = 0;
  if (!r.U32(&n)) return r.status();
  if (n != static_cast<uint32_t>(n_))
    return Status::InvalidArgument("state has " + std::to_string(n) + " particles, this filter has " +
                                   std::to_string(n_) + " (filter.particles)");
  ReadFinite(r, &t_, "time");
  ReadTrackStatus(r, &status_);
  r.Str(&reason_);
  gl_.LoadState(r, map_->tags().size());
  ReadCounter(r, &stats_.resamples, "stats.resamples");
  ReadCounter(r, &stats_.reinits, "stats.reinits");
  ReadCounter(r, &stats_.ignored_negative, "stats.ignored_negative");
  PfRandom::State rng{};
  for (uint64_t& v : rng) r.U64(&v);
  if (r.ok() && !rng_.SetState(rng)) r.Fail("rng: all-zero engine state");
  ReadFinite(r, &m_.mean, "moments mean");
  ReadFinite(r, &m_.cov, "moments covariance");
  monitor_.LoadState(r, map_->tags().size());
  if (!r.ok() || status_ != TrackStatus::kTracking) return r.status();
  for (std::vector<double>* v : {&p_.x, &p_.y, &p_.th, &p_.c, &p_.s, &p_.w}) {
    if (!r.F64Array(v->data(), n_)) return r.status();
    for (int j = 0; j < n_; ++j)
      if (!std::isfinite((*v)[j])) return Status::InvalidArgument("particle " + std::to_string(j) + ": not finite");
  }
  for (int j = 0; j < n_; ++j)
    if (p_.w[j] < 0) return Status::InvalidArgument("particle " + std::to_string(j) + ": negative weight");
  return Status::Ok();
}

Status ParticleFilter::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(ParticleFilter), loaded));
  *this = std::move(static_cast<ParticleFilter&>(loaded));
  return Status::Ok();
}

}  // namespace locd
