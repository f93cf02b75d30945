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
// Snapshots hold the bank's own state (the antenna travel since the last read cycle) and every
// hypothesis: its log weight and its cekf_pass's complete state record.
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
  int hypotheses() const { return static_cast<int>(comps_.size()); }
  // Normalized weights, in component order.
  std::vector<double> weights() const;
  // The components' poses and covariances, in component order (tests).
  std::vector<Vec3> means() const;
  std::vector<Mat3> covariances() const;
  // The innovation monitor of the first hypothesis (of the only one when collapsed).
  const InnovationMonitor& monitor() const { return comps_[0].f->monitor(); }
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

  CekfMh(std::unique_ptr<CekfHt> first, double diameter, double lever, size_t num_tags, double resplit_std);
  CekfMh(const CekfMh& o);
  CekfMh& operator=(CekfMh&&) = default;

  // Applies one event to every component (read cycles `z` and pose fixes `fix`: reweighted
  // first, at the priors), drops failed and inconsistent components, prunes, merges, splits.
  Status ApplyToAll(const ResolvedEvent& e, const RfidScan* z, const PoseFix* fix);
  void MaybeSplit();
  void Normalize();
  void PruneAndMerge();

  // Constant after construction.
  double diameter_ = 0.2;  // 2 x DetectionRegion::BoundingRadius()
  double lever_ = 0;       // |antenna offset| from the vehicle origin
  size_t num_tags_ = 0;
  double resplit_std_ = 0.1;  // BoundingRadius() / kResplitDistance (rad)

  // State.
  std::vector<Component> comps_;
  double travel_ = 0;  // antenna travel since the previous read cycle (m)
  std::vector<TagIndex> prev_tags_;  // tags of the previous read cycle

  // Scratch (not state).
  std::vector<TagIndex> near_;
};

}  // namespace locd
