// CekfHt (kind "cekf_ht"): the paper-1 CEKF plus a chord update at each exit from a detection
// region, aimed at removing the heading error left by two-tag global localization faster.
//
// Why. The faithful CEKF (Cekf) only pulls the estimate onto the border while it violates the
// constraint. When the estimated path crosses a region close to its centre while the true path
// crosses it off-centre (the typical result of a ~10 deg heading error), the estimate is
// inside for the whole pass (case 1), the gradient of g is along the motion, and nothing is
// learnt across the motion - which is exactly where the heading error shows up.
//
// What. A pass through A has two border crossings, entry and exit: g = 0 at both. Between them
// the antenna moved by the chord c, known in the vehicle's local odometry frame (accurate over
// a chord: ~0.1-0.3 m). For a straight pass the two equalities solve in closed form: the tag is
// at lateral offset |b| from the chord with chord_length(b) = |c| (disk: |b| =
// sqrt(r^2 - |c|^2/4)), and at the rear end of the chord (DetectionRegion::ExitMoments, which
// also carries the read-period quantization of both crossings). At the first read cycle
// without the tag, this gives a 2-D measurement of the tag in the antenna frame,
//   z_c = mu_side,  cov C_side + R_i,   EKF update with H = dz/dx (eq. 10-12 form, V = I),
// where side = sign of b is the hypothesis with the smaller Mahalanobis distance. When the two
// sides are not clearly distinguishable (|d2+ - d2-| < 4, likelihood ratio < e^2) only the
// along-the-chord component is used (a 1-D update), which is unambiguous.
// Preconditions for a chord update: the entry was observed (the tag was not read in the read
// cycle before its first read), the pass is straight (the local heading stayed within a 5 deg
// range from the first read to the exit). Otherwise the tag is handled by the faithful case 3.
// (Until the fix of issue 9 the straightness test compared the odometry path length with the
// chord, 1.02 |c| + 1 mm; noise on every 3 ms increment makes the summed path ~1.18 |c|, so the
// chord update never fired on noisy odometry and cekf_ht was identical to cekf.)
// The exit is the first of `miss_reads` consecutive read cycles without the tag (Cekf's
// option; the exit crossing lies between the last read and that cycle).
// Odometry noise of the chord (since 2026-12-23): c is dead-reckoned, and with the odometry
// model's noise (eq. 18) its error over a 0.2 m chord is ~8 mm on paper 1's alpha, larger than
// the read quantization. Each pass sums the noise of the increments since its first read (the
// position block of W Q W^T, eq. 22 without Phi's heading-to-position coupling, which over a
// pass adds ~0.1 mm to the ~8 mm, and the heading variance), maps it to the antenna
// displacement (Sc, antenna frame; the heading variance through the antenna offset) and uses
// it twice: its component along the chord
// blurs the chord length (ExitMoments' sigma_l: each lateral offset b weighted by the
// likelihood of the measured length, which stays right where b = sqrt(r^2 - |c|^2/4) is steep),
// its component across rotates the solution about the exit crossing, C += (n^T Sc n / |c|^2)
// (J mu)(J mu)^T (exact for a circle). Without it the chord measurement's normalized error
// against the truth was 13.0 on average (6 seeds of paper1_reader2, expected 2; 1.9 with it)
// and every chord filter was over-confident. Not modelled: the correlation between this noise
// and the state's own prediction error over the same increments (the state integrated them
// too), which a cloned entry pose would carry.
// Cases 1 and 2 are unchanged; case 3 is replaced by the chord update for tags that get one.
//
// Measured (locsim, tests/scenarios/paper1_reader2.json, 20 runs, seeds 1-20): position RMSE
// cekf 44.8 +- 13.1 mm, cekf_ht 33.2 +- 4.7 mm, qekf 38.0, pf:1000 36.2. About 80% of the
// remaining squared error comes from the first ~10 s after global localization: on the paper's
// path (10 deg across the grid) the tags read on the true path and on its mirror image
// (heading error of the opposite sign) are the same until the path reaches the next tag
// column, so no Gaussian filter can tell the sign of the heading error before that.
// Tried and not kept (same runs, mean RMSE): iterated constraint update (3 iterations) 37.5;
// an extra border-equality update at each entry 35.5; case 2 once per pass 35.0; both 34.4;
// moment-matched two-sided chord update instead of the along-only one 34.7.
//
// Thread safety: not thread-safe (see Estimator).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string_view>

#include "core/filters/cekf.h"

namespace locd {

class CekfHt final : public Cekf {
 public:
  struct HtStats {
    int64_t chord_updates = 0;  // 2-D chord updates
    int64_t along_updates = 0;  // 1-D (ambiguous side) chord updates
    int64_t chord_skipped = 0;  // exits without a usable chord (entry unseen, curved pass)
  };

  // As Cekf::Create.
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg);
  // Kind "cekf_pass": the same chord update, but every pass over a tag gives at most one
  // constraint row besides it: at the first read, g = 0 if the estimate does not explain the
  // read (variance of the entry crossing, travel^2 / 12, when the entry was seen); at the exit
  // of a pass without a chord update, g = 0 at the exit crossing if the estimate is still
  // inside there (the row shifted by the antenna's motion since the crossing). No repeated
  // case 2 / case 3 rows (they re-use the same information in every read cycle and make the
  // covariance over-confident). A pass ends after miss_reads cycles without its tag *and*
  // once the antenna has travelled 0.1 x the region's bounding radius since the first of them
  // (a reader that misses reads at random repeats them in place; a tag left behind stays
  // unread while the antenna moves on); from that first miss on, the pass's odometry noise and
  // turn range stop growing (they belong to the path up to the exit crossing). Before
  // (2026-12-24) three random misses in a row ended a slow pass in the middle and started a
  // new one there with a wrong "entry": 20% missed reads made cekf_mh 4x worse.
  static StatusOr<std::unique_ptr<Estimator>> CreateOncePerPass(std::shared_ptr<const SiteMap> map,
                                                                const DeviceConfig& cfg);

  std::string_view kind() const override { return once_per_pass_ ? "cekf_pass" : "cekf_ht"; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override {
    return sizeof(*this) + reason_.capacity() + prev_scan_.tags.capacity() * sizeof(TagIndex);
  }
  const HtStats& ht_stats() const { return ht_stats_; }

  // For a bank of hypotheses in lockstep (CekfMh). A Head is the part of the filter's state
  // that depends on its hypothesis: pose, covariance, innovation monitor and update counters.
  // In once-per-pass mode everything else evolves from the events alone — global localization,
  // the pass bookkeeping in the local odometry frame (which tags are being passed, entries,
  // last reads, misses, the chords' odometry noise), the contacts, the time, the status and its
  // reason — as long as the filter neither diverges nor re-initializes. So a bank whose
  // hypotheses all track consistently keeps one CekfHt for that shared part (the lead, advanced
  // once per event by Follow; its own head is then meaningless) and a Head per hypothesis.
  struct Head {
    Vec3 x = Vec3::Zero();
    Mat3 P = Mat3::Zero();
    InnovationMonitor monitor;
    Stats stats;
    HtStats ht;
  };
  static constexpr int kMaxHeads = 8;  // per CorrectHeads call
  Head head() const { return {x_, P_, monitor_, stats_, ht_stats_}; }
  // A copy of this filter with head h: the complete filter of that hypothesis.
  std::unique_ptr<CekfHt> WithHead(const Head& h) const;
  // One event for the heads *h[0..n) (n <= kMaxHeads) of a bank this filter leads, before
  // Follow(e) (this filter is not changed): true iff for every j, Apply(e) on WithHead(*h[j])
  // succeeds and leaves it tracking consistently; *h[j] is then that filter's new head. False
  // (the heads unchanged) otherwise, and unless this filter tracks in once-per-pass mode. e must
  // have been validated as Apply does.
  bool PredictHeads(const OdometryIncrement& u, Head* const* h, int n) const;
  bool CorrectHeads(double t, const RfidScan& z, Head* const* h, int n) const;
  bool CorrectHeads(const PoseFix& z, Head* const* h, int n) const;
  using RfidKalmanFilter::Follow;

 private:
  // A tag being passed: its entry crossing and its last read, in the local odometry frame.
  struct Pass {
    TagIndex tag = 0;
    bool entry_known = false;
    Vec2 entry = Vec2::Zero();  // antenna position at the entry crossing (mid read period)
    double entry_travel = 0;    // antenna travel during the entry read period
    double entry_heading = 0;   // local heading at the first read
    double turn_min = 0;        // range of the local heading since, relative to entry_heading
    double turn_max = 0;
    Vec2 last = Vec2::Zero();   // antenna position at the last read
    double last_path = 0;
    int missed = 0;                   // consecutive read cycles without the tag since the last read
    Vec2 first_miss = Vec2::Zero();   // antenna position at the first of them
    // Odometry noise accumulated since the first read (local frame): the position part of
    // sum W Q W^T (xx, xy, yy) and the heading variance (th).
    double odo_xx = 0, odo_xy = 0, odo_yy = 0, odo_th = 0;
  };
  struct Passes {
    std::array<Pass, kMaxContacts> p;
    int n = 0;
  };
  // One hypothesis's measurement update during a read cycle (Update), from its prior (x, P):
  // the chord updates at exits, the once-per-pass rows, the counts.
  struct CycleUpdate {
    Vec3 x = Vec3::Zero();
    Mat3 P = Mat3::Zero();
    Constraint pass_rows[kMaxRows];
    int m_pass = 0, case2 = 0, case3 = 0;
    TagIndex chorded[kMaxContacts];
    int n_chorded = 0, n2 = 0, n1 = 0, n0 = 0;
    int m = 0;      // constraint rows applied (ApplyRows)
    Status failed;  // the chord update that failed (INTERNAL); the rest of the cycle is skipped
    bool commit() const { return m > 0 || n_chorded > 0; }
  };

  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg,
                                                     bool once_per_pass);
  CekfHt(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg, const DetectionRegion& region,
         const Options& options, bool once_per_pass)
      : Cekf(std::move(map), cfg, region, options), once_per_pass_(once_per_pass) {}
  CekfHt(const CekfHt&) = default;

  Status Update(double t, const RfidScan& z) override;
  Status FollowUpdate(double t, const RfidScan& z) override;
  // The pass bookkeeping of read cycle z (antenna at a_now) on *passes (a copy of passes_):
  // exits, then first reads and continued reads; u[0..n) are updated at each exit (ExitUpdate)
  // and first read (StartUpdate). Does not depend on the hypotheses.
  void Cycle(const RfidScan& z, const Vec2& a_now, Passes* passes, CycleUpdate* u, int n) const;
  void ExitUpdate(const Pass& ps, const Vec2& a_now, CycleUpdate* u) const;
  void StartUpdate(const Pass& p, CycleUpdate* u) const;
  // After the cycle: the constraint rows of u (once per pass: its pass rows; otherwise the
  // paper's cases 1-3 on *contacts) applied to (u->x, u->P). INTERNAL iff that failed.
  Status ApplyRows(double t, const RfidScan& z, CycleUpdate* u, Contacts* contacts) const;
  static void Count(const CycleUpdate& u, Stats* stats, HtStats* ht);
  void CommitPasses(const RfidScan& z, const Vec2& a_now, const Passes& passes);
  bool CanLead() const { return once_per_pass_ && status_ == TrackStatus::kTracking; }
  void OnTrackingStarted(double t, const RfidScan& z) override;
  void OnPredicted(const OdometryIncrement& u) override;
  void OnTrackingStopped() override;
  // Snapshot: Cekf's, then xl (3 f64), path, have_prev (bool), prev_antenna (2),
  // prev_scan (u32 count + tags), passes (u32 n, n x {tag u32, entry_known bool, entry 2,
  // entry_travel, entry_heading, turn_min, turn_max, last 2, last_path, missed u32,
  // first_miss 2, odo_xx, odo_xy, odo_yy, odo_th (state version 3; 0 from a version 2
  // state)}) and ht_stats (3 i64).
  void DoSaveState(ByteWriter& w) const override;
  Status DoLoadState(ByteReader& r) override;
  Status AdoptState(Estimator& loaded) override;

  Vec2 AntennaLocal(const Vec3& xl) const;
  // The antenna at a pass's exit crossing (between its last read and first miss), local frame,
  // and the antenna's motion since, in the current antenna frame (a_now: the antenna now).
  static Vec2 ExitCrossing(const Pass& pass);
  Vec2 SinceExit(const Pass& pass, const Vec2& a_now) const;
  // Chord update of tag `pass.tag` at its exit (pass.first_miss: the antenna at the first
  // unread cycle) into (x, P). Returns 0 (skipped), 1 (2-D) or 2 (1-D along the chord);
  // INTERNAL iff S is not positive definite.
  StatusOr<int> ChordUpdate(const Pass& pass, Vec3* x, Mat3* P) const;

  // Constant after construction.
  bool once_per_pass_ = false;  // kind "cekf_pass"

  // Filter state (local odometry frame since tracking started).
  Vec3 xl_ = Vec3::Zero();
  double path_ = 0;
  bool have_prev_ = false;
  Vec2 prev_antenna_ = Vec2::Zero();
  RfidScan prev_scan_;
  Passes passes_;
  HtStats ht_stats_;
};

}  // namespace locd
