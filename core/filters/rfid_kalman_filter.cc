#include "core/filters/rfid_kalman_filter.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "core/common/byte_io.h"
#include "core/filters/rfid_common.h"
#include "core/filters/state_io.h"
#include "core/models/pose_fix_model.h"

namespace locd {

RfidKalmanFilter::RfidKalmanFilter(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg,
                                   const DetectionRegion& region)
    : map_(std::move(map)),
      region_(region),
      fit_(QuantizedFit::Of(region)),
      odometry_(cfg.odometry),
      R_(cfg.reader.R),
      gl_(region_, fit_, odometry_, cfg.reader.R) {
  reason_ = gl_.reason(*map_);
}

Mat2 RfidKalmanFilter::TagR(TagIndex i) const { return TagNoise(R_, map_->tag(i)); }

double RfidKalmanFilter::ReadLogLikelihood(const Vec3& x, const Mat3& P, const RfidScan& z,
                                           const std::vector<TagIndex>& prev, double kappa,
                                           std::vector<TagIndex>* near) const {
  constexpr double kScale = 1.0 - kBankMissRate - kBankFalseRate;
  // Probability that tag i is inside A under the prior (probit of the linearized border
  // function along its gradient).
  const double c = std::cos(x.z()), sn = std::sin(x.z());  // one cos/sin for every tag
  auto p_read = [&](TagIndex i) {
    const Vec2& t = map_->tag(i).pos;
    const Vec2 s = region_.h(x, t, c, sn);
    const double g = region_.g(s);
    const RowVec2 V = region_.dg_dz(s);
    const RowVec3 G = V * region_.dh_dx(x, t, c, sn);
    const double var = (G * P * G.transpose())(0, 0) + (V * TagR(i) * V.transpose())(0, 0);
    const double p = var > 0 ? 0.5 * std::erfc(g / std::sqrt(2.0 * var)) : (g <= 0 ? 1.0 : 0.0);
    return kBankFalseRate + kScale * p;
  };
  auto in = [](const std::vector<TagIndex>& v, TagIndex i) { return std::find(v.begin(), v.end(), i) != v.end(); };
  double ll = 0;
  // Reads: a first read (entry) counts fully, a continued read with weight kappa.
  for (TagIndex i : z.tags) ll += (in(prev, i) ? kappa : 1.0) * std::log(p_read(i));
  // Exits: a tag read in the previous cycle and not in this one counts fully.
  for (TagIndex i : prev)
    if (!ScanHas(z, i)) ll += std::log(1.0 - p_read(i));
  // Other unread tags the prior could have read (within the reach plus 3 sigma of the position
  // and of the heading times the reach), with weight kappa.
  const double reach = region_.VehicleReach();
  const double sp = std::sqrt(std::max(0.0, P(0, 0) + P(1, 1)));
  const double sth = std::sqrt(std::max(0.0, P(2, 2)));
  near->clear();
  map_->TagsNear(x.head<2>(), reach + 3.0 * sp + 3.0 * std::min(sth, 1.0) * reach, near, 64);
  for (TagIndex i : *near)
    if (!ScanHas(z, i) && !in(prev, i)) ll += kappa * std::log(1.0 - p_read(i));
  return ll;
}

Status RfidKalmanFilter::ReplaceState(const Vec3& x, const Mat3& P) {
  if (status_ == TrackStatus::kInitializing) return Status::FailedPrecondition("initializing");
  return Replaced(x, P, &x_, &P_);
}

Status RfidKalmanFilter::Replaced(const Vec3& x, const Mat3& P, Vec3* xo, Mat3* Po) {
  if (!x.allFinite()) return Status::InvalidArgument("state is not finite");
  const Mat3 Ps = 0.5 * (P + P.transpose());
  const Status st = CheckCovariance(Ps);
  if (!st.ok()) return Status::InvalidArgument(st.message());
  *xo = x;
  xo->z() = WrapAngle(xo->z());
  *Po = Ps;
  return Status::Ok();
}

Estimate RfidKalmanFilter::estimate() const {
  Estimate e;
  e.t = t_;
  e.status = status_;
  if (status_ == TrackStatus::kInitializing) {
    e.reason = gl_.reason(*map_);
    return e;
  }
  e.pose = x_;
  e.cov = P_;
  e.reason = status_ == TrackStatus::kDiverged ? reason_ + "; " + gl_.reason(*map_) : reason_;
  if (status_ == TrackStatus::kTracking && monitor_.inconsistent()) {
    e.status = TrackStatus::kDiverged;
    e.reason = monitor_.reason();
  }
  return e;
}

Status RfidKalmanFilter::HealthCheck(const Vec3& x, const Mat3& P) const {
  if (inject_failure_) return Status::Internal("covariance has non-finite entries (injected)");
  if (!x.allFinite()) return Status::Internal("state is not finite");
  return CheckCovariance(P);
}

void RfidKalmanFilter::Committed(const Vec3& x, const Mat3& P, Vec3* xo, Mat3* Po) {
  const Mat3 Ps = 0.5 * (P + P.transpose());
  *xo = x;
  xo->z() = WrapAngle(xo->z());
  *Po = Ps;
}

Status RfidKalmanFilter::CommitState(const Vec3& x, const Mat3& P, const std::string& what) {
  const Status st = HealthCheck(x, P);
  inject_failure_ = false;  // consumed by this commit
  if (!st.ok()) return Diverge(what, st);
  Committed(x, P, &x_, &P_);
  return Status::Ok();
}

void RfidKalmanFilter::MotionUpdate(const Vec3& x, const Mat3& P, const OdometryIncrement& u, const Mat3& Q,
                                    Vec3* xo, Mat3* Po) {
  const OdometryModel::Step m = OdometryModel::Propagate(x, u);
  // Constructed, not assigned: Eigen evaluates a product into a new matrix without the aliasing
  // temporary of an assignment, which rounds differently.
  const Mat3 Pm = m.Phi * P * m.Phi.transpose() + m.W * Q * m.W.transpose();
  *xo = m.x;
  *Po = Pm;
}

Status RfidKalmanFilter::Follow(const ResolvedEvent& e) {
  following_ = true;
  const Status st = Apply(e);
  following_ = false;
  return st;
}

Status RfidKalmanFilter::FollowUpdate(double t, const RfidScan& z) {
  return Status::FailedPrecondition(std::string(kind()) + ": cannot follow a bank");
}

Status RfidKalmanFilter::Diverge(const std::string& what, const Status& why) {
  status_ = TrackStatus::kDiverged;
  reason_ = "diverged: " + what + ": " + why.message() + "; re-running global localization";
  gl_.Reset();
  monitor_.Reset();
  OnTrackingStopped();
  return Status::Internal(std::string(kind()) + ": " + what + ": " + why.message());
}

Status RfidKalmanFilter::Predict(double t, const OdometryIncrement& u) {
  LOCD_RETURN_IF_ERROR(ValidateIncrement(u));
  if (status_ != TrackStatus::kTracking) {
    gl_.Predict(u);
    t_ = t;
    return Status::Ok();
  }
  if (!following_) {  // eqs. 21-22
    Vec3 x;
    Mat3 P;
    MotionUpdate(x_, P_, u, odometry_.Q(u), &x, &P);
    LOCD_RETURN_IF_ERROR(CommitState(x, P, "motion update"));
  }
  gl_.Predict(u);  // rolling fixes (after the commit: a failed update changes nothing)
  t_ = t;
  OnPredicted(u);
  return Status::Ok();
}

Status RfidKalmanFilter::Correct(double t, const RfidScan& z) {
  LOCD_RETURN_IF_ERROR(ValidateScan(z, map_->tags().size()));
  const bool tracking = status_ == TrackStatus::kTracking;
  InnovationMonitor monitor = monitor_;
  if (tracking && following_) {
    LOCD_RETURN_IF_ERROR(FollowUpdate(t, z));
  } else if (tracking) {
    monitor.Observe(z, x_, P_, *map_, region_, R_);  // at the prior, before this cycle's update
    LOCD_RETURN_IF_ERROR(Update(t, z));               // on error nothing was committed
  }
  std::optional<GlobalLocalization::Result> fix = gl_.Correct(z, *map_);
  t_ = t;
  const bool recover = tracking && !following_ && monitor.inconsistent() && fix && RecoversFromInnovations();
  if (tracking && !recover) {
    monitor_ = monitor;
    return Status::Ok();
  }
  if (!fix) return Status::Ok();
  // Start tracking (initial localization), or re-initialize after a divergence.
  x_ = fix->x;
  P_ = fix->P;
  gl_result_ = fix;
  status_ = TrackStatus::kTracking;
  reason_ = monitor.StartTracking(*fix, *map_, recover);
  monitor_ = monitor;
  OnTrackingStarted(t, z);
  return Status::Ok();
}

Status RfidKalmanFilter::DoSetPose(double t, const Vec3& pose, const Mat3& cov) {
  StartTracking(t, pose, cov, "tracking from a manually set pose");
  return Status::Ok();
}

void RfidKalmanFilter::StartTracking(double t, const Vec3& pose, const Mat3& cov, const char* reason) {
  x_ = pose;
  x_.z() = WrapAngle(x_.z());
  P_ = cov;
  t_ = t;
  status_ = TrackStatus::kTracking;
  reason_ = reason;
  gl_.Reset();
  gl_result_.reset();
  monitor_.Reset();
  OnTrackingStarted(t, RfidScan{});
}

// An absolute pose fix (core/models/pose_fix_model.h): the Kalman update of (x, P) while
// tracking consistently. Initializing or diverged, a fix with a heading (re)starts tracking
// from it, as SetPose does; one without a heading cannot fix the heading and is only noted.
Status RfidKalmanFilter::Correct(double t, const PoseFix& z) {
  LOCD_RETURN_IF_ERROR(ValidatePoseFix(z));
  const bool tracking = status_ == TrackStatus::kTracking;
  if (z.has_theta && !following_ && (!tracking || monitor_.inconsistent())) {
    StartTracking(t, Vec3(z.x, z.y, z.theta), PoseFixModel::R3(z), "tracking from a pose fix");
    return Status::Ok();
  }
  if (!tracking || following_) {
    t_ = t;
    return Status::Ok();
  }
  auto r = PoseFixModel::Update<3>(x_, P_, PoseIndices{}, z);
  if (!r.ok()) return Diverge("pose fix", r.status());
  LOCD_RETURN_IF_ERROR(CommitState(r->x, r->P, "pose fix"));
  t_ = t;
  return Status::Ok();
}

void RfidKalmanFilter::DoReset() {
  x_.setZero();
  P_.setZero();
  t_ = 0;
  status_ = TrackStatus::kInitializing;
  gl_.Reset();
  gl_result_.reset();
  monitor_ = InnovationMonitor();
  reason_ = gl_.reason(*map_);
  inject_failure_ = false;
  OnTrackingStopped();
}

// State record: x (3 f64), P (9), t, status (u8), reason (str), global localization
// (GlobalLocalization::SaveState), has_result (bool) [+ GlobalLocalization::SaveResult],
// innovation monitor (InnovationMonitor::SaveState).
void RfidKalmanFilter::DoSaveState(ByteWriter& w) const {
  w.Mat(x_);
  w.Mat(P_);
  w.F64(t_);
  WriteTrackStatus(w, status_);
  w.Str(reason_);
  gl_.SaveState(w);
  w.Bool(gl_result_.has_value());
  if (gl_result_) GlobalLocalization::SaveResult(w, *gl_result_);
  monitor_.SaveState(w);
}

Status RfidKalmanFilter::DoLoadState(ByteReader& r) {
  const size_t num_tags = map_->tags().size();
  ReadFinite(r, &x_, "pose");
  ReadFinite(r, &P_, "covariance");
  ReadFinite(r, &t_, "time");
  ReadTrackStatus(r, &status_);
  r.Str(&reason_);
  gl_.LoadState(r, num_tags);
  bool has_result = false;
  r.Bool(&has_result);
  gl_result_.reset();
  if (has_result) GlobalLocalization::LoadResult(r, num_tags, &gl_result_.emplace());
  monitor_.LoadState(r, num_tags);
  return r.status();
}

}  // namespace locd
