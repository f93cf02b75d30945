// DeadReckoning (kind "odometry"): paper 1's odometry-only baseline. Two-tag global
// localization (eq. 13) gives the start pose; afterwards only the motion update runs
// (eqs. 21-22) and read cycles are validated but otherwise ignored.
//
// Thread safety: not thread-safe (see Estimator).
#pragma once

#include <memory>
#include <string_view>

#include "core/common/status.h"
#include "core/filters/rfid_kalman_filter.h"

namespace locd {

class DeadReckoning final : public RfidKalmanFilter {
 public:
  // FAILED_PRECONDITION "site map has no RFID tags" for a map without tags; INVALID_ARGUMENT
  // for a bad reader or odometry configuration (see ValidateRfidSetup).
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg);

  std::string_view kind() const override { return "odometry"; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override { return sizeof(*this) + reason_.capacity(); }

 private:
  DeadReckoning(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg, const DetectionRegion& region)
      : RfidKalmanFilter(std::move(map), cfg, region) {}
  DeadReckoning(const DeadReckoning&) = default;

  Status Update(double t, const RfidScan& z) override { return Status::Ok(); }
  // The odometry-only baseline reports a divergence but does not re-localize.
  bool RecoversFromInnovations() const override { return false; }
  Status AdoptState(Estimator& loaded) override;
};

}  // namespace locd
