// EkfWifiMh (kind "ekf_wifi_mh"): paper 2's constrained EKF run as a bank of heading
// hypotheses while the heading is unknown. An improvement over the faithful EkfWifi, not
// in paper 2.
//
// Why: paper 2 initializes with Σ0(θ, θ) = 25 rad² (eq. 25), and a fix from scans has no
// heading at all. An EKF linearizes V_k = V_{k-1} + R(θ) ΔV around θ̂; with a heading std
// of several radians that linearization is meaningless, and the first sparse RSSI
// corrections rotate the heading by whatever the noise says (in the paper2_warehouse
// scenario 4-5 of 20 runs end with a heading error > 90° and position errors of 10-17 m,
// with the constraint or without). A Gaussian sum fixes that without changing the filter:
//
// * Split: whenever a single tracking filter's heading std exceeds kSplitStd (45°), it is
//   replaced by kHypotheses (12) EkfWifi copies at θ̂ + 2πj/12, each with heading std
//   kComponentStd (15°, half the spacing) and the rest of the state conditioned on its
//   heading (Gaussian conditioning along θ); prior weights from the wrapped Gaussian
//   N(θ_j; θ̂, Σ(θ, θ)).
// * Every component runs the unmodified EkfWifi (prediction 7-8, Joseph correction 9-11,
//   speed constraint 14-21 with its schedule). Weights are multiplied by each update's
//   likelihood (EkfWifi::log_likelihood): RSSI innovations, and - the paper's idea - the
//   speed constraint as the pseudo-measurement of eq. 14: inside an aisle a heading under
//   which the device would move across the shelves is unlikely, so the constraint selects
//   the heading (paper 2, section 5, credits the constraint with a better heading).
// * Prune components below kPruneWeight; collapse to the best one when its weight exceeds
//   kCollapseWeight, or to the moment-matched mixture when the weighted circular heading
//   spread is below kMergeStd (5°). After the collapse it is exactly EkfWifi.
// * estimate(): the mixture's moments (circular mean for θ), status tracking, the reason
//   says how many hypotheses are alive. While initializing it is EkfWifi's.
//
// Snapshots (SaveState / LoadState) hold every hypothesis: its log weight and its EkfWifi's
// own complete state record (each component keeps its own time bookkeeping).
//
// Bad input is rejected (by the first component, before any other is touched) and leaves
// the bank unchanged. A component that fails numerically is dropped; if it was the last one
// the bank reports INTERNAL and diverged like EkfWifi.
//
// Thread safety: not thread-safe (one device, one worker thread).
#pragma once

#include <memory>
#include <string_view>
#include <vector>

#include "core/filters/ekf_wifi.h"
#include "core/filters/hypothesis_bank.h"

namespace locd {

class EkfWifiMh : public Estimator {
 public:
  static constexpr int kHypotheses = 12;
  static constexpr double kSplitStd = 0.7853981633974483;       // 45° in rad
  static constexpr double kComponentStd = 0.2617993877991494;   // 15° in rad
  static constexpr double kMergeStd = 0.08726646259971647;      // 5° in rad
  static constexpr double kPruneWeight = 1e-4;
  static constexpr double kCollapseWeight = 0.999;

  // As EkfWifi::Create (same errors); cfg.filter.speed_constraint switches the constraint.
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map,
                                                     const DeviceConfig& cfg);
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map,
                                                     const DeviceConfig& cfg, EkfWifi::Options opts);

  Estimate estimate() const override;
  std::string_view kind() const override { return "ekf_wifi_mh"; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override;

  // The most readings any live hypothesis has gated (each gates at its own prediction).
  uint64_t gated_readings() const override;
  // Number of live hypotheses (1 when collapsed or not yet initialized).
  int hypotheses() const { return static_cast<int>(comps_.size()); }
  // Weights (normalized), in component order.
  std::vector<double> weights() const;

 protected:
  Status Predict(double t, double dt, const ImuIncrement& u) override;
  Status Correct(double t, const WifiScan& z) override;
  Status Correct(double t, const PoseFix& z) override;
  Status DoSetPose(double t, const Vec3& pose, const Mat3& cov) override;
  void DoReset() override;
  void DoSaveState(ByteWriter& w) const override;
  Status DoLoadState(ByteReader& r) override;
  Status AdoptState(Estimator& loaded) override;

 private:
  using Component = Hypothesis<EkfWifi>;

  explicit EkfWifiMh(std::unique_ptr<EkfWifi> first);
  EkfWifiMh(const EkfWifiMh& o);
  EkfWifiMh& operator=(EkfWifiMh&&) = default;

  // Applies one event to every component, reweights, prunes, merges, splits.
  Status ApplyToAll(const ResolvedEvent& e);
  void MaybeSplit();
  void Normalize();
  void PruneAndMerge();

  std::vector<Component> comps_;
};

}  // namespace locd
