// The fixture of tests/fuzz/fuzz_util.h: a catalog over an ephemeral engine (no store, never
// given a batch), restored as recovery restores it, so no estimator is built.
#include <chrono>
#include <cstdlib>

#include "server/auth.h"
#include "server/catalog.h"
#include "server/commit_log.h"
#include "server/engine.h"
#include "server/watch_hub.h"
#include "tests/fuzz/fuzz_util.h"

namespace locd::fuzz {
namespace {

SiteMapSpec TestMapSpec() {
  SiteMapSpec m;
  m.tag_grids.push_back(TagGrid{.id_prefix = "T", .pitch = 1.0, .rows = 11, .cols = 11});
  const double aps[3][2] = {{0, 0}, {10, 0}, {5, 10}};
  for (int i = 0; i < 3; ++i) m.access_points.push_back({"ap" + std::to_string(i + 1), Vec2(aps[i][0], aps[i][1])});
  return m;
}

void Require(const Status& s, const char* what) {
  if (s.ok()) return;
  std::fprintf(stderr, "fuzz fixture: %s: %s\n", what, s.ToString().c_str());
  std::abort();
}

}  // namespace

// Everything the site needs, kept reachable from a global (so LeakSanitizer does not report
// it) and never destroyed: the engine's threads must outlive every input.
struct Fixture {
  server::WatchHub hub{server::WatchHub::Options{}};
  server::CommitLog log{nullptr, server::SyncMode{}, std::chrono::milliseconds(10), 0};
  server::Engine engine{[] {
                          server::EngineOptions eo;
                          eo.workers = 1;
                          return eo;
                        }(),
                        &hub, &log, nullptr};
  server::KeyStore keys;
  server::Catalog catalog{&engine, &hub, &keys, nullptr};
  FuzzSite site;
};
Fixture* fixture = nullptr;

const FuzzSite& TheSite() {
  static const bool built = [] {
    fixture = new Fixture();
    server::Catalog& catalog = fixture->catalog;
    auto map = SiteMap::Create(TestMapSpec());
    Require(map.status(), "map");
    catalog.RestoreTenant({"acme", "ACME", 0});
    Require(catalog.RestoreSite("acme", "dc", "DC", 0, server::MapInfo{*map, 1, 0}), "site");
    DeviceSpec vehicle;
    vehicle.kind = DeviceKind::kVehicle;
    DeviceSpec handheld;
    handheld.kind = DeviceKind::kHandheld;
    Require(catalog.RestoreDevice("acme", "dc", "agv-1", vehicle, 0, 0, 1).status(), "agv-1");
    Require(catalog.RestoreDevice("acme", "dc", "hh-1", handheld, 0, 0, 2).status(), "hh-1");
    auto s = catalog.FindSite("acme", "dc");
    Require(s.status(), "find site");
    fixture->site = FuzzSite{*map, *s};
    return true;
  }();
  (void)built;
  return fixture->site;
}

}  // namespace locd::fuzz
