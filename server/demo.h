// The server half of --demo: ProvisionDemo creates, in-process, a demo tenant and site (tag
// grid, access points, storage areas, zones), its devices and a demo API key. The simulated
// fleet that streams into it over real gRPC lives in clients/demo (target `locd_demo_fleet`);
// the composition root of `locd` (server/daemon/main.cc) starts it with the DemoSetup below.
// server/ itself never depends on clients/. docs/architecture.md "Composition root".
//
// Thread safety: ProvisionDemo uses the server's thread-safe catalog and key store.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "core/common/status.h"
#include "core/filters/device_config.h"
#include "core/map/site_map.h"
#include "server/device.h"

namespace locd::server {

class LocdServer;

struct DemoOptions {
  std::string tenant = "demo";
  std::string site = "warehouse";
  int vehicles = 4;
  int handhelds = 2;
  std::string key;  // demo tenant admin key; empty = random ("locd_demo_" + hex)
};

struct DemoDevice {
  std::string id;    // e.g. "agv-1", "hh-1"
  std::string name;  // tenants/demo/sites/warehouse/devices/agv-1
  DeviceKind kind = DeviceKind::kVehicle;
  DeviceConfig config;  // as provisioned (effective filter kind filled in)
};

struct DemoSetup {
  std::string address;    // loopback address of the server, "127.0.0.1:PORT"
  std::string tenant;     // "demo"
  std::string site;       // "warehouse"
  std::string site_name;  // "tenants/demo/sites/warehouse"
  std::string key;        // admin key of the demo tenant (admin role: ingest + read + admin)
  std::string http_address;  // "HOST:PORT" of the web map (--http-listen, real port); "" without it
  SiteMapSpec map;        // the map the fleet must simulate on (40 m x 30 m floor)
  std::vector<DemoDevice> devices;
};

// Creates the demo tenant, site, map, devices and key on a started server. ALREADY_EXISTS if
// the tenant exists.
StatusOr<DemoSetup> ProvisionDemo(LocdServer& server, const DemoOptions& options);

// The demo map: a 40 m x 30 m floor, tag grid every 0.5 m, 6 access points, 3 aisles
// (storage areas constraining v_x), zones "dock", "aisle-1".."aisle-3", "charging".
SiteMapSpec DemoMap();

// The web map's URL for `setup`: "http://HOST:PORT/#key=KEY&site=SITE" (key and site
// percent-encoded); "" when setup.http_address is empty.
std::string DemoMapUrl(const DemoSetup& setup);

// The text `locd --demo` prints: address, key, the web map's ready-to-open URL (with
// --http-listen: http://HOST:PORT/#key=...&site=..., the key in the fragment, which the browser
// never sends) and three locctl commands to try.
std::string DemoBanner(const DemoSetup& setup);

}  // namespace locd::server
