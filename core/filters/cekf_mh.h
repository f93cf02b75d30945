// CekfMh (kind "cekf_mh"): a bank of `cekf_pass` filters (CekfHt::CreateOncePerPass) over
// heading hypotheses after each two-tag (re)initialization - a Gaussian sum for the heading
// ambiguity of global localization (paper 1, eq. 13). An improvement over the paper, not in it.
// Equations and their sources: docs/estimators.md, "Heading-hypothesis bank (cekf_mh)".
//
// Why: the two-tag fix's heading has a std sigma_theta of ~0.33 rad on reader 2
// (GlobalLocalization: lateral spread of the two tag positions over the baseline), and the
// true path and its mirror image (heading error of the other sign) read the same tags until
// the next tag column; one Gaussian must sit between the two and learns the sign slowly.
//
// * Split: when the single filter starts tracking (initial localization, a re-initialization
//   after a divergence, SetPose) with sigma_theta > kMinSplitStd, or when a single tracking
//   filter's sigma_theta has grown beyond r / kResplitDistance, it is replaced by
//   N = 2M+1 = kHypotheses copies at theta^ + j*Delta, j = -M..M, Delta = 2 sigma_theta / M
//   (the bank covers +-2 sigma_theta), each with heading std sigma_c = Delta / 2 and the rest
//   of the pose conditioned on its heading; prior weights N(j*Delta; 0, sigma_theta^2 -
//   sigma_c^2) (so that lattice spread + sigma_c^2 ~ sigma_theta^2).
// * Every component runs the unmodified cekf_pass. Weights are multiplied by each component's
//   likelihood of a read cycle at its prior (RfidKalmanFilter::ReadLogLikelihood: read tags
//   inside A, unread tags near the estimate outside it): first reads and exits count fully,
//   reads and non-reads that repeat the previous cycle are tempered by kappa = antenna travel
//   since the previous read cycle / the region's diameter (capped at 1), since the reads of one
//   pass are the same information repeated every cycle (a pass counts about once).
// * Prune below kPruneWeight; a component that is no longer tracking consistently (its
//   innovation monitor found it inconsistent) is dropped while another one tracks; collapse to
//   the best when its weight exceeds kCollapseWeight, or to the moment-matched mixture when
//   the weighted circular spread of the heading means is below kMergeStd.
// * estimate(): the mixture's moments (circular mean for theta; covariance = weighted
//   component covariances plus the spread of the means). With one component it is exactly
//   cekf_pass's.
//
// Bad input is rejected by the first component before any other is touched, and leaves the
// bank unchanged. A component that fails numerically is dropped; if it was the last one the
// bank reports INTERNAL and is diverged (that component re-runs global localization).
//
// Shapes (cost and size, issue 9 §2; the estimates are the same bit for bit in both). While the
// hypotheses track consistently, a cekf_pass's state apart from its pose, covariance, innovation
// monitor and update counters (CekfHt::Head) evolves from the events alone and is the same for
// every hypothesis: configuration, global localization, the pass bookkeeping in the local
// odometry frame, contacts, time, status. So a split bank is normally lean: one lead cekf_pass
// holds that shared part, advanced once per event (RfidKalmanFilter::Follow), and each
// hypothesis is a Head and a log weight, updated by CekfHt::PredictHeads / CorrectHeads with
// the lead's pass bookkeeping computed once. An event that would take a hypothesis out of that
// lockstep — a numerical failure, an inconsistent monitor, a re-initialization of its own —
// turns the bank into complete cekf_pass filters from the same prior (the full shape, also the
// shape of the single filter) and applies it with the code of the full shape; a split bank
// stays full until it collapses. Memory (MemoryBytes): the lead counted once plus the heads.
//
// Snapshots hold the bank's own state (the antenna travel since the last read cycle) and every
// hypothesis: its log weight and its cekf_pass's complete state record (the same in both
// shapes; a loaded bank is made lean again if its hypotheses differ only in their heads).
//
// Thread safety: not thread-safe (one device, one worker thread).
#pragma once

#include <memory>
#include <string_view>
#include <vector>

#include "core/filters/cekf_ht.h"
#include "core/filters/hypothesis_bank.h"

namespace locd {

class CekfMh final : public Estimator {
 public:
  static constexpr int kSide = 3;                              // M
  static constexpr int kHypotheses = 2 * kSide + 1;            // N
  static constexpr double kMinSplitStd = 0.03490658503988659;  // 2 deg in rad
  static constexpr double kMergeStd = 0.017453292519943295;    // 1 deg in rad
  static constexpr double kPruneWeight = 1e-3;
  static constexpr double kCollapseWeight = 0.99;
  // A single tracking filter splits again when its heading std exceeds r / kResplitDistance
  // (r = DetectionRegion::BoundingRadius()): its lateral uncertainty one kResplitDistance ahead
  // is then larger than the detection region.
  static constexpr double kResplitDistance = 1.0;  // m

  // As CekfHt::CreateOncePerPass (same errors).
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg);

  Estimate estimate() const override;
  std::string_view kind() const override { return "cekf_mh"; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override;

  // Number of live hypotheses (1 when collapsed or not yet initialized).
  int hypotheses() const { return static_cast<int>(size()); }
  // Normalized weights, in component order.
  std::vector<double> weights() const;
  // The components' poses and covariances, in component order (tests).
  std::vector<Vec3> means() const;
  std::vector<Mat3> covariances() const;
  // The innovation monitor of the first hypothesis (of the only one when collapsed).
  const InnovationMonitor& monitor() const { return lean() ? heads_[0].head.monitor : comps_[0].f->monitor(); }
  // True while the split bank keeps one shared part and a head per hypothesis (tests).
  bool lean_for_test() const { return lean(); }
  // Test hook: the bank always keeps complete filters (the full shape; the code before the lean
  // one), to compare the two. Not part of snapshots.
  void DisableLeanForTest() { lean_allowed_ = false; }
  // Test hook: the next state commit of every component fails (RfidKalmanFilter's hook).
  void InjectNumericalFailureForTest();

 protected:
  Status Predict(double t, const OdometryIncrement& u) override;
  Status Correct(double t, const RfidScan& z) override;
  Status Correct(double t, const PoseFix& z) override;
  Status DoSetPose(double t, const Vec3& pose, const Mat3& cov) override;
  void DoReset() override;
  void DoSaveState(ByteWriter& w) const override;
  Status DoLoadState(ByteReader& r) override;
  Status AdoptState(Estimator& loaded) override;

 private:
  using Component = Hypothesis<CekfHt>;
  struct LeanHypothesis {
    CekfHt::Head head;
    double logw = 0;  // as Hypothesis::logw
  };
  static_assert(kHypotheses <= CekfHt::kMaxHeads);

  CekfMh(std::unique_ptr<CekfHt> first, double diameter, double lever, size_t num_tags, double resplit_std);
  CekfMh(const CekfMh& o);
  CekfMh& operator=(CekfMh&&) = default;

  bool lean() const { return lead_ != nullptr; }
  size_t size() const { return lean() ? heads_.size() : comps_.size(); }
  // Hypothesis j's pose and covariance, and its complete cekf_pass (a copy).
  const Vec3& MeanOf(size_t j) const { return lean() ? heads_[j].head.x : comps_[j].f->state(); }
  const Mat3& CovOf(size_t j) const { return lean() ? heads_[j].head.P : comps_[j].f->covariance(); }
  std::unique_ptr<CekfHt> FilterOf(size_t j) const;
  // The bank becomes the single filter f.
  void SetSingle(std::unique_ptr<CekfHt> f);
  // Lean to full shape: every hypothesis as its complete cekf_pass (same state).
  void Materialize();
  // Full to lean shape after a snapshot was loaded, if the hypotheses share everything but
  // their heads.
  void MakeLeanIfLockstep();

  // Applies one event to every hypothesis (read cycles `z` and pose fixes `fix`: reweighted
  // first, at the priors), drops failed and inconsistent ones, prunes, merges, splits.
  // ApplyLean: the lean shape, as long as every hypothesis stays in lockstep (none fails or
  // stops tracking consistently); otherwise it turns the bank to the full shape and ApplyFull
  // applies the event from the same prior.
  Status ApplyToAll(const ResolvedEvent& e, const RfidScan* z, const PoseFix* fix);
  Status ApplyLean(const ResolvedEvent& e, const RfidScan* z, const PoseFix* fix);
  Status ApplyFull(const ResolvedEvent& e, const RfidScan* z, const PoseFix* fix);
  // Prune and merge, then split again after a (re)initialization or when the single filter's
  // heading std has grown beyond resplit_std_.
  void AfterEvent(bool single_started);
  void MaybeSplit();
  void Normalize();
  void PruneAndMerge();
  void KeepOnly(size_t j);
  // The hypotheses' poses and covariances, for the mixture's moments.
  void Views(const Vec3** xs, const Mat3** Ps) const;

  // Constant after construction.
  double diameter_ = 0.2;  // 2 x DetectionRegion::BoundingRadius()
  double lever_ = 0;       // |antenna offset| from the vehicle origin
  size_t num_tags_ = 0;
  double resplit_std_ = 0.1;  // BoundingRadius() / kResplitDistance (rad)
  bool lean_allowed_ = true;  // DisableLeanForTest

  // State, in one of two shapes:
  // * full: comps_ holds complete cekf_pass filters - the single filter (collapsed, or before
  //   the first fix; always this shape), or a split bank whose hypotheses have left the
  //   lockstep (one failed, stopped tracking consistently or re-initialized on its own, or a
  //   snapshot whose hypotheses differ in more than their heads) until it collapses;
  // * lean (a split bank, normally): lead_ carries what every hypothesis shares (configuration,
  //   global localization, pass bookkeeping, contacts, time: CekfHt::Head) and is advanced once
  //   per event (Follow); heads_ holds each hypothesis's head and log weight.
  std::vector<Component> comps_;
  std::unique_ptr<CekfHt> lead_;
  std::vector<LeanHypothesis> heads_;
  double travel_ = 0;  // antenna travel since the previous read cycle (m)
  std::vector<TagIndex> prev_tags_;  // tags of the previous read cycle

  // Scratch (not state).
  std::vector<TagIndex> near_;
};

}  // namespace locd
