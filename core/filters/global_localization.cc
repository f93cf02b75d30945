#include "core/filters/global_localization.h"

#include <Eigen/Cholesky>
#include <cmath>

#include "core/common/byte_io.h"
#include "core/filters/rfid_common.h"
#include "core/filters/state_io.h"

namespace locd {
namespace {


const Mat2 kS = (Mat2() << 0, -1, 1, 0).finished();  // d/da R(a) = S R(a)

constexpr double kMinTravel = 1e-6;    // m per read period below which the reader "stood still"
constexpr double kMinBaseline = 1e-3;  // m

void SaveDetection(ByteWriter& w, const GlobalLocalization::Detection& d) {
  w.U32(d.tag);
  w.Mat(d.xl);
  w.Mat(d.zhat);
  w.Mat(d.C);
  w.Bool(d.entry);
  w.Mat(d.xl_prev);
}

bool LoadDetection(ByteReader& r, size_t num_tags, GlobalLocalization::Detection* d) {
  ReadIndex(r, num_tags, &d->tag, "detection tag");
  ReadFinite(r, &d->xl, "detection local pose");
  ReadFinite(r, &d->zhat, "detection z");
  ReadFinite(r, &d->C, "detection covariance");
  r.Bool(&d->entry);
  ReadFinite(r, &d->xl_prev, "detection previous local pose");
  return r.ok();
}

}  // namespace

GlobalLocalization::GlobalLocalization(const DetectionRegion& region, const QuantizedFit& fit,
                                       const OdometryModel& odometry, const Mat2& R)
    : region_(region), mu_(fit.mu()), Sigma_(fit.Sigma()), odometry_(odometry), R_(R) {}

void GlobalLocalization::Reset() {
  xl_.setZero();
  Pl_.setZero();
  have_prev_scan_ = false;
  xl_prev_scan_.setZero();
  prev_scan_.tags.clear();
  first_.reset();
  fix_.reset();
}

void GlobalLocalization::Predict(const OdometryIncrement& u) {
  if (first_) {
    const OdometryModel::Step m = OdometryModel::Propagate(xl_, u);
    Pl_ = m.Phi * Pl_ * m.Phi.transpose() + m.W * odometry_.Q(u) * m.W.transpose();  // eq. 22
    xl_ = m.x;  // eq. 20/21
    return;
  }
  xl_ = OdometryModel::f(xl_, u);  // eq. 20/21
}

Vec2 GlobalLocalization::AntennaLocal(const Vec3& xl) const { return region_.AntennaPosition(xl); }

GlobalLocalization::Detection GlobalLocalization::MakeDetection(TagIndex tag, const SiteMap& map,
                                                                bool seen_before) const {
  Detection d;
  d.tag = tag;
  d.xl = xl_;
  d.zhat = mu_;
  Mat2 Sigma = Sigma_;
  if (have_prev_scan_ && !seen_before) {
    // Antenna displacement over the last read period, in the current antenna frame.
    const Vec2 travel_local = AntennaLocal(xl_) - AntennaLocal(xl_prev_scan_);
    const Vec2 travel = Rot(xl_.z() + region_.antenna().theta).transpose() * travel_local;
    if (travel.norm() > kMinTravel) {
      region_.EntryMoments(travel, &d.zhat, &Sigma);
      d.entry = true;
      d.xl_prev = xl_prev_scan_;
    }
  }
  d.C = Sigma + TagNoise(R_, map.tag(tag));
  return d;
}

Vec3 GlobalLocalization::PoseFrom(const DetectionRegion& region, const Vec2& ti, const Vec2& tj,
                                  const Detection& di, const Detection& dj) {
  const Pose2& a = region.antenna();
  const Vec2 av(a.x, a.y);
  const Vec2 bi = av + Rot(a.theta) * di.zhat;
  const Vec2 bj = av + Rot(a.theta) * dj.zhat;
  const Vec2 tau_i = di.xl.head<2>() + Rot(di.xl.z()) * bi;
  const Vec2 tau_j = dj.xl.head<2>() + Rot(dj.xl.z()) * bj;
  const Vec2 D = tj - ti, d = tau_j - tau_i;
  const double theta = dj.xl.z() + std::atan2(D.y(), D.x()) - std::atan2(d.y(), d.x());  // eq. 13
  const Vec2 p = tj - Rot(theta) * bj;
  return {p.x(), p.y(), WrapAngle(theta)};
}

std::optional<GlobalLocalization::Result> GlobalLocalization::Correct(const RfidScan& z, const SiteMap& map) {
  std::optional<Result> out;
  if (!first_) {
    if (!z.tags.empty()) {
      first_ = MakeDetection(z.tags.front(), map, ScanHas(prev_scan_, z.tags.front()));
      Pl_.setZero();
    }
  } else {
    for (TagIndex k : z.tags) {
      if (k == first_->tag) continue;
      const Detection dj = MakeDetection(k, map, ScanHas(prev_scan_, k));
      const Detection& di = *first_;
      const Pose2& a = region_.antenna();
      const Vec2 av(a.x, a.y);
      const Vec2 bi = av + Rot(a.theta) * di.zhat;
      const Vec2 bj = av + Rot(a.theta) * dj.zhat;
      const Vec2 d = (dj.xl.head<2>() + Rot(dj.xl.z()) * bj) - (di.xl.head<2>() + Rot(di.xl.z()) * bi);
      const double L = d.norm();
      const Vec2 ti = map.tag(di.tag).pos, tj = map.tag(k).pos;
      if (L < kMinBaseline || (tj - ti).norm() < kMinBaseline) continue;
      const Vec2 n(-d.y() / L, d.x() / L);
      Result r;
      r.x = PoseFrom(region_, ti, tj, di, dj);
      r.first = di;
      r.second = dj;
      r.P_odometry = Pl_;
      // Linearization (see header). Row vectors of dtheta.
      const RowVec2 th_ei = -n.transpose() * Rot(di.xl.z() + a.theta) / L;
      const RowVec2 th_ej = n.transpose() * Rot(dj.xl.z() + a.theta) / L;
      RowVec3 th_eo;
      th_eo.head<2>() = -n.transpose() / L;
      th_eo(2) = 1.0 - n.dot(kS * Rot(dj.xl.z()) * bj) / L;
      const Vec2 lever = -kS * Rot(r.x.z()) * bj;  // dp/dtheta
      Eigen::Matrix<double, 3, 2> Ji, Jj;
      Mat3 Jo;
      Ji.row(2) = th_ei;
      Ji.topRows<2>() = lever * th_ei;
      Jj.row(2) = th_ej;
      Jj.topRows<2>() = Rot(r.x.z() + a.theta) + lever * th_ej;
      Jo.row(2) = th_eo;
      Jo.topRows<2>() = lever * th_eo;
      Mat3 P = Ji * di.C * Ji.transpose() + Jj * dj.C * Jj.transpose() + Jo * Pl_ * Jo.transpose();
      r.P = 0.5 * (P + P.transpose());
      const Eigen::LLT<Mat3> llt(r.P);
      if (!r.x.allFinite() || !r.P.allFinite() || llt.info() != Eigen::Success) {
        Reset();  // degenerate geometry: start over rather than give a broken prior
        return std::nullopt;
      }
      out = r;
      // Roll on: the second detection is the first of the next fix.
      first_ = dj;
      Pl_.setZero();
      fix_ = Fix{r.x, r.P, dj.xl};
      break;
    }
  }
  have_prev_scan_ = true;
  xl_prev_scan_ = xl_;
  prev_scan_.tags = z.tags;
  return out;
}

// State record: xl (3 f64), Pl (9), have_prev_scan (bool), xl_prev_scan (3), prev_scan (u32
// count + tag indices), has_first (bool) [+ first detection: tag u32, xl 3, zhat 2, C 4, entry
// bool, xl_prev 3], has_fix (bool) [+ latest fix: x 3, P 9, local pose 3].
void GlobalLocalization::SaveState(ByteWriter& w) const {
  w.Mat(xl_);
  w.Mat(Pl_);
  w.Bool(have_prev_scan_);
  w.Mat(xl_prev_scan_);
  WriteIndices(w, prev_scan_.tags);
  w.Bool(first_.has_value());
  if (first_) SaveDetection(w, *first_);
  w.Bool(fix_.has_value());
  if (fix_) {
    w.Mat(fix_->x);
    w.Mat(fix_->P);
    w.Mat(fix_->xl);
  }
}

bool GlobalLocalization::LoadState(ByteReader& r, size_t num_tags) {
  GlobalLocalization next = *this;
  ReadFinite(r, &next.xl_, "global localization local pose");
  ReadFinite(r, &next.Pl_, "global localization local covariance");
  r.Bool(&next.have_prev_scan_);
  ReadFinite(r, &next.xl_prev_scan_, "global localization previous local pose");
  ReadIndices(r, num_tags, &next.prev_scan_.tags, "global localization previous scan");
  bool has_first = false;
  r.Bool(&has_first);
  next.first_.reset();
  if (has_first) LoadDetection(r, num_tags, &next.first_.emplace(Detection{}));  // not emplace(): clang-14 + libstdc++ 12 reject it
  bool has_fix = false;
  r.Bool(&has_fix);
  next.fix_.reset();
  if (has_fix) {
    Fix& f = next.fix_.emplace(Fix{});  // not emplace(), as above
    ReadFinite(r, &f.x, "global localization fix pose");
    ReadFinite(r, &f.P, "global localization fix covariance");
    ReadFinite(r, &f.xl, "global localization fix local pose");
  }
  if (!r.ok()) return false;
  *this = std::move(next);
  return true;
}

void GlobalLocalization::SaveResult(ByteWriter& w, const Result& res) {
  w.Mat(res.x);
  w.Mat(res.P);
  SaveDetection(w, res.first);
  SaveDetection(w, res.second);
  w.Mat(res.P_odometry);
}

bool GlobalLocalization::LoadResult(ByteReader& r, size_t num_tags, Result* res) {
  Result x;
  ReadFinite(r, &x.x, "global localization result pose");
  ReadFinite(r, &x.P, "global localization result covariance");
  LoadDetection(r, num_tags, &x.first);
  LoadDetection(r, num_tags, &x.second);
  ReadFinite(r, &x.P_odometry, "global localization result odometry covariance");
  if (!r.ok()) return false;
  *res = x;
  return true;
}

std::optional<GlobalLocalization::Carried> GlobalLocalization::CarriedFix() const {
  if (!fix_) return std::nullopt;
  // Motion since the fix in the local frame, rotated into the site frame.
  const double rot = fix_->x.z() - fix_->xl.z();
  const Vec2 d = Rot(rot) * (xl_.head<2>() - fix_->xl.head<2>());
  Carried c;
  c.x << fix_->x.head<2>() + d, WrapAngle(fix_->x.z() + xl_.z() - fix_->xl.z());
  Mat3 J = Mat3::Identity();  // d x / d x_f
  J.block<2, 1>(0, 2) = kS * d;
  Mat3 G = Mat3::Identity();  // local -> site frame
  G.topLeftCorner<2, 2>() = Rot(rot);
  const Mat3 P = J * fix_->P * J.transpose() + G * Pl_ * G.transpose();
  c.P = 0.5 * (P + P.transpose());
  return c;
}

std::string GlobalLocalization::TrackingReason(const Result& r, const SiteMap& map) {
  return "tracking since global localization from tags '" + map.tag(r.first.tag).id + "' and '" +
         map.tag(r.second.tag).id + "'";
}

std::string GlobalLocalization::reason(const SiteMap& map) const {
  if (!first_) return "global localization: waiting for a first tag";
  return "global localization: waiting for a second distinct tag (first '" + map.tag(first_->tag).id + "')";
}

}  // namespace locd
