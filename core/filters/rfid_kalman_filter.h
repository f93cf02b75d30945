// RfidKalmanFilter: the common part of the Kalman-type RFID + odometry filters of paper 1
// (dead reckoning, CEKF, QEKF and variants). It owns the pose x = (x, y, theta) and its
// covariance P, runs the motion update (eqs. 21-22) with the OdometryModel, runs two-tag
// global localization (GlobalLocalization, eq. 13) until it yields a pose, validates input,
// and applies the numerical health check and reset policy. Subclasses implement only the
// measurement update of a read cycle while tracking (Update()).
//
// Status and reset policy:
//   initializing  until global localization has seen two distinct tags (or SetPose);
//   tracking      afterwards;
//   diverged      (a) after a motion or measurement update produced a non-finite state or a
//                 covariance that fails Estimator::CheckCovariance: that update is dropped
//                 (x, P stay at the last good values and are still reported), INTERNAL is
//                 returned, and global localization restarts from scratch; the filter is
//                 tracking again once it yields a pose (or on SetPose);
//                 (b) while the read tags are inconsistent with the estimate
//                 (InnovationMonitor, windowed NIS): the filter keeps running and is
//                 re-initialized from the next rolling two-tag fix (GlobalLocalization, fed
//                 while tracking), then tracking again. DeadReckoning reports (b) but does
//                 not re-initialize (it is the odometry-only baseline).
// Bad input (non-finite odometry, tag index out of range or duplicated) returns
// INVALID_ARGUMENT and changes nothing.
//
// Thread safety: not thread-safe (see Estimator).
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/common/geometry.h"
#include "core/filters/device_config.h"
#include "core/filters/estimator.h"
#include "core/filters/global_localization.h"
#include "core/filters/innovation_monitor.h"
#include "core/map/site_map.h"
#include "core/models/detection_region.h"
#include "core/models/odometry_model.h"
#include "core/models/quantized_fit.h"

namespace locd {

class RfidKalmanFilter : public Estimator {
 public:
  Estimate estimate() const override;

  // kDiverged also while the innovation monitor says inconsistent (see above).
  TrackStatus status() const { return estimate().status; }
  const InnovationMonitor& monitor() const { return monitor_; }

  // Test hook: the next state commit (motion or measurement update) fails the health check
  // as if P had a non-finite entry. Not part of state snapshots (LoadState keeps it).
  void InjectNumericalFailureForTest() { inject_failure_ = true; }

  // For banks of filters (CekfMh): the pose x_ and covariance P_ (meaningful while tracking),
  // whether the filter tracks and its innovations are consistent, and the log-likelihood of
  // the events of a read cycle z at a prior (x, P) (a hypothesis's; this filter's map, detection
  // region and R), `prev` the previous cycle's tags:
  //   sum over first reads (i in z, not in prev)       log p_i
  //   + kappa * sum over continued reads (in both)      log p_i
  //   + sum over exits (i in prev, not in z)            log(1 - p_i)
  //   + kappa * sum over other unread tags near x_      log(1 - p_i),
  //   p_i = eps_f + (1 - eps_m - eps_f) Phi(-g(z^_i) / sigma_i),
  //   sigma_i^2 = G P G^T + V R_i V^T (G, V as in eqs. 15-16), eps_m = kBankMissRate,
  //   eps_f = kBankFalseRate (docs/estimators.md, "Heading-hypothesis bank"). `near` is
  //   scratch space, reused to avoid allocations.
  static constexpr double kBankMissRate = 0.1;
  static constexpr double kBankFalseRate = 1e-3;
  const Vec3& state() const { return x_; }
  const Mat3& covariance() const { return P_; }
  bool tracking_consistently() const { return status_ == TrackStatus::kTracking && !monitor_.inconsistent(); }
  double ReadLogLikelihood(const Vec3& x, const Mat3& P, const RfidScan& z, const std::vector<TagIndex>& prev,
                           double kappa, std::vector<TagIndex>* near) const;
  // Replaces x_, P_ while tracking or diverged (a bank's split, merge, or its collapse after a
  // numerical failure of every hypothesis); everything else is kept.
  // FAILED_PRECONDITION while initializing, INVALID_ARGUMENT for a non-finite x or a P that fails
  // CheckCovariance; nothing changes then.
  Status ReplaceState(const Vec3& x, const Mat3& P);
  // ReplaceState's checks and form without the filter: INVALID_ARGUMENT for a non-finite x or a
  // P whose symmetric part fails CheckCovariance; otherwise *xo = x (heading wrapped), *Po = the
  // symmetric part of P.
  static Status Replaced(const Vec3& x, const Mat3& P, Vec3* xo, Mat3* Po);

 protected:
  // `map` must have tags and `cfg` must have passed ValidateRfidSetup (the subclasses' Create
  // functions check both).
  RfidKalmanFilter(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg, const DetectionRegion& region);
  RfidKalmanFilter(const RfidKalmanFilter&) = default;
  RfidKalmanFilter& operator=(const RfidKalmanFilter&) = default;

  // Snapshot of the state below (x, P, t, status, reason, global localization and its
  // result, the innovation monitor). Subclasses with state of their own override all three hooks; their DoSaveState
  // and DoLoadState call these first.
  void DoSaveState(ByteWriter& w) const override;
  Status DoLoadState(ByteReader& r) override;

  // Measurement update of one read cycle while tracking. Implementations compute the new
  // state into temporaries, call CommitState() and commit their own bookkeeping only if it
  // returned OK. Returning OK without calling CommitState() leaves x_, P_ unchanged.
  virtual Status Update(double t, const RfidScan& z) = 0;
  // Called when tracking starts: after global localization (z = the read cycle that
  // completed it) or SetPose (z empty).
  virtual void OnTrackingStarted(double t, const RfidScan& z) {}
  // Called after a committed motion update while tracking.
  virtual void OnPredicted(const OdometryIncrement& u) {}
  // Called when tracking stops (Reset, divergence).
  virtual void OnTrackingStopped() {}
  // True iff the filter re-initializes from a two-tag fix after the innovation monitor found
  // it inconsistent.
  virtual bool RecoversFromInnovations() const { return true; }

  // Health check, then commit: returns OK and sets x_ (heading wrapped), P_ (symmetrized)
  // iff x is finite and P passes CheckCovariance; otherwise marks the filter diverged
  // ("<what>: <reason>"), restarts global localization and returns INTERNAL.
  Status CommitState(const Vec3& x, const Mat3& P, const std::string& what);
  // CommitState's parts for state that is not x_, P_ (a bank's hypotheses): the health check
  // (including the injected failure; INTERNAL with the reason) and the committed form.
  Status HealthCheck(const Vec3& x, const Mat3& P) const;
  static void Committed(const Vec3& x, const Mat3& P, Vec3* xo, Mat3* Po);
  // The motion update (eqs. 21-22) of (x, P) by u, Q = the odometry model's Q(u), before the
  // health check.
  static void MotionUpdate(const Vec3& x, const Mat3& P, const OdometryIncrement& u, const Mat3& Q, Vec3* xo,
                           Mat3* Po);

  // For a bank whose hypotheses share everything but the pose, covariance and innovation
  // monitor (CekfMh): applies e as Apply does to everything else — time, global localization,
  // the subclass's bookkeeping (OnPredicted, FollowUpdate) — and leaves x_, P_ and monitor_ as
  // they are (they are then meaningless). Only while tracking with a consistent monitor; the
  // hypotheses' own updates are the caller's (with the functions above).
  Status Follow(const ResolvedEvent& e);
  // The part of Update(t, z) that does not depend on x_, P_ (Follow). FAILED_PRECONDITION by
  // default: a filter whose bookkeeping depends on its state cannot follow.
  virtual Status FollowUpdate(double t, const RfidScan& z);
  // Marks the filter diverged because step `what` failed with `why` (not OK), restarts global
  // localization and returns INTERNAL. x_ and P_ are kept.
  Status Diverge(const std::string& what, const Status& why);

  // Measurement noise of tag i in the antenna frame (reader R + placement variance).
  Mat2 TagR(TagIndex i) const;

  // Constant after construction.
  std::shared_ptr<const SiteMap> map_;
  DetectionRegion region_;
  QuantizedFit fit_;
  OdometryModel odometry_;
  Mat2 R_;

  // Filter state.
  Vec3 x_ = Vec3::Zero();
  Mat3 P_ = Mat3::Zero();
  double t_ = 0;
  TrackStatus status_ = TrackStatus::kInitializing;
  std::string reason_;
  GlobalLocalization gl_;  // fed in every state: initial localization, then rolling fixes
  // The global localization that started the current tracking period (empty after SetPose).
  std::optional<GlobalLocalization::Result> gl_result_;
  InnovationMonitor monitor_;

 private:
  Status Predict(double t, const OdometryIncrement& u) final;
  Status Correct(double t, const RfidScan& z) final;
  Status Correct(double t, const PoseFix& z) final;
  Status DoSetPose(double t, const Vec3& pose, const Mat3& cov) final;
  // Tracking from `pose`, `cov` (SetPose, a pose fix with a heading).
  void StartTracking(double t, const Vec3& pose, const Mat3& cov, const char* reason);
  void DoReset() final;

  bool inject_failure_ = false;
  bool following_ = false;  // inside Follow
};

}  // namespace locd
