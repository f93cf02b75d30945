// Qekf (kind "qekf"): the Quantized EKF of paper 1, section IV-B (Curry's Gaussian fit).
//
// A read of tag T_i is a quantized position measurement: z_i is in A, replaced by the
// moments (mu, Sigma) of the uniform distribution over A (QuantizedFit). With
// z^_i = h(x, t_i, 0):
//   z^_i in A      -> the read was predicted, no update;
//   z^_i not in A  -> EKF update (eqs. 10-12):
//     K  = P H^T (H P H^T + V (R + Sigma) V^T)^-1,   H = dh/dx, V = dh/dv = I (v additive on z)
//     x+ = x + K (mu - h(x, t_i, 0))
//     P+ = (I - K H) P   (computed in the equal Joseph form; gain by LDLT solve)
// Several tags read in one cycle are stacked into one update. Read cycles without tags carry
// no information for the QEKF.
//
// Thread safety: not thread-safe (see Estimator).
#pragma once

#include <cstdint>
#include <memory>
#include <string_view>

#include "core/common/status.h"
#include "core/filters/rfid_kalman_filter.h"

namespace locd {

class Qekf final : public RfidKalmanFilter {
 public:
  struct Stats {
    int64_t updates = 0;      // read cycles with an update
    int64_t tag_updates = 0;  // tags used in updates
  };
  static constexpr int kMaxTags = 8;  // tags per update; further tags of one cycle are ignored

  // FAILED_PRECONDITION "site map has no RFID tags" for a map without tags; INVALID_ARGUMENT
  // for a bad reader or odometry configuration (see ValidateRfidSetup).
  static StatusOr<std::unique_ptr<Estimator>> Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg);

  std::string_view kind() const override { return "qekf"; }
  std::unique_ptr<Estimator> Clone() const override;
  size_t MemoryBytes() const override { return sizeof(*this) + reason_.capacity(); }
  const Stats& stats() const { return stats_; }

 private:
  Qekf(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg, const DetectionRegion& region)
      : RfidKalmanFilter(std::move(map), cfg, region) {}
  Qekf(const Qekf&) = default;

  Status Update(double t, const RfidScan& z) override;
  // Snapshot: the common RFID state, then stats (2 i64).
  void DoSaveState(ByteWriter& w) const override;
  Status DoLoadState(ByteReader& r) override;
  Status AdoptState(Estimator& loaded) override;

  Stats stats_;
};

}  // namespace locd
