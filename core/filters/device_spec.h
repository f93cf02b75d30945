// What an admin configures for a device: its kind, display name and DeviceConfig. Shared by the
// daemon (catalog, engine), the conversion library (proto/convert) and the clients.
//
// Thread safety: value types.
#pragma once

#include <string>

#include "core/filters/device_config.h"

namespace locd {

enum class DeviceKind { kVehicle, kHandheld };

struct DeviceSpec {
  std::string display_name;
  DeviceKind kind = DeviceKind::kVehicle;
  DeviceConfig config;  // on the server, config.filter.kind is the effective kind (defaults applied)
};

}  // namespace locd
