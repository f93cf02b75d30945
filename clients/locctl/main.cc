// locctl: the command-line client of locd.
//   locctl --server HOST:PORT --key KEY <verb> ...   (or LOCD_SERVER, LOCD_KEY)
// Verbs: apply, get, list, watch, top, set-pose, history, delete, backup, calibrate, health, replay,
// simulate, webhook. --json on every verb.
// docs/clients.md is the manual.
#include <CLI/CLI.hpp>

#include <cstdlib>
#include <iostream>

#include "clients/locctl/commands.h"
#include "clients/locctl/webhook_commands.h"

int main(int argc, char** argv) {
  using namespace locd::locctl;
  CLI::App app{"locctl: command-line client of the locd localization daemon"};
  app.require_subcommand(1);
  app.fallthrough();
  GlobalFlags g;
  g.conn.server = "127.0.0.1:50051";
  app.add_option("--server,-s", g.conn.server, "HOST:PORT of locd")->envname("LOCD_SERVER")->capture_default_str();
  app.add_option("--key,-k", g.conn.key, "API key (sent as authorization: Bearer KEY)")->envname("LOCD_KEY");
  app.add_option("--tenant", g.conn.tenant, "x-tenant for calls that name no tenant")->envname("LOCD_TENANT");
  app.add_flag("--tls", g.conn.tls, "use TLS")->envname("LOCD_TLS");
  app.add_option("--tls-ca", g.conn.ca_file, "PEM file of the CA that signed the server certificate")->envname("LOCD_TLS_CA");
  app.add_option("--tls-cert", g.conn.cert_file, "client certificate (PEM) for mutual TLS")->envname("LOCD_TLS_CERT");
  app.add_option("--tls-key", g.conn.key_file, "client private key (PEM) for mutual TLS")->envname("LOCD_TLS_KEY");
  app.add_option("--tls-server-name", g.conn.server_name_override, "server name to verify instead of HOST");
  app.add_option("--timeout", g.timeout_s, "deadline of unary calls, s")->capture_default_str();
  app.add_flag("--json", g.json, "print JSON (one object, or JSON lines for streams)");

  ApplyFlags af;
  auto* apply = app.add_subcommand("apply", "create or update tenants, sites, maps and devices from a YAML/JSON file");
  apply->add_option("file", af.file, "the file (docs/clients.md, deploy/examples/warehouse.yaml)")->required();
  apply->add_flag("--dry-run", af.dry_run, "parse and list what would be applied (and, with --prune, deleted)");
  apply->add_flag("--prune", af.prune,
                  "also delete the devices of the file's sites and the sites of its tenants that the file does not "
                  "declare");

  GetFlags gf;
  auto* get = app.add_subcommand("get", "show a device's pose (or config/stats), a site, a map or a tenant");
  get->add_option("name", gf.name, "resource name, e.g. tenants/t/sites/s/devices/d")->required();
  get->add_flag("--config", gf.config, "device: show its configuration");
  get->add_flag("--stats", gf.stats, "device: show its ingest counters");

  ListFlags lf;
  auto* list = app.add_subcommand("list", "list the fleet of a site (poses), the sites of a tenant, or tenants");
  list->add_option("parent", lf.parent, "tenants/t/sites/s (fleet), tenants/t (sites), or nothing (tenants)");
  list->add_option("--kind", lf.kind, "vehicle or handheld");
  list->add_option("--zone", lf.zone, "only devices inside this zone");
  list->add_option("--bbox", lf.bbox, "only devices inside xmin,ymin,xmax,ymax (m)");
  list->add_option("--status", lf.status, "initializing, tracking or diverged");
  list->add_flag("--devices", lf.devices, "list device configurations instead of poses");
  list->add_option("--at", lf.at, "fleet: every device's pose at this device time (RFC 3339 or seconds)");

  WatchFlags wf;
  auto* watch = app.add_subcommand("watch", "live poses and zone events of a site");
  watch->add_option("site", wf.site, "tenants/t/sites/s")->required();
  watch->add_option("--device", wf.devices, "only this device id (repeatable)");
  watch->add_option("--zone", wf.zones, "only this zone (repeatable)");
  watch->add_option("--max-rate", wf.max_rate_hz, "at most this many updates per device per second");
  watch->add_flag("--zone-events-only", wf.zone_events_only, "no pose updates");
  watch->add_flag("!--no-initial", wf.initial, "do not start with the current poses");
  watch->add_option("--count", wf.count, "stop after N messages");
  watch->add_option("--duration", wf.duration_s, "stop after S seconds");
  watch->add_flag("--lines", wf.lines, "one line per update instead of the live table");

  TopFlags tf;
  auto* top = app.add_subcommand("top", "a live table of a site's devices: status, pose, events/s, age");
  top->add_option("site", tf.site, "tenants/t/sites/s")->required();
  top->add_option("--interval", tf.interval_s, "seconds between refreshes")->capture_default_str();
  top->add_option("--count", tf.count, "stop after N refreshes");
  top->add_option("--sort", tf.sort, "name, rate, age, dev or status")->capture_default_str();
  top->add_option("--rows", tf.rows, "at most N rows (default: fit the terminal)");

  DeleteFlags df;
  auto* del = app.add_subcommand("delete", "delete devices, sites, tenants or API keys");
  del->add_option("names", df.names, "resource names (tenants/t, tenants/t/sites/s, .../devices/d, tenants/t/apiKeys/k)")
      ->required();
  del->add_flag("--yes,-y", df.yes, "confirm deleting a site or tenant with everything in it");

  SetPoseFlags sf;
  auto* setpose = app.add_subcommand("set-pose", "set a device's pose (like VDA 5050 initPosition)");
  setpose->add_option("device", sf.device, "tenants/t/sites/s/devices/d")->required();
  setpose->add_option("--x", sf.x, "m")->required();
  setpose->add_option("--y", sf.y, "m")->required();
  setpose->add_option("--theta", sf.theta, "rad")->capture_default_str();
  setpose->add_option("--sigma-xy", sf.sigma_xy, "position standard deviation, m")->capture_default_str();
  setpose->add_option("--sigma-theta", sf.sigma_theta, "heading standard deviation, rad")->capture_default_str();
  setpose->add_option("--covariance", sf.covariance, "full 3x3 covariance, 9 values row-major")->expected(9)->delimiter(',');
  setpose->add_option("--time", sf.time, "device time (RFC 3339 or seconds since the epoch); default: latest");

  HistoryFlags hf;
  auto* history = app.add_subcommand("history", "a device's trajectory, or its pose at a past time");
  history->add_option("device", hf.device, "tenants/t/sites/s/devices/d")->required();
  history->add_option("--at", hf.at, "pose at this device time");
  history->add_option("--start", hf.start, "trajectory from this device time");
  history->add_option("--end", hf.end, "trajectory up to this device time");
  history->add_option("--max-points", hf.max_points, "at most N poses");

  BackupFlags bf;
  auto* backup = app.add_subcommand("backup", "write a consistent copy of the daemon's data dir to DIR (on the server)");
  backup->add_option("directory", bf.directory, "directory on the server's filesystem; must not exist")->required();

  CalibrateFlags cf;
  auto* calibrate = app.add_subcommand("calibrate", "calibrate a site's access points (and radio map) from survey samples");
  calibrate->add_option("site", cf.site, "tenants/t/sites/s")->required();
  calibrate->add_option("samples", cf.samples, "samples file (JSON Lines: x, y, ap_id, rssi_dbm; locsim survey)")->required();
  calibrate->add_option("--radio-map-pitch", cf.radio_map_pitch, "also build the site's radio map on a grid of this pitch, m");
  calibrate->add_flag("--apply", cf.apply, "store the result in the site's map (a new revision)");

  HealthFlags hcf;
  auto* health = app.add_subcommand("health", "grpc.health.v1 Check (no key needed): exit 0 iff SERVING");
  health->add_option("--service", hcf.service, "service name, e.g. locd.v1.Ingest (default: the whole server)");

  ReplayFlags rf;
  auto* replay = app.add_subcommand("replay", "stream a locsim event log into the daemon");
  replay->add_option("log", rf.log, "JSON Lines event log (locsim record)")->required();
  replay->add_option("--site", rf.site, "tenants/t/sites/s whose devices receive the events")->required();
  replay->add_option("--device", rf.device_map, "map a log device id to a site device: LOGDEV=DEVICE (repeatable)");
  replay->add_flag("--realtime", rf.realtime, "pace the events by their timestamps");
  replay->add_option("--speed", rf.speed, "with --realtime: speed factor")->capture_default_str();
  replay->add_option("--batch-events", rf.batch_events, "events per batch")->capture_default_str();
  replay->add_flag("--no-flush", rf.no_flush, "do not ask the server to flush its reorder buffers at the end");
  replay->add_flag("--progress", rf.progress, "progress line on stderr also when it is not a terminal or with --json");

  SimulateFlags mf;
  auto* sim = app.add_subcommand("simulate", "load generator: a simulated fleet at the sensors' native rates");
  sim->add_option("--vehicles", mf.vehicles, "vehicles (odometry 333 Hz + RFID 50 Hz)")->capture_default_str();
  sim->add_option("--handhelds", mf.handhelds, "handhelds (IMU 10 Hz + Wi-Fi 1 Hz)")->capture_default_str();
  sim->add_option("--duration", mf.duration_s, "seconds of streaming (0 = provision only)")->capture_default_str();
  sim->add_option("--warmup", mf.warmup_s,
                  "seconds streamed first and left out of the rates and latencies (steady state: the fleet's "
                  "start-up, e.g. every vehicle's global localization, is not in the figures)")
      ->capture_default_str();
  sim->add_option("--tenant", mf.tenant, "tenant of the generated site (created if missing)")->capture_default_str();
  sim->add_option("--site", mf.site, "site name (default tenants/<tenant>/sites/sim-<pid>)");
  sim->add_flag("--no-provision", mf.no_provision, "do not create the site and devices (they exist, or the target is the bare sink)");
  sim->add_flag("--keep", mf.keep, "keep the site and devices at the end");
  sim->add_option("--streams", mf.streams, "generator threads, one stream each (default min(4, devices))");
  sim->add_option("--batch-interval", mf.batch_interval_s, "seconds of events per batch per device")->capture_default_str();
  sim->add_option("--max-inflight", mf.max_inflight, "unacknowledged batches per stream")->capture_default_str();
  sim->add_option("--vehicle-filter", mf.vehicle_filter, "filter of the vehicles (cekf, qekf, pf:N, odometry)");
  sim->add_option("--handheld-filter", mf.handheld_filter, "filter of the handhelds (ekf_wifi, ekf_wifi:unconstrained)");
  sim->add_flag("--watch-latency", mf.watch_latency, "also measure latency from ingest to a watcher");
  sim->add_option("--extra-watchers", mf.extra_watchers,
                  "open N more Watch streams on the site on their own connection; they never read (stalled "
                  "subscribers) unless --extra-watchers-read")
      ->capture_default_str();
  sim->add_flag("--extra-watchers-read", mf.extra_watchers_read, "the extra watchers read every update");
  sim->add_option("--seed", mf.seed, "route and noise seed")->capture_default_str();
  sim->add_option("--noise", mf.noise, "sensor noise scale (0 = noiseless)")->capture_default_str();
  sim->add_flag("--progress", mf.progress, "progress line on stderr also when it is not a terminal or with --json");

  auto run_webhook = AddWebhookCommands(&app, &g);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  if (apply->parsed()) return RunApply(g, af);
  if (get->parsed()) return RunGet(g, gf);
  if (list->parsed()) return RunList(g, lf);
  if (watch->parsed()) return RunWatch(g, wf);
  if (top->parsed()) return RunTop(g, tf);
  if (del->parsed()) return RunDelete(g, df);
  if (setpose->parsed()) return RunSetPose(g, sf);
  if (history->parsed()) return RunHistory(g, hf);
  if (replay->parsed()) return RunReplay(g, rf);
  if (backup->parsed()) return RunBackup(g, bf);
  if (calibrate->parsed()) return RunCalibrate(g, cf);
  if (health->parsed()) return RunHealth(g, hcf);
  if (sim->parsed()) return RunSimulate(g, mf);
  if (int rc = run_webhook(); rc >= 0) return rc;
  return 2;
}
