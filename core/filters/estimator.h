// Estimator: the thin base of every per-device filter. It does the bookkeeping
// (time ordering, input validation common to all filters, status) and dispatches to
// Predict/Correct overrides. A subclass implements only the events it understands.
//
// Contract: every public mutator either succeeds or returns an error and leaves the
// estimator exactly as it was (validate first, then mutate; or compute into temporaries
// and commit at the end). A numerical failure (non-finite state, covariance not positive
// definite) is returned as INTERNAL, the previous state is kept, and status() becomes
// kDiverged with the reason until the filter re-initializes (RFID filters: two-tag global
// localization again; Wi-Fi: SetPose or re-initialization from scans).
//
// Snapshots: SaveState / LoadState write and restore the full dynamic state (format in
// docs/formats.md, "Estimator state (snapshots)"), so that a restarted daemon continues
// every device's filter bit for bit: an estimator restored from a snapshot gives exactly the
// outputs the saved one would have given for the same later events.
//
// Thread safety: not thread-safe; one device's estimator is owned by one worker thread.
#pragma once

#include <Eigen/Cholesky>
#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <string_view>
#include <typeinfo>

#include "core/common/geometry.h"
#include "core/common/status.h"
#include "core/events/events.h"

namespace locd {

enum class TrackStatus { kInitializing, kTracking, kDiverged };
const char* TrackStatusName(TrackStatus s);  // "initializing", "tracking", "diverged"

class ByteReader;
class ByteWriter;

struct Estimate {
  double t = 0;                  // time of the last applied event
  Vec3 pose = Vec3::Zero();      // x, y (m), theta (rad, wrapped to [-pi, pi))
  Mat3 cov = Mat3::Zero();       // covariance of pose
  bool has_velocity = false;     // true for filters with a velocity state (ekf_wifi)
  Vec2 velocity = Vec2::Zero();  // site frame, m/s
  Mat2 velocity_cov = Mat2::Zero();
  TrackStatus status = TrackStatus::kInitializing;
  std::string reason;  // why: e.g. "waiting for a second distinct tag"
};

class Estimator {
 public:
  // Snapshot record header: magic "LCDS" (little-endian u32) and format version.
  static constexpr uint32_t kStateMagic = 0x5344434c;
  // 2: innovation monitor, rolling fixes, cekf_ht passes (issue 9); 3: the odometry covariance of
  // cekf_ht's passes; 4: pf_wifi's per-particle motion modes. LoadState reads versions
  // kOldestStateVersion..kStateVersion.
  static constexpr uint32_t kStateVersion = 4;
  static constexpr uint32_t kOldestStateVersion = 2;

  virtual ~Estimator() = default;

  // Applies one resolved event. Rejects (INVALID_ARGUMENT) a timestamp before the last
  // applied event's, or not after the last event of the same sensor (zero or negative step).
  // An update that exceeds the per-event work budget (core/common/work_budget.h) is aborted:
  // RESOURCE_EXHAUSTED, and the estimator is reset.
  Status Apply(const ResolvedEvent& e);

  // Manual pose (like VDA 5050 initPosition): validated (finite, cov symmetric positive
  // definite); status becomes tracking. The same work budget as Apply.
  Status SetPose(double t, const Vec3& pose, const Mat3& cov);

  // Forgets everything: back to initializing, as newly constructed.
  void Reset();

  virtual Estimate estimate() const = 0;
  virtual std::string_view kind() const = 0;
  virtual std::unique_ptr<Estimator> Clone() const = 0;
  // Bytes owned by this instance (sizeof plus heap), for the memory report.
  virtual size_t MemoryBytes() const = 0;

  double last_time() const { return last_t_; }

  // Readings the filter's innovation gate dropped since it was created or Reset (Wi-Fi kinds
  // with FilterConfig::wifi_gate_chi2 > 0; 0 for the others).
  virtual uint64_t gated_readings() const { return 0; }

  // Appends to *out a snapshot of the full dynamic state: magic, version, kind(), the time
  // bookkeeping of Apply, then the filter's own state (everything that can influence a later
  // output; not the configuration or the map, which LoadState's caller supplies).
  void SaveState(std::string* out) const;

  // Restores a snapshot written by SaveState. *this must have been created for the same kind,
  // configuration and map as the saved estimator (the daemon calls MakeEstimator with the
  // stored DeviceConfig); afterwards it behaves bit for bit as the saved one would have.
  // Returns INVALID_ARGUMENT for a record of another format, of another version ("estimator
  // state version 2, this build reads 1"), of another kind ("state of kind 'pf' cannot be
  // loaded into 'cekf'"), a truncated or corrupt record (non-finite values, bad enum values,
  // trailing bytes), or one that does not fit the configuration or the map (PF particle
  // count, tag or access point indices); UNIMPLEMENTED for an estimator without snapshot
  // support. On error the estimator is unchanged.
  Status LoadState(std::string_view in);

 protected:
  Estimator() = default;
  Estimator(const Estimator&) = default;
  // Protected: assignment through a base reference would slice. Used by AdoptState.
  Estimator& operator=(const Estimator&) = default;

  // Snapshot hooks, called by SaveState / LoadState after the common header.
  //
  // DoSaveState appends the subclass's dynamic state. DoLoadState reads it back; it runs on a
  // scratch Clone() of the estimator being restored, so it may assign members as it decodes
  // and give up half-way. It validates everything (finiteness, enum values, counts against
  // the configuration, indices against the map) and returns INVALID_ARGUMENT naming the
  // field, or r.status() for what the reader detected (truncation). After it succeeded,
  // AdoptState(scratch) makes *this a copy of the scratch object, which has the same dynamic
  // type (CheckAdoptable); every class with own state overrides all three.
  //
  // Defaults: DoSaveState writes nothing, DoLoadState and AdoptState return UNIMPLEMENTED
  // ("filter 'x' does not support state snapshots").
  virtual void DoSaveState(ByteWriter& w) const {}
  virtual Status DoLoadState(ByteReader& r);
  virtual Status AdoptState(Estimator& loaded);
  // OK iff *this and `loaded` are both exactly of class `cls` (so that an AdoptState that
  // assigns as `cls` copies everything); INTERNAL otherwise (a subclass without its own
  // AdoptState).
  Status CheckAdoptable(const std::type_info& cls, const Estimator& loaded) const;

  // Default implementations return FAILED_PRECONDITION naming the filter and sensor.
  virtual Status Predict(double t, const OdometryIncrement& u);
  virtual Status Predict(double t, double dt, const ImuIncrement& u);  // dt <= 0: first sample
  virtual Status Correct(double t, const RfidScan& z);
  virtual Status Correct(double t, const WifiScan& z);
  // An absolute pose fix (core/events/pose_fix.h), validated; each algorithm fuses it with
  // PoseFixModel (core/models/pose_fix_model.h).
  virtual Status Correct(double t, const PoseFix& z);
  // Resets and returns the RESOURCE_EXHAUSTED of an aborted update.
  Status BudgetExceeded(const char* what);
  virtual Status DoSetPose(double t, const Vec3& pose, const Mat3& cov) = 0;
  virtual void DoReset() = 0;

  // Returns OK iff P is finite, symmetric (relative 1e-6), has positive diagonal and a
  // successful LDLT with non-negative pivots; otherwise INTERNAL with the reason.
  // Fixed-size matrices are checked without heap allocation.
  template <typename Derived>
  static Status CheckCovariance(const Eigen::MatrixBase<Derived>& P);

  // While DoLoadState runs: the version of the state being read (kStateVersion otherwise).
  uint32_t loading_version() const { return loading_version_; }

 private:
  uint32_t loading_version_ = kStateVersion;
  static constexpr double kNever = -std::numeric_limits<double>::infinity();
  double last_t_ = kNever;
  // Per sensor (variant index): time of its last applied event. Snapshots store the first
  // kStoredSensorTimes (the sensors of state version 2, odometry, imu, rfid, wifi); a sensor
  // registered since is not a motion increment (its time is never read: static_assert in the
  // .cc) and starts at kNever after a restore.
  static constexpr size_t kStoredSensorTimes = 4;
  std::array<double, kSensorCount> last_sensor_t_ = MakeNever();
  static constexpr std::array<double, kSensorCount> MakeNever() {
    std::array<double, kSensorCount> a{};
    for (double& v : a) v = kNever;
    return a;
  }
};

template <typename Derived>
Status Estimator::CheckCovariance(const Eigen::MatrixBase<Derived>& P) {
  using M = Eigen::Matrix<double, Derived::RowsAtCompileTime, Derived::ColsAtCompileTime>;
  const M Pm = P;
  if (!Pm.allFinite()) return Status::Internal("covariance has non-finite entries");
  const double scale = 1.0 + Pm.cwiseAbs().maxCoeff();
  if (!(Pm - Pm.transpose()).isZero(1e-6 * scale)) return Status::Internal("covariance is not symmetric");
  for (Eigen::Index i = 0; i < Pm.rows(); ++i)
    if (!(Pm(i, i) > 0)) return Status::Internal("covariance diagonal " + std::to_string(i) + " is not positive");
  Eigen::LDLT<M> ldlt(Pm);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().array() >= -1e-12 * scale).all())
    return Status::Internal("covariance is not positive semi-definite");
  return Status::Ok();
}

}  // namespace locd
