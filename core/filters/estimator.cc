#include "core/filters/estimator.h"

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>
#include <memory>
#include <type_traits>
#include <variant>

#include "core/common/byte_io.h"
#include "core/common/work_budget.h"
#include "core/filters/state_io.h"

namespace locd {

const char* TrackStatusName(TrackStatus s) {
  switch (s) {
    case TrackStatus::kInitializing: return "initializing";
    case TrackStatus::kTracking: return "tracking";
    case TrackStatus::kDiverged: return "diverged";
  }
  return "unknown";
}

// Sensors added after state version 2 are not motion increments: their last times are not
// stored in snapshots, which is only sound because Apply never reads them.
static_assert(!SensorTraits<PoseFix>::kMotion && kSensorCount == 5,
              "a new sensor: a motion increment needs its time in the snapshot (state version)");

Status Estimator::Apply(const ResolvedEvent& e) {
  if (!std::isfinite(e.t)) return Status::InvalidArgument("t: not finite");
  if (e.t < last_t_)
    return Status::InvalidArgument("t: " + std::to_string(e.t) + " is before the last applied event (" +
                                   std::to_string(last_t_) + ")");
  const size_t k = e.payload.index();
  Status st;
  try {
    WorkBudget::Scope budget;
    st = std::visit(
        [&](const auto& z) -> Status {
          using T = std::decay_t<decltype(z)>;
          if constexpr (SensorTraits<T>::kMotion) {  // motion increments need a positive step
            if (e.t <= last_sensor_t_[k])
              return Status::InvalidArgument(std::string("t: zero or negative time step since the previous ") +
                                             SensorTraits<T>::kName + " sample");
          }
          if constexpr (std::is_same_v<T, OdometryIncrement>) {
            return Predict(e.t, z);
          } else if constexpr (std::is_same_v<T, ImuIncrement>) {
            return Predict(e.t, last_sensor_t_[k] == kNever ? 0.0 : e.t - last_sensor_t_[k], z);
          } else {
            return Correct(e.t, z);
          }
        },
        e.payload);
  } catch (const WorkBudgetExceeded&) {
    return BudgetExceeded("event");
  }
  if (!st.ok()) return st;
  last_t_ = e.t;
  last_sensor_t_[k] = e.t;
  return Status::Ok();
}

Status Estimator::SetPose(double t, const Vec3& pose, const Mat3& cov) {
  if (!std::isfinite(t)) return Status::InvalidArgument("t: not finite");
  if (!pose.allFinite()) return Status::InvalidArgument("pose: not finite");
  if (!cov.allFinite()) return Status::InvalidArgument("covariance: not finite");
  if (!(cov - cov.transpose()).isZero(1e-9 * (1.0 + cov.cwiseAbs().maxCoeff())))
    return Status::InvalidArgument("covariance: not symmetric");
  Eigen::LLT<Mat3> llt(cov);
  if (llt.info() != Eigen::Success)
    return Status::InvalidArgument("covariance: not positive definite");
  Vec3 p = pose;
  p.z() = WrapAngle(p.z());
  try {
    WorkBudget::Scope budget;
    LOCD_RETURN_IF_ERROR(DoSetPose(t, p, cov));
  } catch (const WorkBudgetExceeded&) {
    return BudgetExceeded("pose");
  }
  if (t > last_t_) last_t_ = t;
  return Status::Ok();
}

Status Estimator::BudgetExceeded(const char* what) {
  Reset();  // the aborted update may have left the state half-changed
  return Status::ResourceExhausted(std::string("the ") + what + " needed more than " +
                                   std::to_string(WorkBudget::kDefaultUnits) +
                                   " units of filter work (the per-event budget); the estimator was reset");
}

void Estimator::Reset() {
  DoReset();
  last_t_ = kNever;
  last_sensor_t_ = MakeNever();
}

void Estimator::SaveState(std::string* out) const {
  ByteWriter w(out);
  w.U32(kStateMagic);
  w.U32(kStateVersion);
  w.Str(kind());
  w.F64(last_t_);
  for (size_t k = 0; k < kStoredSensorTimes; ++k) w.F64(last_sensor_t_[k]);
  DoSaveState(w);
}

Status Estimator::LoadState(std::string_view in) {
  ByteReader r(in);
  uint32_t magic = 0, version = 0;
  std::string kind;
  if (!r.U32(&magic)) return r.status().WithPrefix("estimator state");
  if (magic != kStateMagic) {
    char hex[16];
    std::snprintf(hex, sizeof hex, "0x%08x", magic);
    return Status::InvalidArgument("not an estimator state (magic " + std::string(hex) + ")");
  }
  if (!r.U32(&version)) return r.status().WithPrefix("estimator state");
  if (version < kOldestStateVersion || version > kStateVersion)
    return Status::InvalidArgument("estimator state version " + std::to_string(version) + ", this build reads " +
                                   std::to_string(kOldestStateVersion) + " to " + std::to_string(kStateVersion));
  if (!r.Str(&kind)) return r.status().WithPrefix("estimator state");
  if (kind != this->kind())
    return Status::InvalidArgument("state of kind '" + kind + "' cannot be loaded into '" + std::string(this->kind()) +
                                   "'");
  std::unique_ptr<Estimator> scratch = Clone();
  ReadTime(r, &scratch->last_t_, "last event time");
  static constexpr const char* kSensor[4] = {"last odometry time", "last imu time", "last rfid time",
                                             "last wifi time"};
  scratch->last_sensor_t_ = MakeNever();
  for (size_t k = 0; k < kStoredSensorTimes; ++k)
    if (ReadTime(r, &scratch->last_sensor_t_[k], kSensor[k]) && scratch->last_sensor_t_[k] > scratch->last_t_)
      r.Fail(std::string(kSensor[k]) + " is after the last event time");
  LOCD_RETURN_IF_ERROR(r.status().WithPrefix("estimator state"));
  scratch->loading_version_ = version;
  const Status st = scratch->DoLoadState(r);
  scratch->loading_version_ = kStateVersion;
  if (!st.ok())
    return st.code() == StatusCode::kInvalidArgument ? st.WithPrefix("estimator state of kind '" + kind + "'") : st;
  if (!r.empty())
    return Status::InvalidArgument("estimator state of kind '" + kind + "': " + std::to_string(r.remaining()) +
                                   " trailing bytes");
  return AdoptState(*scratch);
}

Status Estimator::DoLoadState(ByteReader&) {
  return Status::Unimplemented("filter '" + std::string(kind()) + "' does not support state snapshots");
}

Status Estimator::AdoptState(Estimator&) {
  return Status::Unimplemented("filter '" + std::string(kind()) + "' does not support state snapshots");
}

Status Estimator::CheckAdoptable(const std::type_info& cls, const Estimator& loaded) const {
  if (typeid(*this) != cls || typeid(loaded) != cls)
    return Status::Internal("filter '" + std::string(kind()) + "': AdoptState of a base class cannot copy this class");
  return Status::Ok();
}

Status Estimator::Predict(double, const OdometryIncrement&) {
  return Status::FailedPrecondition("filter '" + std::string(kind()) + "' does not take odometry events");
}
Status Estimator::Predict(double, double, const ImuIncrement&) {
  return Status::FailedPrecondition("filter '" + std::string(kind()) + "' does not take imu events");
}
Status Estimator::Correct(double, const RfidScan&) {
  return Status::FailedPrecondition("filter '" + std::string(kind()) + "' does not take rfid events");
}
Status Estimator::Correct(double, const WifiScan&) {
  return Status::FailedPrecondition("filter '" + std::string(kind()) + "' does not take wifi events");
}
Status Estimator::Correct(double, const PoseFix&) {
  return Status::FailedPrecondition("filter '" + std::string(kind()) + "' does not take pose_fix events");
}

}  // namespace locd
