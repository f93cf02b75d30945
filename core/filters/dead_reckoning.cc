#include "core/filters/dead_reckoning.h"

#include "core/filters/rfid_common.h"

namespace locd {

StatusOr<std::unique_ptr<Estimator>> DeadReckoning::Create(std::shared_ptr<const SiteMap> map,
                                                           const DeviceConfig& cfg) {
  LOCD_RETURN_IF_ERROR(ValidateRfidSetup(map.get(), cfg));
  LOCD_ASSIGN_OR_RETURN(DetectionRegion region, DetectionRegion::Create(cfg.reader));
  return std::unique_ptr<Estimator>(new DeadReckoning(std::move(map), cfg, region));
}

std::unique_ptr<Estimator> DeadReckoning::Clone() const {
  return std::unique_ptr<Estimator>(new DeadReckoning(*this));
}

Status DeadReckoning::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(DeadReckoning), loaded));
  *this = static_cast<DeadReckoning&>(loaded);
  return Status::Ok();
}

}  // namespace locd
