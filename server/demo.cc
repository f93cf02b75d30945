#include "server/demo.h"

#include <cctype>
#include <random>

#include "server/auth.h"
#include "server/names.h"
#include "server/server.h"

namespace locd::server {

SiteMapSpec DemoMap() {
  SiteMapSpec m;
  TagGrid g;
  g.id_prefix = "T";
  g.origin = Vec2(0, 0);
  g.pitch = 0.5;
  g.rows = 61;  // y = 0 .. 30 m
  g.cols = 81;  // x = 0 .. 40 m
  m.tag_grids.push_back(g);
  const double ap_xy[6][2] = {{2, 2}, {20, 2}, {38, 2}, {2, 28}, {20, 28}, {38, 28}};
  for (int i = 0; i < 6; ++i) {
    AccessPoint ap;
    ap.id = "02:00:00:00:00:0" + std::to_string(i + 1);
    ap.pos = Vec2(ap_xy[i][0], ap_xy[i][1]);
    ap.a_dbm = -40;
    ap.n = 3.6885;
    ap.r_db2 = 1.0;
    m.access_points.push_back(ap);
  }
  for (int i = 0; i < 3; ++i) {
    StorageArea a;
    a.id = "aisle-" + std::to_string(i + 1);
    a.xmin = 10 + 8 * i;
    a.xmax = a.xmin + 3;
    a.ymin = 5;
    a.ymax = 25;
    a.constrained = ConstrainedVelocity::kVx;
    a.sigma = 1.0;
    m.storage_areas.push_back(a);
    Zone z;
    z.id = a.id;
    z.polygon = {Vec2(a.xmin, a.ymin), Vec2(a.xmax, a.ymin), Vec2(a.xmax, a.ymax), Vec2(a.xmin, a.ymax)};
    m.zones.push_back(z);
  }
  Zone dock;
  dock.id = "dock";
  dock.polygon = {Vec2(0, 0), Vec2(6, 0), Vec2(6, 30), Vec2(0, 30)};
  m.zones.push_back(dock);
  Zone charging;
  charging.id = "charging";
  charging.polygon = {Vec2(34, 0), Vec2(40, 0), Vec2(40, 4), Vec2(34, 4)};
  m.zones.push_back(charging);
  return m;
}

StatusOr<DemoSetup> ProvisionDemo(LocdServer& server, const DemoOptions& o) {
  DemoSetup s;
  s.address = server.loopback_address();
  s.tenant = o.tenant;
  s.site = o.site;
  s.site_name = SiteResource(o.tenant, o.site);
  s.map = DemoMap();
  if (server.http_port() > 0) {
    // The host of --http-listen with the bound port (port 0 picks one); a wildcard host is
    // reached on loopback.
    std::string host = server.options().http_listen.substr(0, server.options().http_listen.rfind(':'));
    if (host == "0.0.0.0" || host == "[::]" || host == "*") host = "127.0.0.1";
    s.http_address = host + ":" + std::to_string(server.http_port());
  }
  Catalog& cat = server.catalog();
  // With a data dir the demo's state persists: a restart finds it and reuses it.
  auto exists = [](const Status& st) { return st.ok() || st.code() == StatusCode::kAlreadyExists; };
  Status st = cat.CreateTenant(o.tenant, "Demo tenant").status();
  if (!exists(st)) return st;
  st = cat.CreateSite(o.tenant, o.site, "Demo warehouse (40 m x 30 m)", &s.map).status();
  if (!exists(st)) return st;
  for (int i = 0; i < o.vehicles + o.handhelds; ++i) {
    const bool vehicle = i < o.vehicles;
    DeviceSpec spec;
    spec.kind = vehicle ? DeviceKind::kVehicle : DeviceKind::kHandheld;
    const int n = vehicle ? i + 1 : i - o.vehicles + 1;
    spec.display_name = (vehicle ? "AGV " : "Handheld ") + std::to_string(n);
    spec.config.filter.seed = static_cast<uint64_t>(i + 1);
    spec.config.filter.kind = DefaultFilterKind(spec.kind);  // DeviceConfig alone defaults to "cekf"
    const std::string id = (vehicle ? "agv-" : "hh-") + std::to_string(n);
    auto info = cat.CreateDevice(o.tenant, o.site, id, spec);
    if (info.ok()) {
      s.devices.push_back({id, info->device->name, info->spec.kind, info->spec.config});
      continue;
    }
    if (info.status().code() != StatusCode::kAlreadyExists) return info.status();
    LOCD_ASSIGN_OR_RETURN(auto dev, cat.FindDevice(o.tenant, o.site, id));
    const DeviceSpec existing = dev->spec();
    s.devices.push_back({id, dev->name, existing.kind, existing.config});
  }
  if (o.key.empty()) {
    std::string secret;
    LOCD_RETURN_IF_ERROR(server.keys().Create(o.tenant, Role::kAdmin, "demo key", &secret).status());
    s.key = secret;
  } else {
    st = server.keys().CreateWithSecret(o.tenant, Role::kAdmin, "demo key", o.key).status();
    if (!exists(st)) return st;
    s.key = o.key;
  }
  return s;
}

namespace {

// RFC 3986 percent-encoding of everything but the unreserved characters.
std::string PercentEncode(const std::string& in) {
  static const char* kHex = "0123456789ABCDEF";
  std::string out;
  for (const unsigned char c : in) {
    if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~') {
      out += static_cast<char>(c);
    } else {
      out += '%';
      out += kHex[c >> 4];
      out += kHex[c & 15];
    }
  }
  return out;
}

}  // namespace

std::string DemoMapUrl(const DemoSetup& s) {
  if (s.http_address.empty()) return "";
  return "http://" + s.http_address + "/#key=" + PercentEncode(s.key) + "&site=" + PercentEncode(s.site);
}

std::string DemoBanner(const DemoSetup& s) {
  std::string first_vehicle = "agv-1";
  for (const auto& d : s.devices)
    if (d.kind == DeviceKind::kVehicle) {
      first_vehicle = d.id;
      break;
    }
  std::string out;
  out += "locd demo is running\n";
  out += "  address: " + s.address + "\n";
  out += "  key:     " + s.key + "\n";
  out += "  site:    " + s.site_name + " (" + std::to_string(s.devices.size()) + " devices)\n";
  if (!s.http_address.empty())
    out += "  map:     " + DemoMapUrl(s) + "   (open in a browser: the live web map)\n";
  else
    out += "  map:     not served (start with --http-listen 127.0.0.1:9464 for the live web map)\n";
  out += "try:\n";
  out += "  locctl --server " + s.address + " --key " + s.key + " list " + s.site_name + "\n";
  out += "  locctl --server " + s.address + " --key " + s.key + " watch " + s.site_name + "\n";
  out += "  locctl --server " + s.address + " --key " + s.key + " get " + s.site_name + "/devices/" +
         first_vehicle + "\n";
  return out;
}

}  // namespace locd::server
