// ParticleFilter (kind "pf"): the particle filter of paper 1, section IV-C, with
// N = cfg.filter.particles particles.
//
// Start: two-tag global localization (GlobalLocalization, eq. 13), like the Kalman filters;
// the particles are then drawn from N(x0, P0) of its result (or of SetPose).
//
// Motion update: each particle j draws its own noise w_j ~ N(0, Q(u)) with Q from the same
// OdometryModel (eqs. 18, 24) and moves by x_j = f(x_j, u, w_j) (eq. 20). For speed the
// particles are stored as structure of arrays and each keeps (cos, sin) of its heading,
// advanced by the rotation of the (small) heading increment, evaluated with its Taylor
// series (exact to ~1e-15 for |dtheta| < 0.1 rad; std::cos/std::sin otherwise).
//
// Measurement update of a read cycle, with the noise v ~ N(0, R_i) (R_i = reader R plus the
// tag's placement variance) handled by a soft border: the probability that tag i is read from
// particle j is p_ij = P(g(z_ij + v) <= 0) ~ Phi(-g(z_ij) / sigma_ij), sigma_ij^2 = V R_i V^T,
// V = dg/dz(z_ij) (the binary weight of eq. 3 smoothed by the noise, exact for a straight
// border; Phi from a table interpolated to < 1e-5). Then
//   - read tags:   w_j *= p_ij;
//   - "seen nothing": every tag near the particle cloud that was NOT read in this cycle
//     gives w_j *= (1 - p_ij), so particles that would have seen a tag lose weight;
//   - if the read tags leave no weight (sum w < 1e-12), the set is re-initialized: each
//     particle draws its heading from the latest two-tag fix carried forward by the odometry
//     (GlobalLocalization::CarriedFix, fed while tracking; only without any fix, e.g. after
//     SetPose, it keeps its own heading) and is placed uniformly in the slice of the detection
//     region R_i of the first read tag at that heading (DetectionRegion::SampleArea /
//     VehiclePositionFor). Keeping the particles' headings let the set sit > 90 deg off on
//     real odometry for minutes;
//   - if only the "seen nothing" factors remove all weight (e.g. a missing tag), they are
//     ignored for this cycle;
//   - weights are normalized; resampling (systematic / low-variance) follows every cycle with
//     a read tag, and any cycle whose effective sample size fell below N/2;
//   - after resampling, roughening (Gordon, Salmond & Smith 1993): each particle is jittered by
//     N(0, (K E_k N^(-1/3))^2), E_k = sqrt(12) x the std of dimension k before the cycle, K = 0.2.
//     Without it the set collapses onto a few ancestors, because the modelled odometry noise
//     per read cycle is tiny (sigma = alpha |u| per 3 ms sample) and resampling runs at
//     every read of a tag (~50 Hz while over a tag).
//
// Estimate: weighted mean of x, y; circular weighted mean of theta; weighted covariance with
// heading differences wrapped around that mean, plus 1e-12 on the diagonal (a collapsed
// particle set is not a numerical failure).
//
// Divergence from the innovations: as in RfidKalmanFilter (InnovationMonitor on the moments
// before each read cycle; status `diverged` while inconsistent; re-drawn from N(x0, P0) of the
// next two-tag fix).
//
// Health check and input handling as in RfidKalmanFilter: updates are computed into second
// buffers and swapped in only if the particle cloud's moments are finite and the covariance
// passes CheckCovariance; otherwise INTERNAL, diverged with the reason, global localization
// restarts. Bad input returns INVALID_ARGUMENT and changes nothing.
//
// Snapshots (SaveState / LoadState) hold the particles (x, y, theta, the incrementally rotated
// (cos, sin) and the weights, only while tracking: otherwise the next tracking period draws
// a fresh set), the RNG's engine state, the moments, global localization and the counters.
// The particle count must match cfg.filter.particles. The scratch buffers are not saved.
//
// Randomness: PfRandom seeded with cfg.filter.seed (bit-identical replays). No heap allocation
// per step once the buffers have grown (the scratch list of nearby tags reaches its size after
// a few cycles).
//
// Thread safety: not thread-safe (see Estimator).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/geometry.h"
#include "core/filters/device_config.h"
#include "core/filters/estimator.h"
#include "core/filters/filter_spec.h"
#include "core/filters/global_localization.h"
#include "core/filters/innovation_monitor.h"
#include "core/filters/pf_random.h"
#include "core/map/site_map.h"
#include "core/models/detection_region.h"
#include "core/models/odometry_model.h"
#include "core/models/quantized_fit.h"

namespace locd {

class ParticleFilter final : public Estimator {
 public:
  struct Stats {
    int64_t resamples = 0;
    int64_t reinits = 0;          // re-initializations in a detection region
    int64_t ignored_negative = 0; // cycles whose "seen nothing" factors were dropped
  };
  static constexpr int kMaxParticles = locd::kMaxParticles;  // core/filters/filter_spec.h
  // Tags around the cloud past which a "seen nothing" update is skipped (see Correct).
  static constexpr size_t kMaxNegativeTags = 256;

  // FAILED_PRECONDITION "site map has no RFID tags" for a map without tags; INVALID_ARGUMENT
  // for a bad reader or odometry configuration (see ValidateRfidSetup) or
  // cfg.filter.particles outside [1, kMaxParticles].
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg);

  Estimate estimate() const override;
  std::string_view kind() const override { return "pf"; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override;

  TrackStatus status() const { return estimate().status; }
  const InnovationMonitor& monitor() const { return monitor_; }
  int particles() const { return n_; }
  const Stats& stats() const { return stats_; }
  // Test hook: the next update fails the health check as if a particle were non-finite.
  // Not part of state snapshots (LoadState keeps it).
  void InjectNumericalFailureForTest() { inject_failure_ = true; }

 private:
  // Structure of arrays: pose, (cos, sin) of the heading, weight.
  struct Particles {
    std::vector<double> x, y, th, c, s, w;
    void Resize(int n);
    void Swap(Particles& o);
    size_t Bytes() const;
  };
  struct Moments {
    Vec3 mean = Vec3::Zero();
    Mat3 cov = Mat3::Zero();
  };

  ParticleFilter(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg, const DetectionRegion& region);
  ParticleFilter(const ParticleFilter&) = default;
  ParticleFilter& operator=(ParticleFilter&&) = default;

  Status Predict(double t, const OdometryIncrement& u) override;
  Status Correct(double t, const RfidScan& z) override;
  Status Correct(double t, const PoseFix& z) override;
  Status DoSetPose(double t, const Vec3& pose, const Mat3& cov) override;
  void DoReset() override;
  void DoSaveState(ByteWriter& w) const override;
  Status DoLoadState(ByteReader& r) override;
  Status AdoptState(Estimator& loaded) override;

  // Draws all particles from N(x0, P0) into `out` (weights 1/N).
  void DrawGaussian(const Vec3& x0, const Mat3& P0, Particles& out);
  // Tracking from N(pose, cov): the set drawn into p_ (moments in m_), global localization and
  // the innovation monitor restarted; `reason` becomes the status reason.
  void StartTrackingFrom(double t, const Vec3& pose, const Mat3& cov, const char* reason);
  // Multiplies w (in place) by the read probability of tag i (read = true) or by its
  // complement (read = false), for the particles in `p`.
  void Weigh(const Particles& p, TagIndex i, bool read, std::vector<double>* w) const;
  // Systematic resampling of p_ into q_ (then swapped).
  void Resample();
  // Normalizes the weights in q_.w (sum `sum` > 0) and resamples into q_ if `force` or the
  // effective sample size is below N/2; true iff q_ then holds a new particle set.
  bool NormalizeAndResample(double sum, bool force);
  // Commits an update: the new set in q_ (positions_in_q) or the new weights in q_.w, after
  // the health check of its moments (on failure nothing changes but the status).
  Status CommitUpdate(bool positions_in_q, const char* what);
  // Re-initializes q_ uniformly in the detection region of tag i, keeping headings of p_.
  void ReinitInRegion(TagIndex i);
  // Weighted moments of `p`.
  Moments ComputeMoments(const Particles& p) const;
  Moments ComputeMoments(const Particles& p, const double* w) const;  // with weights w
  // Health check of moments m; on failure marks diverged and returns INTERNAL.
  Status Check(const Moments& m, const std::string& what);

  // Constant after construction.
  std::shared_ptr<const SiteMap> map_;
  DetectionRegion region_;
  QuantizedFit fit_;
  OdometryModel odometry_;
  Mat2 R_;
  int n_ = 0;
  uint64_t seed_ = 1;

  // Filter state.
  Particles p_;
  Moments m_;
  PfRandom rng_;
  double t_ = 0;
  TrackStatus status_ = TrackStatus::kInitializing;
  std::string reason_;
  GlobalLocalization gl_;  // initial localization, then rolling fixes
  InnovationMonitor monitor_;
  Stats stats_;
  bool inject_failure_ = false;

  // Scratch (contents meaningless between calls; kept to avoid allocation per step).
  Particles q_;
  std::vector<double> noise_;    // 3N normals
  std::vector<double> w_save_;   // weights before the "seen nothing" factors
  std::vector<TagIndex> near_;   // tags near the cloud
};

}  // namespace locd
