#include "core/filters/rfid_common.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "core/models/detection_region.h"

namespace locd {

Status ValidateRfidSetup(const SiteMap* map, const DeviceConfig& cfg) {
  LOCD_RETURN_IF_ERROR(ValidateDeviceConfig(cfg));
  if (map == nullptr) return Status::FailedPrecondition("no site map");
  if (map->tags().empty()) return Status::FailedPrecondition("site map has no RFID tags");
  return DetectionRegion::Create(cfg.reader).status();
}

Status ValidateIncrement(const OdometryIncrement& u) {
  if (!std::isfinite(u.dx)) return Status::InvalidArgument("odometry.dx: not finite");
  if (!std::isfinite(u.dy)) return Status::InvalidArgument("odometry.dy: not finite");
  if (!std::isfinite(u.dtheta)) return Status::InvalidArgument("odometry.dtheta: not finite");
  if (!std::isfinite(u.dphi_e)) return Status::InvalidArgument("odometry.dphi_e: not finite");
  return Status::Ok();
}

Status ValidateScan(const RfidScan& z, size_t num_tags) {
  auto duplicate = [&](size_t k) {
    return Status::InvalidArgument("rfid.tags[" + std::to_string(k) + "]: duplicate tag index " +
                                   std::to_string(z.tags[k]));
  };
  for (size_t k = 0; k < z.tags.size(); ++k) {
    if (z.tags[k] >= num_tags)
      return Status::InvalidArgument("rfid.tags[" + std::to_string(k) + "]: tag index " +
                                     std::to_string(z.tags[k]) + " out of range (map has " +
                                     std::to_string(num_tags) + " tags)");
  }
  // A scan holds one to a few tags: pairwise below 16, sorted (n log n) above, so a scan of
  // kMaxTagsPerScan tags costs microseconds, not a quadratic half million comparisons.
  constexpr size_t kPairwise = 16;
  if (z.tags.size() <= kPairwise) {
    for (size_t k = 1; k < z.tags.size(); ++k)
      for (size_t j = 0; j < k; ++j)
        if (z.tags[j] == z.tags[k]) return duplicate(k);
    return Status::Ok();
  }
  std::vector<std::pair<size_t, size_t>> sorted;  // (tag, position)
  sorted.reserve(z.tags.size());
  for (size_t k = 0; k < z.tags.size(); ++k) sorted.emplace_back(z.tags[k], k);
  std::sort(sorted.begin(), sorted.end());
  size_t first_dup = z.tags.size();
  for (size_t i = 1; i < sorted.size(); ++i)
    if (sorted[i].first == sorted[i - 1].first) first_dup = std::min(first_dup, sorted[i].second);
  // The same index as the pairwise check reports: the first position that repeats an earlier tag.
  if (first_dup < z.tags.size()) return duplicate(first_dup);
  return Status::Ok();
}

}  // namespace locd
