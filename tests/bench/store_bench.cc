// store_bench: restart time and disk use of the durable state (issue 6 §5). Not a timed test:
// it prints figures (a Markdown table) for docs/performance.md "Durable state".
//
//   build-convert/tests/store_bench [--devices 10000] [--history-size 1000]
//       [--history-interval 0.02] [--odometry-hz 50] [--rfid-hz 25] [--restarts 3]
//       [--snapshot-interval 5] [--growth-seconds 30] [--growth-devices 2000]
//       [--growth-history-interval 0.1] [--sync none|always] [--workers 2] [--dir DIR] [--keep]
//       [--restart-only]
//
// An in-process LocdServer with a fresh data dir; one site with a tag grid (the synthetic
// warehouse of `locctl simulate`, clients/client/synthetic_fleet.h); N vehicles with --filter
// (default cekf: the filter of the runs in docs/performance.md; the daemon's default is cekf_mh).
// Events go through ValidateBatch and Engine::SubmitBatch, as the gRPC edge sends them (no
// network). Phases:
//   1. fill: every vehicle drives (odometry + RFID, as fast as the daemon takes them) until its
//      history is full (history-size entries at history-interval spacing of device time);
//      snapshots off, so the log keeps every record: log bytes per million events. Then one
//      snapshot round (which writes every device's whole history) and Shutdown.
//   2. restart (--restarts times): seconds from Start() to its return (= SERVING: recovery is
//      done before it returns), seconds until every device's history is loaded; what recovery
//      restored; disk bytes (per family and the files in the dir), bytes per device.
//      --restart-only runs just this on a --dir kept from an earlier run (--keep).
//   3. log growth with snapshots on: a restart with --snapshot-interval S and the daemon's
//      default history interval, growth-devices vehicles driving at their native rate (device
//      time = wall time) for growth-seconds; the log, WAL and snapshot sizes sampled every
//      100 ms. Then the next snapshot round, half an interval more ingest, and a crash (a RocksDB
//      checkpoint without a flush while the daemon runs: the WAL as kill -9 leaves it): the
//      restart of the copy, timed, must have every event.
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <spdlog/spdlog.h>

#include "clients/client/synthetic_fleet.h"
#include "core/filters/filter_spec.h"
#include "proto/convert/convert.h"
#include "server/catalog.h"
#include "server/ingest.h"
#include "server/server.h"
#include "server/store.h"

namespace locd {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

struct Flags {
  int devices = 10000;
  size_t history_size = 1000;
  double history_interval_s = 0.02;
  double odometry_hz = 50;
  double rfid_hz = 25;
  double snapshot_interval_s = 5;
  double growth_seconds = 30;  // phase 3: wall seconds at the native rate (device time = wall time)
  int growth_devices = 2000;    // phase 3: this many of the vehicles drive (the others stand)
  double growth_history_interval_s = 0.1;  // phase 3: the daemon's default --history-interval
  int restarts = 3;
  std::string sync = "none";
  std::string filter = "cekf";  // a filter spec (core/filters/filter_spec.h)
  int workers = 2;
  int batch_devices = 16;  // devices per ingest batch
  int inflight = 32;       // batches in flight
  std::string dir;
  bool keep = false;
  bool restart_only = false;  // --dir holds a store made with --keep: only phase 2
};

double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

struct DiskUse {
  uint64_t apparent = 0;  // sum of file sizes
  uint64_t allocated = 0; // blocks on disk (du)
  uint64_t wal = 0;       // *.log files (RocksDB's write-ahead log)
  uint64_t sst = 0;       // *.sst files
};

DiskUse Du(const std::string& dir) {
  DiskUse d;
  std::error_code ec;
  for (const auto& e : fs::recursive_directory_iterator(dir, ec)) {
    struct stat st {};
    if (stat(e.path().c_str(), &st) != 0 || !S_ISREG(st.st_mode)) continue;
    d.apparent += static_cast<uint64_t>(st.st_size);
    d.allocated += static_cast<uint64_t>(st.st_blocks) * 512;
    if (e.path().extension() == ".log") d.wal += static_cast<uint64_t>(st.st_size);
    if (e.path().extension() == ".sst") d.sst += static_cast<uint64_t>(st.st_size);
  }
  return d;
}

std::string Mb(uint64_t b) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f MB", static_cast<double>(b) / 1e6);
  return buf;
}

std::string Num(double v, const char* fmt = "%.3f") {
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

struct Vehicle {
  std::string id;
  client::SyntheticDevice sim;
  uint64_t seq = 1;
};

// Feeds every vehicle up to device time `until_ns` in steps of 1 s of device time, batches of
// flags.batch_devices vehicles, at most flags.inflight batches unacknowledged.
struct FeedResult {
  uint64_t events = 0, accepted = 0, failed_batches = 0;
  double seconds = 0;
};

// `paced`: device time does not run ahead of wall time (the native rate; steps of 0.2 s).
FeedResult Feed(server::LocdServer& s, std::vector<std::unique_ptr<Vehicle>>& fleet, int64_t from_ns, int64_t until_ns,
                const Flags& f, bool paced = false) {
  FeedResult out;
  auto site = s.catalog().FindSite("bench", "hall");
  if (!site.ok()) {
    std::fprintf(stderr, "no site: %s\n", site.status().ToString().c_str());
    std::exit(1);
  }
  server::IngestLimits limits;
  limits.max_batch_events = 1'000'000;
  limits.reorder_window_ns = s.engine().options().pipeline.reorder_window_ns;
  std::mutex mu;
  std::condition_variable cv;
  int inflight = 0;
  std::atomic<uint64_t> accepted{0}, failed{0};
  const auto t0 = Clock::now();
  google::protobuf::RepeatedPtrField<v1::Event> pes;
  uint64_t batch_id = 0;
  auto last_report = t0;
  const int64_t step_ns = paced ? 200'000'000 : 1'000'000'000;
  for (int64_t step = from_ns + step_ns; ; step += step_ns) {
    const int64_t upto = std::min(step, until_ns);
    if (paced) std::this_thread::sleep_until(t0 + std::chrono::nanoseconds(upto - from_ns));
    for (size_t g = 0; g < fleet.size(); g += static_cast<size_t>(f.batch_devices)) {
      server::IngestBatch b;
      b.site = (*site)->name;
      b.batch_id = ++batch_id;
      for (size_t k = g; k < std::min(fleet.size(), g + static_cast<size_t>(f.batch_devices)); ++k) {
        Vehicle& v = *fleet[k];
        pes.Clear();
        v.sim.Generate(upto, v.id, &v.seq, &pes);
        for (const auto& pe : pes) {
          server::IngestEvent e;
          e.device = v.id;
          e.seq = pe.seq();
          auto ev = convert::EventFromProto(pe, &e.t_ns);
          if (!ev.ok()) {
            std::fprintf(stderr, "event: %s\n", ev.status().ToString().c_str());
            std::exit(1);
          }
          e.ev = std::move(ev).value();
          b.events.push_back(std::move(e));
        }
      }
      if (b.events.empty()) continue;
      out.events += b.events.size();
      auto vb = server::ValidateBatch(std::move(b), **site, limits);
      if (!vb.ok()) {
        std::fprintf(stderr, "batch: %s\n", vb.status().ToString().c_str());
        std::exit(1);
      }
      {
        std::unique_lock<std::mutex> l(mu);
        cv.wait(l, [&] { return inflight < f.inflight; });
        ++inflight;
      }
      for (;;) {
        Status st = s.engine().SubmitBatch(*vb, [&](server::IngestResult r) {
          if (r.status.ok())
            accepted += r.accepted;
          else
            ++failed;
          std::lock_guard<std::mutex> l(mu);
          --inflight;
          cv.notify_all();
        });
        if (st.ok()) break;
        if (st.code() != StatusCode::kResourceExhausted) {
          std::fprintf(stderr, "submit: %s\n", st.ToString().c_str());
          std::exit(1);
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(5));  // admission control: retry
      }
    }
    const auto now = Clock::now();
    if (Seconds(last_report, now) > 5) {
      last_report = now;
      std::fprintf(stderr, "  ... %.1f s of %.1f s device time, %.2f M events, %.0f ev/s\n",
                   static_cast<double>(upto - from_ns) * 1e-9, static_cast<double>(until_ns - from_ns) * 1e-9,
                   static_cast<double>(out.events) * 1e-6, static_cast<double>(out.events) / Seconds(t0, now));
    }
    if (upto >= until_ns) break;
  }
  std::unique_lock<std::mutex> l(mu);
  cv.wait(l, [&] { return inflight == 0; });
  out.seconds = Seconds(t0, Clock::now());
  out.accepted = accepted.load();
  out.failed_batches = failed.load();
  return out;
}

server::ServerOptions Options(const Flags& f, double snapshot_interval_s, double history_interval_s = 0) {
  server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.insecure_dev = true;
  o.data_dir = f.dir;
  o.sync = f.sync == "always" ? server::SyncMode::kAlways : server::SyncMode::kNone;
  o.engine.workers = f.workers;
  o.engine.pipeline.history_capacity = f.history_size;
  o.engine.pipeline.history_interval_ns =
      static_cast<int64_t>((history_interval_s > 0 ? history_interval_s : f.history_interval_s) * 1e9);
  o.engine.snapshot_interval = std::chrono::milliseconds(static_cast<int64_t>(snapshot_interval_s * 1000));
  o.engine.max_queued_events = 4'000'000;
  o.shutdown_grace = std::chrono::milliseconds(1000);
  return o;
}

std::vector<std::shared_ptr<server::Device>> Devices(server::LocdServer& s) {
  auto site = s.catalog().FindSite("bench", "hall");
  if (!site.ok()) return {};
  return (*site)->Devices();
}

struct Row {
  std::string what, value;
};

int Run(const Flags& f) {
  std::vector<Row> rows;
  auto row = [&](std::string what, std::string value) {
    std::fprintf(stderr, "%s: %s\n", what.c_str(), value.c_str());
    rows.push_back({std::move(what), std::move(value)});
  };
  const client::SyntheticSite site;
  client::SyntheticRates rates;
  rates.odometry_period_ns = static_cast<int64_t>(1e9 / f.odometry_hz);
  rates.rfid_period_ns = static_cast<int64_t>(1e9 / f.rfid_hz);
  const int64_t t0_ns = 1'700'000'000'000'000'000;
  std::vector<std::unique_ptr<Vehicle>> fleet;
  for (int i = 0; i < f.devices; ++i) {
    char id[32];
    std::snprintf(id, sizeof id, "veh-%05d", i + 1);
    fleet.push_back(std::unique_ptr<Vehicle>(
        new Vehicle{id, client::SyntheticDevice(site.spec(), client::SyntheticKind::kVehicle, i + 1, 1, t0_ns, rates), 1}));
  }
  // Device time to fill the history, plus 2 s.
  const int64_t fill_ns = static_cast<int64_t>((static_cast<double>(f.history_size) * f.history_interval_s + 2) * 1e9);

  // --- phase 1: provision and fill --------------------------------------------------------------
  std::fprintf(stderr, "phase 1: %d devices, %.1f s of device time each, data dir %s\n", f.devices,
               static_cast<double>(fill_ns) * 1e-9, f.dir.c_str());
  FeedResult fill;
  double shutdown_s = 0;
  if (!f.restart_only) {
    server::LocdServer s(Options(f, 0));
    Status st = s.Start();
    if (!st.ok()) {
      std::fprintf(stderr, "start: %s\n", st.ToString().c_str());
      return 1;
    }
    auto& cat = s.catalog();
    if (!cat.CreateTenant("bench", "store_bench").ok()) return 1;
    SiteMapSpec map = site.spec();
    if (!cat.CreateSite("bench", "hall", "store_bench", &map).ok()) return 1;
    const auto c0 = Clock::now();
    for (int i = 0; i < f.devices; ++i) {
      DeviceSpec spec;
      spec.kind = DeviceKind::kVehicle;
      if (Status fs = ParseFilterSpec(f.filter, &spec.config.filter); !fs.ok()) {
        std::fprintf(stderr, "--filter: %s\n", fs.ToString().c_str());
        return 1;
      }
      spec.config.filter.seed = static_cast<uint64_t>(i + 1);
      auto d = cat.CreateDevice("bench", "hall", fleet[static_cast<size_t>(i)]->id, spec);
      if (!d.ok()) {
        std::fprintf(stderr, "create device: %s\n", d.status().ToString().c_str());
        return 1;
      }
    }
    std::fprintf(stderr, "  created %d devices in %.1f s\n", f.devices, Seconds(c0, Clock::now()));
    fill = Feed(s, fleet, t0_ns, t0_ns + fill_ns, f);
    s.engine().BarrierAll();
    const auto e0 = Clock::now();
    const auto sz = s.store()->ApproximateSizes();
    const DiskUse du = Du(f.dir);
    size_t full = 0, tracking = 0;
    for (const auto& d : Devices(s)) {
      full += d->history_size() >= f.history_size;
      tracking += d->latest()->est.status == TrackStatus::kTracking;
    }
    row("phase 1: events fed (accepted)", Num(static_cast<double>(fill.events), "%.0f") + " (" +
                                               Num(static_cast<double>(fill.accepted), "%.0f") + ")");
    row("phase 1: ingest rate (in-process, no gRPC)", Num(static_cast<double>(fill.events) / fill.seconds, "%.0f") + " ev/s over " +
                                                          Num(fill.seconds, "%.1f") + " s");
    row("phase 1: devices with a full history / tracking", std::to_string(full) + " / " + std::to_string(tracking));
    row("phase 1 (snapshots off): log family (RocksDB estimate)", Mb(sz.log));
    row("phase 1 (snapshots off): log family bytes per million events",
        Mb(static_cast<uint64_t>(static_cast<double>(sz.log) / static_cast<double>(fill.events) * 1e6)));
    row("phase 1 (snapshots off): written to the WAL per million events (uncompressed)",
        Mb(static_cast<uint64_t>(static_cast<double>(du.wal) / static_cast<double>(fill.events) * 1e6)));
    row("phase 1: WAL files / SST files / dir", Mb(du.wal) + " / " + Mb(du.sst) + " / " + Mb(du.apparent));
    // The fill wrote 1000 history entries per device with snapshots off; a snapshot now writes
    // all of them (with snapshots on, each round writes only the entries made since the last).
    Status snap = s.engine().SnapshotNow();
    const double snap_s = Seconds(e0, Clock::now());
    if (!snap.ok()) std::fprintf(stderr, "snapshot: %s\n", snap.ToString().c_str());
    row("phase 1: first snapshot round (writes every device's whole history)", Num(snap_s, "%.1f") + " s");
    const auto s0 = Clock::now();
    s.Shutdown();
    shutdown_s = Seconds(s0, Clock::now());
    row("phase 1: then shutdown (flush, last snapshot, store flush and close)", Num(shutdown_s, "%.2f") + " s");
  }

  // --- phase 2: restarts ------------------------------------------------------------------------
  std::vector<double> serving, history;
  for (int r = 0; r < std::max(1, f.restarts); ++r) {
    const auto a = Clock::now();
    server::LocdServer s(Options(f, 0));
    Status st = s.Start();
    const auto b = Clock::now();
    if (!st.ok()) {
      std::fprintf(stderr, "restart: %s\n", st.ToString().c_str());
      return 1;
    }
    auto devices = Devices(s);
    for (;;) {
      bool all = true;
      for (const auto& d : devices)
        if (!d->history_ready()) {
          all = false;
          break;
        }
      if (all) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    const auto c = Clock::now();
    serving.push_back(Seconds(a, b));
    history.push_back(Seconds(a, c));
    const auto& rec = s.recovery();
    std::fprintf(stderr, "  restart %d: serving after %.3f s (recovery %.3f s), history loaded after %.3f s\n", r + 1,
                 Seconds(a, b), rec.seconds, Seconds(a, c));
    if (r == 0) {
      size_t full = 0;
      for (const auto& d : devices) full += d->history_size() >= f.history_size;
      row("restart: devices restored (from snapshots) / log records replayed",
          std::to_string(rec.devices) + " (" + std::to_string(rec.snapshots) + ") / " + std::to_string(rec.records_replayed));
      row("restart: devices with their full history after the load", std::to_string(full));
      const auto sz = s.store()->ApproximateSizes();
      const DiskUse du = Du(f.dir);
      row("disk: catalog / snapshot / history / log families (RocksDB estimate)",
          Mb(sz.catalog) + " / " + Mb(sz.snapshot) + " / " + Mb(sz.history) + " / " + Mb(sz.log));
      row("disk: files in the data dir (apparent / allocated, du)", Mb(du.apparent) + " / " + Mb(du.allocated));
      row("disk: bytes per device (files / N)",
          Num(static_cast<double>(du.apparent) / static_cast<double>(f.devices), "%.0f") + " B");
      row("disk: snapshot bytes per device (estimate / N)",
          Num(static_cast<double>(sz.snapshot) / static_cast<double>(f.devices), "%.0f") + " B");
      row("disk: history bytes per entry (estimate / (N x history))",
          Num(static_cast<double>(sz.history) / static_cast<double>(f.devices) / static_cast<double>(f.history_size), "%.0f") +
              " B");
    }
    s.Shutdown();
  }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  row("restart to SERVING (Start() returns): min / median / max of " + std::to_string(serving.size()),
      Num(*std::min_element(serving.begin(), serving.end())) + " / " + Num(median(serving)) + " / " +
          Num(*std::max_element(serving.begin(), serving.end())) + " s");
  row("restart until every history is loaded: min / median / max",
      Num(*std::min_element(history.begin(), history.end())) + " / " + Num(median(history)) + " / " +
          Num(*std::max_element(history.begin(), history.end())) + " s");

  // --- phase 3: log growth with snapshots on, then a crash ----------------------------------------
  if (!f.restart_only && f.growth_seconds > 0 && f.snapshot_interval_s > 0) {
    const std::string crash = f.dir + "_crash";
    {
      server::LocdServer s(Options(f, f.snapshot_interval_s, f.growth_history_interval_s));
      if (!s.Start().ok()) return 1;
      std::vector<std::unique_ptr<Vehicle>> movers;  // borrowed from the fleet for the phase
      const size_t nm = std::min(fleet.size(), static_cast<size_t>(std::max(1, f.growth_devices)));
      for (size_t i = 0; i < nm; ++i) movers.push_back(std::move(fleet[i]));
      const auto base = s.store()->ApproximateSizes();  // the log family still holds phase 1's truncated records
      std::atomic<bool> stop{false};
      std::atomic<uint64_t> max_log{0}, max_wal{0}, max_snap{0};
      std::thread sampler([&] {
        while (!stop.load()) {
          const auto sz = s.store()->ApproximateSizes();
          const DiskUse du = Du(f.dir);
          max_log = std::max<uint64_t>(max_log.load(), sz.log);
          max_snap = std::max<uint64_t>(max_snap.load(), sz.snapshot);
          max_wal = std::max<uint64_t>(max_wal.load(), du.wal);
          std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
      });
      const int64_t from = t0_ns + fill_ns;
      const int64_t until = from + static_cast<int64_t>(f.growth_seconds * 1e9);
      const FeedResult g = Feed(s, movers, from, until, f, /*paced=*/true);
      stop = true;
      sampler.join();
      s.engine().BarrierAll();
      const auto sz = s.store()->ApproximateSizes();
      const auto snaps = s.engine().snapshot_stats();
      const double offered = static_cast<double>(nm) * (f.odometry_hz + f.rfid_hz);
      const double ev_per_s = static_cast<double>(g.events) / g.seconds;
      row("phase 3 (--snapshot-interval " + Num(f.snapshot_interval_s, "%g") + " s, --history-interval " +
              Num(f.growth_history_interval_s, "%g") + " s, " + std::to_string(nm) +
              " vehicles driving): events fed, offered / achieved rate",
          Num(static_cast<double>(g.events), "%.0f") + " in " + Num(g.seconds, "%.1f") + " s, " +
              Num(offered, "%.0f") + " / " + Num(ev_per_s, "%.0f") + " ev/s");
      row("phase 3: snapshot rounds (last round, longest chunk = longest ingest pause, wall / its CPU time)",
          std::to_string(snaps.rounds) + " (" + Num(snaps.last_round_ms, "%.0f") + " ms, " +
              Num(snaps.max_chunk_ms, "%.1f") + " / " + Num(snaps.max_chunk_cpu_ms, "%.1f") + " ms)");
      const uint64_t growth = max_log.load() > base.log ? max_log.load() - base.log : 0;
      row("phase 3: log family at the start / peak / at the end", Mb(base.log) + " / " + Mb(max_log.load()) + " / " + Mb(sz.log));
      row("phase 3: log growth (peak - start) per event of one snapshot interval at the achieved rate",
          Num(static_cast<double>(growth) / (ev_per_s * f.snapshot_interval_s), "%.1f") + " B");
      row("phase 3: WAL files peak", Mb(max_wal.load()));
      row("phase 3: snapshot family peak / at the end", Mb(max_snap.load()) + " / " + Mb(sz.snapshot));
      row("phase 3: history family / files in the data dir at the end", Mb(sz.history) + " / " + Mb(Du(f.dir).apparent));
      // The crash: after the next snapshot round, half an interval more of ingest, then the data
      // dir is copied while the daemon runs (what kill -9 leaves); the copy's log tail is that
      // half interval.
      const uint64_t rounds = s.engine().snapshot_stats().rounds;
      while (s.engine().snapshot_stats().rounds == rounds) std::this_thread::sleep_for(std::chrono::milliseconds(10));
      const int64_t half = static_cast<int64_t>(f.snapshot_interval_s * 0.5e9);
      const FeedResult tail = Feed(s, movers, until, until + half, f, /*paced=*/true);
      for (size_t i = 0; i < nm; ++i) fleet[i] = std::move(movers[i]);
      // A file-by-file copy of a running store is not consistent (a compaction may delete a file
      // the copied MANIFEST names); a checkpoint without a flush is the instant's crash image.
      fs::remove_all(crash);
      Status cs = s.store()->Checkpoint(crash, /*flush=*/false);
      if (!cs.ok()) {
        std::fprintf(stderr, "crash copy: %s\n", cs.ToString().c_str());
        return 1;
      }
      row("crash: events ingested after the last snapshot round", Num(static_cast<double>(tail.events), "%.0f"));
      s.Shutdown();
    }
    {
      auto o = Options(f, 0);
      o.data_dir = crash;
      const auto a = Clock::now();
      server::LocdServer s(o);
      Status st = s.Start();
      const auto b = Clock::now();
      if (!st.ok()) {
        std::fprintf(stderr, "crash restart: %s\n", st.ToString().c_str());
        return 1;
      }
      const auto& rec = s.recovery();
      size_t complete = 0;
      uint64_t missing = 0;
      for (const auto& v : fleet) {
        auto d = s.catalog().FindDevice("bench", "hall", v->id);
        if (!d.ok()) continue;
        const uint64_t have = (*d)->stats().accepted_seq;
        complete += have == v->seq - 1;
        missing += v->seq - 1 > have ? v->seq - 1 - have : 0;
      }
      std::fprintf(stderr, "crash restart: last LSN %llu, %zu of %zu devices have every event (%llu events missing)\n",
                   static_cast<unsigned long long>(rec.last_lsn), complete, fleet.size(),
                   static_cast<unsigned long long>(missing));
      row("crash restart: devices with every acknowledged event", std::to_string(complete) + " of " + std::to_string(fleet.size()));
      row("crash restart (checkpoint without flush taken while running): to SERVING (recovery), log records (events) replayed",
          Num(Seconds(a, b)) + " s (" + Num(rec.seconds) + " s), " + std::to_string(rec.records_replayed) + " (" +
              std::to_string(rec.events_replayed) + ")");
      s.Shutdown();
    }
    if (!f.keep) fs::remove_all(crash);
  }

  std::printf("\n| figure (%d %s vehicles, history %zu at %g s, %g Hz odometry + %g Hz RFID, --sync %s) | value |\n",
              f.devices, f.filter.c_str(), f.history_size, f.history_interval_s, f.odometry_hz, f.rfid_hz, f.sync.c_str());
  std::printf("|---|---|\n");
  for (const auto& r : rows) std::printf("| %s | %s |\n", r.what.c_str(), r.value.c_str());
  return 0;
}

}  // namespace
}  // namespace locd

int main(int argc, char** argv) {
  locd::Flags f;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s: needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--devices") f.devices = std::atoi(next().c_str());
    else if (a == "--history-size") f.history_size = static_cast<size_t>(std::atol(next().c_str()));
    else if (a == "--history-interval") f.history_interval_s = std::atof(next().c_str());
    else if (a == "--odometry-hz") f.odometry_hz = std::atof(next().c_str());
    else if (a == "--rfid-hz") f.rfid_hz = std::atof(next().c_str());
    else if (a == "--snapshot-interval") f.snapshot_interval_s = std::atof(next().c_str());
    else if (a == "--growth-seconds") f.growth_seconds = std::atof(next().c_str());
    else if (a == "--growth-devices") f.growth_devices = std::atoi(next().c_str());
    else if (a == "--growth-history-interval") f.growth_history_interval_s = std::atof(next().c_str());
    else if (a == "--restarts") f.restarts = std::atoi(next().c_str());
    else if (a == "--sync") f.sync = next();
    else if (a == "--filter") f.filter = next();
    else if (a == "--workers") f.workers = std::atoi(next().c_str());
    else if (a == "--batch-devices") f.batch_devices = std::max(1, std::atoi(next().c_str()));
    else if (a == "--inflight") f.inflight = std::max(1, std::atoi(next().c_str()));
    else if (a == "--dir") f.dir = next();
    else if (a == "--keep") f.keep = true;
    else if (a == "--restart-only") f.restart_only = f.keep = true;
    else {
      std::fprintf(stderr,
                   "usage: store_bench [--devices N] [--history-size N] [--history-interval S] [--odometry-hz HZ]\n"
                   "  [--rfid-hz HZ] [--snapshot-interval S] [--growth-seconds S] [--growth-devices N]\n"
                   "  [--growth-history-interval S] [--restarts N] [--sync none|always] [--filter SPEC]\n"
                   "  [--workers N] [--batch-devices N] [--inflight N] [--dir DIR] [--keep] [--restart-only]\n");
      return 2;
    }
  }
  if (f.devices <= 0 || f.history_size == 0 || f.history_interval_s <= 0 || f.odometry_hz <= 0 || f.rfid_hz <= 0 ||
      (f.sync != "none" && f.sync != "always")) {
    std::fprintf(stderr, "bad flags\n");
    return 2;
  }
  if (f.dir.empty()) f.dir = (std::filesystem::temp_directory_path() / ("locd_store_bench_" + std::to_string(getpid()))).string();
  if (f.restart_only != std::filesystem::exists(f.dir)) {
    if (f.restart_only) {
      std::fprintf(stderr, "--restart-only: %s does not exist\n", f.dir.c_str());
      return 2;
    }
    std::fprintf(stderr, "%s exists; pass a new --dir\n", f.dir.c_str());
    return 2;
  }
  spdlog::set_level(spdlog::level::warn);
  const int rc = locd::Run(f);
  if (!f.keep) std::filesystem::remove_all(f.dir);
  return rc;
}
