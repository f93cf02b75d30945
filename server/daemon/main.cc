// locd: the localization daemon (docs/operations.md). This file is the composition root: it
// wires the daemon library (server/, LocdServer) and, for --demo, the simulated fleet of
// clients/demo, which streams into the daemon over real gRPC like any other client.
#include <cstdlib>
#include <pthread.h>
#include <signal.h>

#include <cstdio>
#include <iostream>
#include <random>

#include <spdlog/spdlog.h>

#include "clients/demo/demo_fleet.h"
#include "server/config.h"
#include "server/demo.h"
#include "server/server.h"

namespace {

std::string RandomKey(const char* prefix) {
  std::random_device rd;
  static const char* kHex = "0123456789abcdef";
  std::string k = prefix;
  for (int i = 0; i < 40; ++i) k.push_back(kHex[rd() & 15]);
  return k;
}

// What the demo fleet streams into: the demo tenant ProvisionDemo created on this daemon.
locd::demo::FleetTarget FleetTargetOf(const locd::server::DemoSetup& setup) {
  locd::demo::FleetTarget t;
  t.address = setup.address;
  t.key = setup.key;
  t.site_name = setup.site_name;
  t.map = setup.map;
  for (const auto& d : setup.devices) t.devices.push_back({d.id, d.kind == locd::DeviceKind::kVehicle, d.config});
  return t;
}

std::string Join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ",") + x;
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace locd::server;
  LocdConfig cfg;
  std::string message;
  const int rc = ParseConfig(argc, argv, ProcessEnvironment(), &cfg, &message);
  if (rc >= 0) {
    (rc == 0 ? std::cout : std::cerr) << message << std::endl;
    return rc;
  }
  SetupLogging(cfg.log_format, cfg.log_level);

  // Block the shutdown signals in every thread (gRPC's included); a sigwait below takes them.
  sigset_t sigs;
  sigemptyset(&sigs);
  sigaddset(&sigs, SIGTERM);
  sigaddset(&sigs, SIGINT);
  pthread_sigmask(SIG_BLOCK, &sigs, nullptr);
  signal(SIGPIPE, SIG_IGN);

  if (cfg.demo && cfg.server.admin_key.empty() && !cfg.server.insecure_dev) {
    // The global admin key is not logged (logs are shipped and kept); the demo's own tenant
    // key is printed in the banner. An operator who needs the global admin passes --admin-key.
    cfg.server.admin_key = RandomKey("locd_admin_");
    spdlog::info("--demo without --admin-key: generated a bootstrap global admin key (not shown; pass "
                 "--admin-key to choose one)");
  }
  if (cfg.server.insecure_dev) spdlog::warn("--insecure-dev: calls without an API key act as the global admin");

  if (cfg.ephemeral)
    spdlog::warn("EPHEMERAL MODE{}: all state is in memory only; a restart forgets every tenant, key, site, "
                 "device, pose and history (pass --data-dir DIR to keep it)",
                 cfg.demo ? " (--demo without --data-dir)" : "");
  else
    spdlog::info("data dir '{}', --sync {}", cfg.server.data_dir,
                 cfg.server.sync == SyncMode::kAlways ? "always"
                 : cfg.server.sync == SyncMode::kNone ? "none"
                                                      : "interval:" + std::to_string(cfg.server.sync_interval.count()));

  LocdServer server(cfg.server);
  locd::Status st = server.Start();
  if (!st.ok()) {
    spdlog::error("cannot start: {}", st.ToString());
    // Exit codes (docs/operations.md): 2 configuration / precondition (e.g. the data dir is in
    // use by another locd), 3 the data dir is corrupt or unreadable, 1 anything else.
    if (st.code() == locd::StatusCode::kFailedPrecondition) return 2;
    if (st.code() == locd::StatusCode::kInternal) return 3;
    return 1;
  }
  spdlog::info("locd listening on {} (port {}, {}, workers={}, reorder window {} ms, filters: {})", cfg.server.listen,
               server.port(), cfg.server.tls_cert_pem.empty() ? "plaintext" : "TLS", cfg.server.engine.workers,
               cfg.server.engine.pipeline.reorder_window_ns / 1'000'000, Join(AvailableFilterKinds()));
  if (!cfg.server.http_listen.empty())
    spdlog::info("HTTP on {} (port {}): /metrics, the web map at /", cfg.server.http_listen, server.http_port());

  std::unique_ptr<locd::demo::DemoFleetRunner> fleet;
  if (cfg.demo) {
    auto setup = ProvisionDemo(server, cfg.demo_options);
    if (!setup.ok()) {
      spdlog::error("--demo: {}", setup.status().ToString());
      server.Shutdown();
      return 1;
    }
    auto f = locd::demo::DemoFleetRunner::Start(FleetTargetOf(*setup));
    if (!f.ok()) {
      spdlog::error("--demo: cannot start the simulated fleet: {}", f.status().ToString());
    } else {
      fleet = std::move(f).value();
      spdlog::info("demo fleet: {} devices streaming to {} over gRPC", setup->devices.size(), setup->address);
    }
    std::cout << DemoBanner(*setup) << std::flush;
  }

  int sig = 0;
  sigwait(&sigs, &sig);
  spdlog::info("received {}, shutting down", sig == SIGTERM ? "SIGTERM" : "SIGINT");
  if (fleet) fleet->Stop();
  server.Shutdown();
  if (server.abandoned_shards() > 0) {
    // A worker is stuck in a task: its thread still uses the engine, so the process ends here
    // without running destructors. Everything acknowledged is in the log.
    spdlog::error("locd stopped with {} stuck worker(s) abandoned", server.abandoned_shards());
    spdlog::shutdown();
    std::_Exit(1);
  }
  spdlog::info("locd stopped");
  spdlog::shutdown();
  return 0;
}
