#include "core/filters/device_config.h"

#include <Eigen/Cholesky>
#include <cmath>
#include <string>

#include "core/common/text.h"
#include "core/filters/filter_spec.h"

namespace locd {

namespace {

Status Finite(double v, const std::string& field) {
  if (!std::isfinite(v)) return Status::InvalidArgument(field + ": not finite");
  return Status::Ok();
}
// (0, max]
Status Positive(double v, double max, const std::string& field) {
  if (!std::isfinite(v) || !(v > 0)) return Status::InvalidArgument(field + ": must be finite and > 0");
  if (v > max) return Status::InvalidArgument(field + ": must be <= " + FormatNumber(max));
  return Status::Ok();
}
// [0, max]
Status NonNegative(double v, double max, const std::string& field) {
  if (!std::isfinite(v) || v < 0) return Status::InvalidArgument(field + ": must be finite and >= 0");
  if (v > max) return Status::InvalidArgument(field + ": must be <= " + FormatNumber(max));
  return Status::Ok();
}

std::string At(const char* field, int i) { return std::string(field) + "[" + std::to_string(i) + "]"; }

}  // namespace

Status ValidateDeviceConfig(const DeviceConfig& cfg) {
  const RfidReaderConfig& r = cfg.reader;
  LOCD_RETURN_IF_ERROR(Finite(r.antenna.x, "rfid_reader.antenna"));
  LOCD_RETURN_IF_ERROR(Finite(r.antenna.y, "rfid_reader.antenna"));
  LOCD_RETURN_IF_ERROR(Finite(r.antenna.theta, "rfid_reader.antenna"));
  if (std::hypot(r.antenna.x, r.antenna.y) > kMaxAntennaOffset)
    return Status::InvalidArgument("rfid_reader.antenna: offset from the vehicle origin must be <= " +
                                   FormatNumber(kMaxAntennaOffset) + " m");
  if (r.shape == DetectionShape::kCircle) {
    LOCD_RETURN_IF_ERROR(Positive(r.radius, kMaxReaderSize, "rfid_reader.radius"));
  } else {
    LOCD_RETURN_IF_ERROR(Positive(r.width, kMaxReaderSize, "rfid_reader.width"));
    LOCD_RETURN_IF_ERROR(Positive(r.height, kMaxReaderSize, "rfid_reader.height"));
  }
  const Mat2& R = r.R;
  if (!R.allFinite()) return Status::InvalidArgument("rfid_reader.measurement_covariance: not finite");
  if (std::fabs(R(0, 1) - R(1, 0)) > 1e-12 * (1.0 + R.cwiseAbs().maxCoeff()))
    return Status::InvalidArgument("rfid_reader.measurement_covariance: not symmetric");
  if (Eigen::LLT<Mat2>(R).info() != Eigen::Success || !(R(0, 0) > 0) || !(R(1, 1) > 0))
    return Status::InvalidArgument("rfid_reader.measurement_covariance: not positive definite");
  if (R.diagonal().maxCoeff() > kMaxVariance)
    return Status::InvalidArgument("rfid_reader.measurement_covariance: must be <= " + FormatNumber(kMaxVariance));
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j)
      LOCD_RETURN_IF_ERROR(NonNegative(cfg.odometry.alpha(i, j), kMaxVariance, At("odometry_noise.alpha", i * 4 + j)));
  // IMU and model noise: >= 0. A zero entry is a modelling choice (that part of the model is
  // trusted exactly); the covariance stays positive definite because the prior sigma0 is > 0
  // and every Wi-Fi reading has R > 0. The daemon's catalog has always accepted zeros, so
  // devices stored with them must still recover; the Wi-Fi filters alone used to refuse them.
  for (int i = 0; i < 3; ++i)
    LOCD_RETURN_IF_ERROR(NonNegative(cfg.imu.P_diag(i), kMaxVariance, At("imu_noise.p_diag", i)));
  for (int i = 0; i < 5; ++i) {
    LOCD_RETURN_IF_ERROR(NonNegative(cfg.imu.Q_diag(i), kMaxVariance, At("imu_noise.q_diag", i)));
    LOCD_RETURN_IF_ERROR(Positive(cfg.imu.sigma0_diag(i), kMaxVariance, At("imu_noise.sigma0_diag", i)));
  }
  LOCD_RETURN_IF_ERROR(Positive(cfg.imu.nominal_dt, 10, "imu_noise.nominal_dt"));
  if (cfg.filter.particles < 1 || cfg.filter.particles > kMaxParticles)
    return Status::InvalidArgument("filter.particles: must be in [1, " + std::to_string(kMaxParticles) + "], got " +
                                   std::to_string(cfg.filter.particles));
  if (cfg.filter.miss_reads < 1 || cfg.filter.miss_reads > kMaxMissReads)
    return Status::InvalidArgument("filter.miss_reads: must be in [1, " + std::to_string(kMaxMissReads) + "], got " +
                                   std::to_string(cfg.filter.miss_reads));
  return ValidateWifiFilterConfig(cfg.filter);
}

}  // namespace locd
