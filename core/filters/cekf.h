// Cekf (kind "cekf"): the Constrained EKF of paper 1, section IV-A, as written.
//
// A read of tag T_i means z_i = h(x, t_i) + v is in A, i.e. the inequality g(z_i) <= 0
// (eq. 7). It is enforced as the soft equality g = 0 (eq. 8), applied only while violated:
//   case 1  T_i read and g(z^_i) <= 0: no update;
//   case 2  T_i read and g(z^_i) > 0: update g = 0 (eq. 9) in every read cycle until satisfied;
//   case 3  T_i no longer read but g(z^_i) < 0 (the estimate is still in R_i): update g = 0 in
//           every read cycle until the estimate has left R_i.
// Eq. 9:  K = P G^T (G P G^T + V R V^T)^-1,  x+ = x - K g(h(x, t_i, 0)),  P+ = (I - K G) P,
// with G (eq. 15) and V (eq. 16) from DetectionRegion; P+ is computed in the algebraically
// equal Joseph form (I-KG) P (I-KG)^T + K V R V^T K^T for numerical robustness, and the gain
// by an LDLT solve. All constraints of one read cycle (several tags read, plus case-3 tags)
// are stacked into one update, linearized at the same x.
//
// "Time step k" is the read cycle: the constraints are evaluated and applied when a read
// cycle (RfidScan, possibly empty) arrives, i.e. every ~20 ms, not at every odometry sample.
//
// "No longer detected" (case 3): the filter keeps a short list of contact tags, the tags read
// recently. A contact that is missing from `miss_reads` consecutive read cycles (default 1:
// HF floor tags inside A are read with probability ~1 at 20 ms, paper 1 eq. 3; configurable
// as FilterConfig::miss_reads, spec "cekf:miss_reads=3": with 20% missed reads one miss is
// common inside A, and case 3 then pulls the estimate out of a region the vehicle is still in)
// is no longer detected; from then on case 3 applies while g(z^) < 0. The contact is dropped as soon as
// g(z^) >= 0 (the estimate left R_i), when the tag is read again (back to cases 1/2), or when
// it has not been read for `case3_horizon` seconds (default 1 s: a vehicle that stops right
// after leaving A would otherwise re-apply the same constraint forever, shrinking P without
// new information). The list holds at most kMaxContacts tags (oldest dropped first).
//
// Thread safety: not thread-safe (see Estimator).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string_view>

#include "core/common/status.h"
#include "core/filters/rfid_kalman_filter.h"

namespace locd {

class Cekf : public RfidKalmanFilter {
 public:
  struct Options {
    int miss_reads = 1;          // >= 1; FilterConfig::miss_reads
    double case3_horizon = 1.0;  // s, > 0
  };
  // The options `cfg` sets (miss_reads); INVALID_ARGUMENT "filter.miss_reads: ..." when out of
  // range.
  static StatusOr<Options> OptionsFrom(const DeviceConfig& cfg);
  // Counters for tests and diagnostics (rows = scalar constraints applied).
  struct Stats {
    int64_t updates = 0;     // read cycles in which an update was applied
    int64_t case2_rows = 0;  // constraints of read tags outside the region estimate
    int64_t case3_rows = 0;  // constraints of no-longer-read tags still inside
  };
  static constexpr int kMaxContacts = 8;

  // FAILED_PRECONDITION "site map has no RFID tags" for a map without tags; INVALID_ARGUMENT
  // for a bad reader or odometry configuration (see ValidateRfidSetup) or bad options.
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg);
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg,
                                                     const Options& options);

  std::string_view kind() const override { return "cekf"; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override { return sizeof(*this) + reason_.capacity(); }

  const Stats& stats() const { return stats_; }
  const Options& options() const { return options_; }

 protected:
  struct Contact {
    TagIndex tag = 0;
    double last_seen = 0;  // time of the last read cycle that contained the tag
    int missed = 0;        // consecutive read cycles without the tag since
  };
  struct Contacts {
    std::array<Contact, kMaxContacts> c;
    int n = 0;
    // Returns the contact of tag i, inserting it (replacing the oldest if full).
    Contact* FindOrInsert(TagIndex i);
    void Remove(int k) { c[k] = c[--n]; }
  };

  Cekf(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg, const DetectionRegion& region,
       const Options& options)
      : RfidKalmanFilter(std::move(map), cfg, region), options_(options) {}
  Cekf(const Cekf&) = default;
  Cekf& operator=(const Cekf&) = default;

  Status Update(double t, const RfidScan& z) override;
  // Snapshot: the common RFID state, then contacts (u32 n, n x {tag u32, last_seen f64,
  // missed u32}) and stats (3 i64). CekfHt chains these.
  void DoSaveState(ByteWriter& w) const override;
  Status DoLoadState(ByteReader& r) override;
  Status AdoptState(Estimator& loaded) override;
  void OnTrackingStarted(double t, const RfidScan& z) override;
  void OnTrackingStopped() override { contacts_.n = 0; }

  // Applies the stacked soft constraints g(h(x, t_k)) = target_k with variances
  // V R_k V^T + extra_var_k (eq. 9) to (x, P), in place. Returns INTERNAL iff the innovation
  // covariance is not positive definite.
  static constexpr int kMaxRows = 2 * kMaxContacts;
  // No default values: the row arrays of an update are filled before they are read (only the
  // first m rows), and are not zeroed on every read cycle and hypothesis.
  struct Constraint {
    TagIndex tag;
    double target;     // 0 in the paper
    double extra_var;  // added to V R V^T
    // The antenna's displacement since the moment the row is about, in the current antenna
    // frame (0 in the paper): the row is g(h(x, t) + shift) = target.
    Vec2 shift;
  };
  Status ApplyConstraints(const Constraint* rows, int m, Vec3* x, Mat3* P) const;

  // Updates `contacts` for read cycle z at time t and fills rows[0..) with the case-2 and
  // case-3 constraints at pose x (tags listed in skip[0..n_skip) get no case-3 row and are
  // dropped from the contacts once unread). Returns the number of rows.
  int CollectConstraints(double t, const RfidScan& z, const Vec3& x, const TagIndex* skip, int n_skip,
                         Contacts* contacts, Constraint* rows, int* case2, int* case3) const;

  // Constant after construction.
  Options options_;

  // Filter state.
  Contacts contacts_;
  Stats stats_;
};

}  // namespace locd
