#include "core/filters/cekf_ht.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/common/byte_io.h"
#include "core/filters/rfid_common.h"
#include "core/filters/state_io.h"
#include "core/models/pose_fix_model.h"

namespace locd {
namespace {


constexpr double kMaxChordTurn = 5.0 * std::numbers::pi / 180;  // rad
constexpr double kAmbiguity = 4.0;                             // |d2+ - d2-| below: along-only
// Once per pass, a pass ends only after the antenna has travelled kExitTravel x the region's
// bounding radius since the first read cycle without its tag (10 mm for a 0.1 m circle).
constexpr double kExitTravel = 0.1;
// Pass::missed saturates here (a pass of a standing vehicle can wait for hours).
constexpr int kMaxMissed = 1'000'000;

}  // namespace

StatusOr<std::unique_ptr<Estimator>> CekfHt::Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg) {
  return Create(std::move(map), cfg, false);
}

StatusOr<std::unique_ptr<Estimator>> CekfHt::CreateOncePerPass(std::shared_ptr<const SiteMap> map,
                                                               const DeviceConfig& cfg) {
  return Create(std::move(map), cfg, true);
}

StatusOr<std::unique_ptr<Estimator>> CekfHt::Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg,
                                                    bool once_per_pass) {
  LOCD_ASSIGN_OR_RETURN(const Options options, OptionsFrom(cfg));
  LOCD_RETURN_IF_ERROR(ValidateRfidSetup(map.get(), cfg));
  LOCD_ASSIGN_OR_RETURN(DetectionRegion region, DetectionRegion::Create(cfg.reader));
  return std::unique_ptr<Estimator>(new CekfHt(std::move(map), cfg, region, options, once_per_pass));
}

std::unique_ptr<Estimator> CekfHt::Clone() const { return std::unique_ptr<Estimator>(new CekfHt(*this)); }

void CekfHt::DoSaveState(ByteWriter& w) const {
  Cekf::DoSaveState(w);
  w.Mat(xl_);
  w.F64(path_);
  w.Bool(have_prev_);
  w.Mat(prev_antenna_);
  WriteIndices(w, prev_scan_.tags);
  w.U32(static_cast<uint32_t>(passes_.n));
  for (int k = 0; k < passes_.n; ++k) {
    const Pass& p = passes_.p[k];
    w.U32(p.tag);
    w.Bool(p.entry_known);
    w.Mat(p.entry);
    w.F64(p.entry_travel);
    w.F64(p.entry_heading);
    w.F64(p.turn_min);
    w.F64(p.turn_max);
    w.Mat(p.last);
    w.F64(p.last_path);
    w.U32(static_cast<uint32_t>(p.missed));
    w.Mat(p.first_miss);
    w.F64(p.odo_xx);
    w.F64(p.odo_xy);
    w.F64(p.odo_yy);
    w.F64(p.odo_th);
  }
  w.I64(ht_stats_.chord_updates);
  w.I64(ht_stats_.along_updates);
  w.I64(ht_stats_.chord_skipped);
}

Status CekfHt::DoLoadState(ByteReader& r) {
  LOCD_RETURN_IF_ERROR(Cekf::DoLoadState(r));
  const size_t num_tags = map_->tags().size();
  ReadFinite(r, &xl_, "local pose");
  ReadFinite(r, &path_, "path");
  r.Bool(&have_prev_);
  ReadFinite(r, &prev_antenna_, "previous antenna position");
  ReadIndices(r, num_tags, &prev_scan_.tags, "previous scan");
  ReadSmallInt(r, kMaxContacts, &passes_.n, "passes");
  for (int k = 0; k < passes_.n && r.ok(); ++k) {
    Pass& p = passes_.p[k];
    ReadIndex(r, num_tags, &p.tag, "pass tag");
    r.Bool(&p.entry_known);
    ReadFinite(r, &p.entry, "pass entry");
    ReadFinite(r, &p.entry_travel, "pass entry_travel");
    ReadFinite(r, &p.entry_heading, "pass entry_heading");
    ReadFinite(r, &p.turn_min, "pass turn_min");
    ReadFinite(r, &p.turn_max, "pass turn_max");
    ReadFinite(r, &p.last, "pass last");
    ReadFinite(r, &p.last_path, "pass last_path");
    // Once per pass a pass stays open past miss_reads until the antenna has moved on.
    ReadSmallInt(r, once_per_pass_ ? kMaxMissed : options_.miss_reads, &p.missed, "pass missed");
    ReadFinite(r, &p.first_miss, "pass first_miss");
    p.odo_xx = p.odo_xy = p.odo_yy = p.odo_th = 0;
    if (loading_version() >= 3) {
      ReadFinite(r, &p.odo_xx, "pass odo_xx");
      ReadFinite(r, &p.odo_xy, "pass odo_xy");
      ReadFinite(r, &p.odo_yy, "pass odo_yy");
      ReadFinite(r, &p.odo_th, "pass odo_th");
      if (r.ok() && !(p.odo_xx >= 0 && p.odo_yy >= 0 && p.odo_th >= 0 && p.odo_xy * p.odo_xy <= p.odo_xx * p.odo_yy))
        r.Fail("pass odometry noise is not a covariance");
    }
  }
  ReadCounter(r, &ht_stats_.chord_updates, "ht_stats.chord_updates");
  ReadCounter(r, &ht_stats_.along_updates, "ht_stats.along_updates");
  ReadCounter(r, &ht_stats_.chord_skipped, "ht_stats.chord_skipped");
  return r.status();
}

Status CekfHt::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(CekfHt), loaded));
  *this = static_cast<CekfHt&>(loaded);
  return Status::Ok();
}

Vec2 CekfHt::AntennaLocal(const Vec3& xl) const { return region_.AntennaPosition(xl); }

void CekfHt::OnPredicted(const OdometryIncrement& u) {
  const Vec2 before = AntennaLocal(xl_);
  const OdometryModel::Step m = OdometryModel::Propagate(xl_, u);
  if (passes_.n > 0) {  // the chords' odometry noise (header): position block of W Q W^T
    const Vec3 sg = odometry_.Sigma(u);
    const double c = m.c, s = m.s;
    const double vx = sg.x() * sg.x(), vy = sg.y() * sg.y();
    const double xx = c * c * vx + s * s * vy, xy = c * s * (vx - vy), yy = s * s * vx + c * c * vy;
    const double th = sg.z() * sg.z();
    for (int k = 0; k < passes_.n; ++k) {
      Pass& p = passes_.p[k];
      if (once_per_pass_ && p.missed > 0) continue;  // past the exit crossing (or a miss inside)
      p.odo_xx += xx;
      p.odo_xy += xy;
      p.odo_yy += yy;
      p.odo_th += th;
    }
  }
  xl_ = m.x;
  path_ += (AntennaLocal(xl_) - before).norm();
  for (int k = 0; k < passes_.n; ++k) {
    Pass& p = passes_.p[k];
    if (once_per_pass_ && p.missed > 0) continue;
    const double turn = WrapAngle(xl_.z() - p.entry_heading);
    p.turn_min = std::min(p.turn_min, turn);
    p.turn_max = std::max(p.turn_max, turn);
  }
}

void CekfHt::OnTrackingStopped() {
  Cekf::OnTrackingStopped();
  passes_.n = 0;
  have_prev_ = false;
}

void CekfHt::OnTrackingStarted(double t, const RfidScan& z) {
  Cekf::OnTrackingStarted(t, z);
  passes_.n = 0;
  path_ = 0;
  xl_.setZero();
  have_prev_ = false;
  if (z.tags.empty()) return;  // SetPose: nothing known about the passes in progress
  const GlobalLocalization::Detection* second = gl_result_ ? &gl_result_->second : nullptr;
  if (second) xl_ = second->xl;
  const Vec2 a_now = AntennaLocal(xl_);
  for (TagIndex i : z.tags) {
    if (passes_.n == kMaxContacts) break;
    Pass& p = passes_.p[passes_.n++];
    p = Pass{};
    p.tag = i;
    if (second && second->tag == i && second->entry) {
      const Vec2 a_prev = AntennaLocal(second->xl_prev);
      p.entry_known = true;
      p.entry = 0.5 * (a_prev + a_now);
      p.entry_travel = (a_now - a_prev).norm();
    }
    p.entry_heading = xl_.z();
    p.last = a_now;
    p.last_path = 0;
  }
  have_prev_ = true;
  prev_antenna_ = a_now;
  prev_scan_.tags.assign(z.tags.begin(), z.tags.end());
}

Vec2 CekfHt::ExitCrossing(const Pass& pass) { return 0.5 * (pass.last + pass.first_miss); }

Vec2 CekfHt::SinceExit(const Pass& pass, const Vec2& a_now) const {
  return Rot(xl_.z() + region_.antenna().theta).transpose() * (a_now - ExitCrossing(pass));
}

StatusOr<int> CekfHt::ChordUpdate(const Pass& pass, Vec3* x, Mat3* P) const {
  if (!pass.entry_known) return 0;
  if (pass.turn_max - pass.turn_min > kMaxChordTurn) return 0;  // not a straight pass
  const Vec2 a_now = AntennaLocal(xl_);
  // Exit crossing: between the last read and the first unread cycle.
  const Vec2 exit = ExitCrossing(pass);
  const double exit_travel = (pass.first_miss - pass.last).norm();
  const Vec2 c_local = exit - pass.entry;
  const double L = c_local.norm();
  if (L < 1e-3) return 0;
  // Chord and the antenna's motion since the exit crossing, in the current antenna frame.
  const Mat2 RaT = Rot(xl_.z() + region_.antenna().theta).transpose();
  const Vec2 c = RaT * c_local;
  const Vec2 d = c / L;
  const Vec2 since_exit = SinceExit(pass, a_now);
  const double delta = 0.5 * (pass.entry_travel + exit_travel) + 1e-4;
  // Odometry noise of the chord (header): the antenna displacement's covariance, antenna frame.
  const Vec2 arm = region_.AntennaPosition(xl_) - xl_.head<2>();  // the antenna offset, local frame
  const Vec2 jarm(-arm.y(), arm.x());  // d(antenna)/d(heading)
  Mat2 Sl;
  Sl << pass.odo_xx, pass.odo_xy, pass.odo_xy, pass.odo_yy;
  Sl += pass.odo_th * jarm * jarm.transpose();
  const Mat2 Sc = RaT * Sl * RaT.transpose();
  const Vec2 n(-d.y(), d.x());
  const double sigma_l = std::sqrt(std::max(0.0, d.dot(Sc * d)));
  const double rot_var = std::max(0.0, n.dot(Sc * n)) / (L * L);

  const Vec2& t = map_->tag(pass.tag).pos;
  const Vec2 zhat = region_.h(*x, t);
  const Mat23 H = region_.dh_dx(*x, t);
  const Mat2 Rt = TagR(pass.tag);
  const Mat2 HPH = H * (*P) * H.transpose();
  Vec2 zs[2];
  Mat2 Cs[2];
  double d2[2];
  for (int k = 0; k < 2; ++k) {
    Vec2 mu;
    Mat2 C;
    if (!region_.ExitMoments(c, delta, k == 0 ? 1 : -1, &mu, &C, sigma_l)) return 0;
    C += (exit_travel * exit_travel / 12.0) * d * d.transpose();
    const Vec2 jmu(-mu.y(), mu.x());
    C += rot_var * jmu * jmu.transpose();
    zs[k] = mu - since_exit;
    Cs[k] = C + Rt;
    const Eigen::LDLT<Mat2> ldlt(HPH + Cs[k]);
    if (ldlt.info() != Eigen::Success) return Status::Internal("chord innovation covariance is singular");
    const Vec2 nu = zs[k] - zhat;
    d2[k] = nu.dot(ldlt.solve(nu));
  }
  if (std::fabs(d2[0] - d2[1]) >= kAmbiguity) {
    // 2-D update with the more likely side (eqs. 10-12 form with V = I).
    const int k = d2[0] < d2[1] ? 0 : 1;
    const Mat2 S = HPH + Cs[k];
    const Eigen::LDLT<Mat2> ldlt(S);
    if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().array() > 0).all())
      return Status::Internal("chord innovation covariance is not positive definite");
    const Mat23 HP = H * (*P);
    const Eigen::Matrix<double, 3, 2> K = ldlt.solve(HP).transpose();
    *x += K * (zs[k] - zhat);
    const Mat3 IKH = Mat3::Identity() - K * H;
    *P = IKH * (*P) * IKH.transpose() + K * Cs[k] * K.transpose();
    return 1;
  }
  // Ambiguous side: only the component along the chord (the same for both sides of a
  // centrally symmetric A).
  const RowVec3 H1 = d.transpose() * H;
  const double za = 0.5 * d.dot(zs[0] + zs[1]);
  const double var = 0.5 * (d.dot(Cs[0] * d) + d.dot(Cs[1] * d));
  const double S = (H1 * (*P) * H1.transpose())(0, 0) + var;
  if (!(S > 0)) return Status::Internal("chord innovation variance is not positive");
  const Vec3 K = (*P) * H1.transpose() / S;
  *x += K * (za - d.dot(zhat));
  const Mat3 IKH = Mat3::Identity() - K * H1;
  *P = IKH * (*P) * IKH.transpose() + var * K * K.transpose();
  return 2;
}

void CekfHt::Cycle(const RfidScan& z, const Vec2& a_now, Passes* passes, CycleUpdate* u, int n) const {
  // Exits: first read cycle without a tag being passed.
  for (int k = passes->n - 1; k >= 0; --k) {
    Pass& ps = passes->p[k];
    if (ScanHas(z, ps.tag)) continue;
    if (ps.missed == 0) ps.first_miss = a_now;
    if (ps.missed < kMaxMissed) ++ps.missed;  // saturates: a pass may wait long for the travel
    if (ps.missed < options_.miss_reads) continue;  // not yet "no longer detected"
    // Once per pass: and the antenna has moved on since the first miss (a reader that misses
    // reads repeats them in place; a tag left behind stays unread while the antenna travels).
    if (once_per_pass_ && (a_now - ps.first_miss).norm() < kExitTravel * region_.BoundingRadius()) continue;
    for (int j = 0; j < n; ++j) ExitUpdate(ps, a_now, &u[j]);
    passes->p[k] = passes->p[--passes->n];
  }
  // Reads: start or continue passes.
  for (TagIndex i : z.tags) {
    Pass* p = nullptr;
    for (int k = 0; k < passes->n; ++k)
      if (passes->p[k].tag == i) p = &passes->p[k];
    if (!p) {
      int slot = passes->n;
      if (passes->n == kMaxContacts) {
        slot = 0;
        for (int k = 1; k < passes->n; ++k)
          if (passes->p[k].last_path < passes->p[slot].last_path) slot = k;
      } else {
        ++passes->n;
      }
      p = &passes->p[slot];
      *p = Pass{};
      p->tag = i;
      p->entry_known = have_prev_ && !ScanHas(prev_scan_, i);
      p->entry = 0.5 * (prev_antenna_ + a_now);
      p->entry_travel = (a_now - prev_antenna_).norm();
      p->entry_heading = xl_.z();
      for (int j = 0; j < n; ++j) StartUpdate(*p, &u[j]);
    }
    p->last = a_now;
    p->last_path = path_;
    p->missed = 0;
  }
}

void CekfHt::ExitUpdate(const Pass& ps, const Vec2& a_now, CycleUpdate* u) const {
  if (!u->failed.ok()) return;
  auto r = ChordUpdate(ps, &u->x, &u->P);
  if (!r.ok()) {
    u->failed = r.status();
    return;
  }
  if (*r == 0) {
    ++u->n0;
    // Once per pass: the exit crossing (between the last read and the first miss) as one
    // equality g = 0, if the estimate is still inside there - the faithful case 3, applied
    // once. The antenna has moved on since the crossing (shift: that motion in the current
    // antenna frame, as in ChordUpdate).
    const Vec2& tp = map_->tag(ps.tag).pos;
    const Vec2 shift = SinceExit(ps, a_now);
    if (once_per_pass_ && u->m_pass < kMaxRows && region_.g(region_.h(u->x, tp) + shift) < 0) {
      const double travel = (ps.first_miss - ps.last).norm();
      u->pass_rows[u->m_pass++] = Constraint{ps.tag, 0, travel * travel / 12.0, shift};
      ++u->case3;
    }
  } else {
    u->chorded[u->n_chorded++] = ps.tag;
    (*r == 1 ? u->n2 : u->n1)++;
  }
}

void CekfHt::StartUpdate(const Pass& p, CycleUpdate* u) const {
  if (!u->failed.ok()) return;
  // Once per pass: a first read the estimate does not explain pulls it onto the border, once
  // (the tag crossed the border within the last read period when the entry was seen).
  if (once_per_pass_ && u->m_pass < kMaxRows && region_.g(region_.h(u->x, map_->tag(p.tag).pos)) > 0) {
    const double var = p.entry_known ? p.entry_travel * p.entry_travel / 12.0 : 0.0;
    u->pass_rows[u->m_pass++] = Constraint{p.tag, 0, var, Vec2::Zero()};
    ++u->case2;
  }
}

Status CekfHt::ApplyRows(double t, const RfidScan& z, CycleUpdate* u, Contacts* contacts) const {
  // Cases 1-3 of the paper (case 3 only for tags without a chord update), at the updated x;
  // in once-per-pass mode the entry and exit rows collected by the cycle instead.
  Constraint rows[kMaxRows];
  const Constraint* applied = u->pass_rows;
  u->m = u->m_pass;
  if (!once_per_pass_) {
    u->m = CollectConstraints(t, z, u->x, u->chorded, u->n_chorded, contacts, rows, &u->case2, &u->case3);
    applied = rows;
  }
  return u->m > 0 ? ApplyConstraints(applied, u->m, &u->x, &u->P) : Status::Ok();
}

void CekfHt::Count(const CycleUpdate& u, Stats* stats, HtStats* ht) {
  if (u.commit()) {
    ++stats->updates;
    stats->case2_rows += u.case2;
    stats->case3_rows += u.case3;
  }
  ht->chord_updates += u.n2;
  ht->along_updates += u.n1;
  ht->chord_skipped += u.n0;
}

void CekfHt::CommitPasses(const RfidScan& z, const Vec2& a_now, const Passes& passes) {
  passes_ = passes;
  have_prev_ = true;
  prev_antenna_ = a_now;
  prev_scan_.tags.assign(z.tags.begin(), z.tags.end());
}

Status CekfHt::Update(double t, const RfidScan& z) {
  const Vec2 a_now = AntennaLocal(xl_);
  Passes passes = passes_;
  CycleUpdate u;
  u.x = x_;
  u.P = P_;
  Cycle(z, a_now, &passes, &u, 1);
  if (!u.failed.ok()) return Diverge("chord update", u.failed);
  Contacts contacts = contacts_;
  const Status st = ApplyRows(t, z, &u, &contacts);
  if (!st.ok()) return Diverge("constraint update", st);
  if (u.commit()) LOCD_RETURN_IF_ERROR(CommitState(u.x, u.P, std::string(kind()) + " update"));
  Count(u, &stats_, &ht_stats_);
  contacts_ = contacts;
  CommitPasses(z, a_now, passes);
  return Status::Ok();
}

// Once per pass, the contacts do not depend on the state (ApplyRows leaves them as they are).
Status CekfHt::FollowUpdate(double t, const RfidScan& z) {
  if (!once_per_pass_) return RfidKalmanFilter::FollowUpdate(t, z);
  const Vec2 a_now = AntennaLocal(xl_);
  Passes passes = passes_;
  Cycle(z, a_now, &passes, nullptr, 0);
  CommitPasses(z, a_now, passes);
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------
// Heads of a bank (header).

std::unique_ptr<CekfHt> CekfHt::WithHead(const Head& h) const {
  std::unique_ptr<CekfHt> f(new CekfHt(*this));
  f->x_ = h.x;
  f->P_ = h.P;
  f->monitor_ = h.monitor;
  f->stats_ = h.stats;
  f->ht_stats_ = h.ht;
  return f;
}

bool CekfHt::PredictHeads(const OdometryIncrement& u, Head* const* h, int n) const {
  if (!CanLead() || n > kMaxHeads) return false;
  const Mat3 Q = odometry_.Q(u);
  Vec3 x[kMaxHeads];
  Mat3 P[kMaxHeads];
  for (int j = 0; j < n; ++j) {
    MotionUpdate(h[j]->x, h[j]->P, u, Q, &x[j], &P[j]);
    if (!HealthCheck(x[j], P[j]).ok()) return false;
  }
  for (int j = 0; j < n; ++j) Committed(x[j], P[j], &h[j]->x, &h[j]->P);
  return true;
}

bool CekfHt::CorrectHeads(double t, const RfidScan& z, Head* const* h, int n) const {
  if (!CanLead() || n > kMaxHeads) return false;
  CycleUpdate u[kMaxHeads];
  InnovationMonitor monitor[kMaxHeads];
  for (int j = 0; j < n; ++j) {
    monitor[j] = h[j]->monitor;
    monitor[j].Observe(z, h[j]->x, h[j]->P, *map_, region_, R_);  // at the prior (Correct)
    if (monitor[j].inconsistent()) return false;
    u[j].x = h[j]->x;
    u[j].P = h[j]->P;
  }
  const Vec2 a_now = AntennaLocal(xl_);
  Passes passes = passes_;
  Cycle(z, a_now, &passes, u, n);
  for (int j = 0; j < n; ++j) {
    Contacts contacts = contacts_;  // not used once per pass
    if (!u[j].failed.ok() || !ApplyRows(t, z, &u[j], &contacts).ok()) return false;
    if (u[j].commit() && !HealthCheck(u[j].x, u[j].P).ok()) return false;
  }
  for (int j = 0; j < n; ++j) {
    if (u[j].commit()) Committed(u[j].x, u[j].P, &h[j]->x, &h[j]->P);
    h[j]->monitor = monitor[j];
    Count(u[j], &h[j]->stats, &h[j]->ht);
  }
  return true;
}

bool CekfHt::CorrectHeads(const PoseFix& z, Head* const* h, int n) const {
  if (!CanLead() || n > kMaxHeads) return false;
  Vec3 x[kMaxHeads];
  Mat3 P[kMaxHeads];
  for (int j = 0; j < n; ++j) {
    // Tracking consistently, a fix is the Kalman update (RfidKalmanFilter::Correct).
    if (h[j]->monitor.inconsistent()) return false;
    auto r = PoseFixModel::Update<3>(h[j]->x, h[j]->P, PoseIndices{}, z);
    if (!r.ok() || !HealthCheck(r->x, r->P).ok()) return false;
    x[j] = r->x;
    P[j] = r->P;
  }
  for (int j = 0; j < n; ++j) Committed(x[j], P[j], &h[j]->x, &h[j]->P);
  return true;
}

}  // namespace locd
