// The verbs of `locctl`. Each Run* function prints its result (a table, or JSON with --json)
// to stdout and returns the process exit code (0 ok, 1 error, 2 usage error); errors go to
// stderr as "locctl: CODE: message".
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "clients/client/connection.h"
#include "core/common/status.h"

namespace locd::locctl {

struct GlobalFlags {
  client::ConnectionOptions conn;
  bool json = false;
  double timeout_s = 30;
};

// Prints "locctl: <status>" to stderr and returns 1 (0 for OK).
int Report(const Status& s);

struct ApplyFlags {
  std::string file;
  bool dry_run = false;
  bool prune = false;  // also delete what the file's scope holds but the file does not declare
};
int RunApply(const GlobalFlags& g, const ApplyFlags& f);

struct GetFlags {
  std::string name;
  bool config = false;  // device: its configuration instead of its pose
  bool stats = false;   // device: its ingest counters
};
int RunGet(const GlobalFlags& g, const GetFlags& f);

struct ListFlags {
  std::string parent;  // "" = tenants; tenants/t = sites; tenants/t/sites/s = fleet poses
  std::string kind;
  std::string zone;
  std::string bbox;  // "xmin,ymin,xmax,ymax"
  std::string status;
  bool devices = false;  // list device configurations instead of poses
  std::string at;        // fleet: every device's pose at this time instead of the latest
};
int RunList(const GlobalFlags& g, const ListFlags& f);

struct WatchFlags {
  std::string site;
  std::vector<std::string> devices;
  std::vector<std::string> zones;
  double max_rate_hz = 0;
  bool zone_events_only = false;
  bool initial = true;
  int64_t count = 0;      // stop after this many messages (0 = no limit)
  double duration_s = 0;  // stop after this long (0 = no limit)
  bool lines = false;     // one text line per update instead of the live table
};
int RunWatch(const GlobalFlags& g, const WatchFlags& f);

struct SetPoseFlags {
  std::string device;
  double x = 0, y = 0, theta = 0;
  double sigma_xy = 0.1, sigma_theta = 0.1;
  std::vector<double> covariance;  // 9 values; overrides the sigmas
  std::string time;
};
int RunSetPose(const GlobalFlags& g, const SetPoseFlags& f);

struct HistoryFlags {
  std::string device;
  std::string at;  // pose at this time
  std::string start, end;
  int max_points = 0;
};
int RunHistory(const GlobalFlags& g, const HistoryFlags& f);

struct ReplayFlags {
  std::string log;
  std::string site;
  std::vector<std::string> device_map;  // "LOGDEV=DEVICE"
  bool realtime = false;
  double speed = 1.0;
  size_t batch_events = 1000;
  bool no_flush = false;
  bool progress = false;  // the progress line also when stderr is not a terminal / with --json
};
int RunReplay(const GlobalFlags& g, const ReplayFlags& f);

// locctl backup DIR: a consistent copy of the daemon's data dir, written by the daemon to DIR on
// its own filesystem (global admin key). Restore: start `locd --data-dir DIR` on it.
struct BackupFlags {
  std::string directory;
};
int RunBackup(const GlobalFlags& g, const BackupFlags& f);

// CalibrateRssi: A_i, n, R per access point (and with radio_map_pitch the radio map) from a
// survey's samples file (JSON Lines x, y, ap_id, rssi_dbm: `locsim survey`'s format); with
// apply, stored in the site's map as a new revision.
struct CalibrateFlags {
  std::string site;
  std::string samples;
  double radio_map_pitch = 0;
  bool apply = false;
};
int RunCalibrate(const GlobalFlags& g, const CalibrateFlags& f);

struct HealthFlags {
  std::string service;  // "" = the server as a whole
};
// grpc.health.v1.Health/Check (no key needed): prints the status; exit 0 iff SERVING, 1
// otherwise (NOT_SERVING, an unknown service, or the server cannot be reached).
int RunHealth(const GlobalFlags& g, const HealthFlags& f);

struct SimulateFlags {
  int vehicles = 10;
  int handhelds = 0;
  double duration_s = 10;
  double warmup_s = 0;          // streamed before --duration, left out of the figures
  std::string tenant = "sim";
  std::string site;             // default tenants/<tenant>/sites/sim-<pid>
  bool no_provision = false;    // devices exist already (or the target is the bare sink)
  bool keep = false;            // do not delete the site at the end
  int streams = 0;              // generator threads / streams (0 = min(4, devices))
  double batch_interval_s = 0.1;
  size_t max_inflight = 256;
  std::string vehicle_filter;   // e.g. "cekf", "pf:500"
  std::string handheld_filter;  // e.g. "ekf_wifi"
  bool watch_latency = false;   // also measure ingest -> watcher latency
  int extra_watchers = 0;       // more Watch streams on the site (a fan-out load)
  bool extra_watchers_read = false;  // they read (a live client) instead of never reading
  uint64_t seed = 1;
  double noise = 1.0;
  bool progress = false;  // the progress line also when stderr is not a terminal / with --json
};
int RunSimulate(const GlobalFlags& g, const SimulateFlags& f);

// locctl delete NAME...: deletes devices, sites (with their devices), tenants (with everything
// in them) and API keys. A site or tenant deletion names what it takes and needs --yes (or a
// "yes" typed on a terminal); without it nothing is deleted.
struct DeleteFlags {
  std::vector<std::string> names;
  bool yes = false;
};
int RunDelete(const GlobalFlags& g, const DeleteFlags& f);

// locctl top SITE: a live table of the site's devices, redrawn in place: status, pose,
// deviation range, applied events per second (from the seq advance between refreshes), age of
// the latest update, zones; a summary line (devices by status, total rate). --count N stops
// after N refreshes; --json prints one JSON object per refresh.
struct TopFlags {
  std::string site;
  double interval_s = 1.0;
  int64_t count = 0;  // refreshes (0 = until Ctrl-C)
  std::string sort = "name";  // name, rate, age, dev, status
  int rows = 0;       // 0 = fit the terminal (all rows when not a terminal)
};
int RunTop(const GlobalFlags& g, const TopFlags& f);

}  // namespace locd::locctl
