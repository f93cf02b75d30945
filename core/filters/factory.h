// Builds the estimator a device's configuration asks for.
#pragma once

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/status.h"
#include "core/filters/device_config.h"
#include "core/filters/estimator.h"
#include "core/filters/filter_spec.h"  // KnownFilterKinds, ParseFilterSpec
#include "core/map/site_map.h"

namespace locd {

// Creates the estimator for cfg.filter.kind over `map`. INVALID_ARGUMENT for an unknown
// kind or bad configuration, FAILED_PRECONDITION when the map lacks what the filter needs
// (no tags for RFID filters, no access points for ekf_wifi).
StatusOr<std::unique_ptr<Estimator>> MakeEstimator(const DeviceConfig& cfg,
                                                   std::shared_ptr<const SiteMap> map);

}  // namespace locd
