// locctl simulate: a load generator. It provisions a site with the synthetic warehouse map
// (clients/client/synthetic_fleet.h) and N vehicles + M handhelds, then streams their events
// at the sensors' native rates, one batch per device per --batch-interval, over --streams
// gateway streams (one generator thread and one TCP connection each). It is closed-loop: at
// most --max-inflight unacknowledged batches per stream, so a saturated server shows up as
// generator lag and a sent rate below the offered rate, never as unbounded queues.
//
// Prints the offered, sent and acknowledged event rates, ack latency percentiles, the
// generator's own CPU use (to tell a generator bottleneck from a server one), and with
// --watch-latency the latency from sending a batch to its pose arriving at a watcher.
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <mutex>
#include <thread>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "clients/client/convert.h"
#include "clients/client/ingest_session.h"
#include "clients/client/synthetic_fleet.h"
#include "clients/locctl/cli_util.h"
#include "clients/locctl/commands.h"
#include "clients/locctl/progress.h"

namespace locd::locctl {

namespace v1 = locd::v1;
using client::Connection;

namespace {

double CpuSeconds() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_utime.tv_sec + ru.ru_utime.tv_usec * 1e-6 + ru.ru_stime.tv_sec + ru.ru_stime.tv_usec * 1e-6;
}

// Nearest-rank percentile of a sorted vector.
double Percentile(const std::vector<double>& sorted, double p) {
  if (sorted.empty()) return 0;
  size_t k = static_cast<size_t>(std::ceil(p / 100.0 * static_cast<double>(sorted.size())));
  k = std::clamp<size_t>(k, 1, sorted.size());
  return sorted[k - 1];
}

nlohmann::ordered_json LatencyJson(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  nlohmann::ordered_json j;
  j["samples"] = v.size();
  j["p50"] = Percentile(v, 50) * 1e3;
  j["p90"] = Percentile(v, 90) * 1e3;
  j["p99"] = Percentile(v, 99) * 1e3;
  j["max"] = v.empty() ? 0.0 : v.back() * 1e3;
  return j;
}

// Per device: when its recent batches were sent, for the watch latency.
struct SendLog {
  static constexpr int kSize = 64;
  std::mutex mu;
  uint64_t max_seq[kSize] = {};
  int64_t sent_ns[kSize] = {};
  int next = 0;
  void Record(uint64_t seq, int64_t ns) {
    std::lock_guard<std::mutex> l(mu);
    max_seq[next] = seq;
    sent_ns[next] = ns;
    next = (next + 1) % kSize;
  }
  // Send time of the earliest recorded batch whose max seq is >= seq (0 if unknown).
  int64_t Find(uint64_t seq) {
    std::lock_guard<std::mutex> l(mu);
    int64_t best = 0;
    uint64_t best_seq = UINT64_MAX;
    for (int i = 0; i < kSize; ++i)
      if (sent_ns[i] && max_seq[i] >= seq && max_seq[i] < best_seq) {
        best_seq = max_seq[i];
        best = sent_ns[i];
      }
    return best;
  }
};

struct SimDevice {
  std::string id;
  client::SyntheticDevice dev;
  uint64_t seq = 1;
  SendLog sends;
};

struct Worker {
  std::vector<SimDevice*> devices;
  std::unique_ptr<Connection> conn;
  std::unique_ptr<client::IngestSession> session;
  std::thread thread;
  double max_lag_s = 0;
  Status status;
  std::atomic<bool> done{false};       // the generator thread has ended
  std::atomic<int64_t> max_lag_us{0};  // for the progress line while running (warm-up included)
};


// Sets the filter of `device` from a --vehicle-filter / --handheld-filter value (a filter spec,
// core/filters/filter_spec.h); an empty value leaves the server's default.
Status FilterFromFlag(const char* flag, const std::string& value, v1::Device* device) {
  if (value.empty()) return Status::Ok();
  auto spec = ParseFilterSpec(value);
  if (!spec.ok()) return spec.status().WithPrefix(flag);
  convert::FilterSpecToProto(*spec, device->mutable_filter());
  return Status::Ok();
}

Status Provision(const Connection& c, const GlobalFlags& g, const SimulateFlags& f, const std::string& tenant,
                 const std::string& site_id, const std::string& site_name, const SiteMapSpec& map,
                 const std::vector<std::unique_ptr<SimDevice>>& devices) {
  {
    v1::GetTenantRequest req;
    req.set_name("tenants/" + tenant);
    v1::Tenant t;
    auto ctx = c.NewContext(req.name(), g.timeout_s);
    grpc::Status s = c.admin().GetTenant(ctx.get(), req, &t);
    if (s.error_code() == grpc::NOT_FOUND) {
      v1::CreateTenantRequest creq;
      creq.set_tenant_id(tenant);
      creq.mutable_tenant()->set_display_name("locctl simulate");
      auto cctx = c.NewContext(req.name(), g.timeout_s);
      s = c.admin().CreateTenant(cctx.get(), creq, &t);
      if (!s.ok() && s.error_code() != grpc::ALREADY_EXISTS) return Rpc("CreateTenant tenants/" + tenant, s);
    } else if (!s.ok()) {
      return Rpc("GetTenant tenants/" + tenant, s);
    }
  }
  {
    v1::CreateSiteRequest req;
    req.set_parent("tenants/" + tenant);
    req.set_site_id(site_id);
    req.mutable_site()->set_display_name("locctl simulate");
    convert::SiteMapSpecToProto(map, req.mutable_map());
    req.mutable_map()->set_name(site_name + "/map");
    v1::Site s;
    auto ctx = c.NewContext(site_name, g.timeout_s);
    grpc::Status gs = c.admin().CreateSite(ctx.get(), req, &s);
    if (!gs.ok() && gs.error_code() != grpc::ALREADY_EXISTS) return Rpc("CreateSite " + site_name, gs);
  }
  for (const auto& d : devices) {
    v1::CreateDeviceRequest req;
    req.set_parent(site_name);
    req.set_device_id(d->id);
    const bool vehicle = d->dev.kind() == client::SyntheticKind::kVehicle;
    req.mutable_device()->set_kind(vehicle ? v1::DEVICE_KIND_VEHICLE : v1::DEVICE_KIND_HANDHELD);
    LOCD_RETURN_IF_ERROR(vehicle ? FilterFromFlag("--vehicle-filter", f.vehicle_filter, req.mutable_device())
                                 : FilterFromFlag("--handheld-filter", f.handheld_filter, req.mutable_device()));
    v1::Device out;
    auto ctx = c.NewContext(site_name, g.timeout_s);
    grpc::Status gs = c.admin().CreateDevice(ctx.get(), req, &out);
    if (!gs.ok() && gs.error_code() != grpc::ALREADY_EXISTS)
      return Rpc("CreateDevice " + site_name + "/devices/" + d->id, gs);
  }
  return Status::Ok();
}

}  // namespace

int RunSimulate(const GlobalFlags& g, const SimulateFlags& f) {
  if (f.vehicles < 0 || f.handhelds < 0 || f.vehicles + f.handhelds == 0)
    return Report(Status::InvalidArgument("simulate: need --vehicles and/or --handhelds > 0"));
  if (f.batch_interval_s <= 0) return Report(Status::InvalidArgument("--batch-interval: must be > 0"));
  if (!(f.warmup_s >= 0)) return Report(Status::InvalidArgument("--warmup: must be >= 0"));
  {
    v1::Device check;
    Status fs = FilterFromFlag("--vehicle-filter", f.vehicle_filter, &check);
    if (fs.ok()) fs = FilterFromFlag("--handheld-filter", f.handheld_filter, &check);
    if (!fs.ok()) return Report(fs);
  }
  std::string site_name = f.site, tenant, site_id;
  if (site_name.empty()) site_name = client::SiteName(f.tenant, "sim-" + std::to_string(getpid()));
  Status st = client::ParseSiteName(site_name, "--site", &tenant, &site_id);
  if (!st.ok()) return Report(st);

  const client::SyntheticSite site;
  const SiteMapSpec& map = site.spec();
  client::SyntheticRates rates;
  rates.noise_scale = f.noise;
  const int64_t t_start = client::NowNanos();
  std::vector<std::unique_ptr<SimDevice>> devices;
  for (int i = 0; i < f.vehicles + f.handhelds; ++i) {
    const bool vehicle = i < f.vehicles;
    const int n = vehicle ? i + 1 : i - f.vehicles + 1;
    char id[32];
    std::snprintf(id, sizeof id, vehicle ? "veh-%04d" : "hh-%04d", n);
    devices.push_back(std::unique_ptr<SimDevice>(new SimDevice{
        id, client::SyntheticDevice(map, vehicle ? client::SyntheticKind::kVehicle : client::SyntheticKind::kHandheld,
                                    n, f.seed, t_start, rates),
        1, {}}));
  }
  double offered = 0;
  for (const auto& d : devices) offered += d->dev.EventRate();

  auto admin = Connection::Create(g.conn);
  if (!admin.ok()) return Report(admin.status());
  if (!f.no_provision) {
    st = Provision(**admin, g, f, tenant, site_id, site_name, map, devices);
    if (!st.ok()) return Report(st);
  }
  if (f.duration_s <= 0) {
    if (g.json)
      std::cout << nlohmann::json{{"site", site_name}, {"devices", devices.size()}, {"provisioned", !f.no_provision}}.dump() << "\n";
    else
      std::cout << "provisioned " << devices.size() << " devices in " << site_name << "\n";
    return 0;
  }

  // Workers: devices dealt round-robin over the streams.
  const int nstreams = f.streams > 0 ? f.streams : std::min<int>(4, static_cast<int>(devices.size()));
  std::vector<Worker> workers(nstreams);
  std::unordered_map<std::string, SimDevice*> by_id;
  for (size_t i = 0; i < devices.size(); ++i) {
    workers[i % nstreams].devices.push_back(devices[i].get());
    by_id[devices[i]->id] = devices[i].get();
  }
  for (int w = 0; w < nstreams; ++w) {
    client::ConnectionOptions co = g.conn;
    co.connection_id = w + 1;
    auto c = Connection::Create(co);
    if (!c.ok()) return Report(c.status());
    workers[w].conn = std::move(*c);
    client::IngestOptions io;
    io.site = site_name;
    io.max_inflight_batches = f.max_inflight;
    io.max_batch_events = 10000;
    io.record_latencies = true;
    workers[w].session = std::make_unique<client::IngestSession>(workers[w].conn.get(), io);
  }

  // Optional watcher.
  std::atomic<bool> stop_watch{false};
  std::mutex watch_mu;
  std::vector<double> watch_lat, estimate_lat;
  std::unique_ptr<grpc::ClientContext> watch_ctx;
  std::thread watcher;
  if (f.watch_latency) {
    watch_ctx = (*admin)->NewContext(site_name);
    v1::WatchRequest wr;
    wr.set_site(site_name);
    watcher = std::thread([&, wr] {
      auto reader = (*admin)->watch().Watch(watch_ctx.get(), wr);
      v1::WatchResponse r;
      while (reader->Read(&r)) {
        if (!r.has_pose()) continue;
        const int64_t now = client::NowNanos();
        const std::string& name = r.pose().device();
        auto it = by_id.find(name.substr(name.rfind('/') + 1));
        if (it == by_id.end()) continue;
        const int64_t sent = it->second->sends.Find(r.pose().seq());
        if (sent == 0) continue;
        std::lock_guard<std::mutex> l(watch_mu);
        watch_lat.push_back(static_cast<double>(now - sent) * 1e-9);
        if (r.pose().has_update_time())
          estimate_lat.push_back(static_cast<double>(convert::TimestampNanos(r.pose().update_time()) - sent) * 1e-9);
      }
      reader->Finish();
    });
  }

  // Optional fan-out load: --extra-watchers streams on their own connection (a stalled one must
  // not block the latency watcher's flow-control window). Stalled ones never call Read.
  std::unique_ptr<Connection> extra_conn;
  std::vector<std::unique_ptr<grpc::ClientContext>> extra_ctx;
  std::vector<std::unique_ptr<grpc::ClientReader<v1::WatchResponse>>> extra_readers;
  std::vector<std::thread> extra_threads;
  std::atomic<uint64_t> extra_received{0};
  if (f.extra_watchers > 0) {
    client::ConnectionOptions co = g.conn;
    co.connection_id = nstreams + 1;
    // Stalled watchers buffer little (like a client that stopped reading long ago), so the
    // server's writes stop and the hub's conflation is what is measured.
    if (!f.extra_watchers_read) co.receive_lookahead_bytes = 1024;
    auto c = Connection::Create(co);
    if (!c.ok()) return Report(c.status());
    extra_conn = std::move(*c);
    v1::WatchRequest wr;
    wr.set_site(site_name);
    for (int i = 0; i < f.extra_watchers; ++i) {
      extra_ctx.push_back(extra_conn->NewContext(site_name));
      extra_readers.push_back(extra_conn->watch().Watch(extra_ctx.back().get(), wr));
      if (f.extra_watchers_read)
        extra_threads.emplace_back([r = extra_readers.back().get(), &extra_received] {
          v1::WatchResponse resp;
          while (r->Read(&resp)) extra_received.fetch_add(1, std::memory_order_relaxed);
        });
    }
  }

  double cpu0 = CpuSeconds();
  const auto steady0 = std::chrono::steady_clock::now();
  // At the end of --warmup: what was sent and acknowledged so far, and the latencies recorded,
  // are left out of the figures.
  bool warmed = f.warmup_s <= 0;
  auto warm_at = steady0;
  client::IngestStats warm_stats;
  auto TakeWarmup = [&] {
    warmed = true;
    warm_at = std::chrono::steady_clock::now();
    cpu0 = CpuSeconds();
    for (Worker& w : workers) {
      warm_stats += w.session->stats();
      (void)w.session->TakeLatencies();
    }
    std::lock_guard<std::mutex> l(watch_mu);
    watch_lat.clear();
    estimate_lat.clear();
  };
  const auto interval = std::chrono::microseconds(static_cast<int64_t>(f.batch_interval_s * 1e6));
  // --warmup: streamed like the rest; the figures start at warm_end.
  const auto warm_end = steady0 + std::chrono::microseconds(static_cast<int64_t>(f.warmup_s * 1e6));
  const auto end = warm_end + std::chrono::microseconds(static_cast<int64_t>(f.duration_s * 1e6));
  const double total_s = f.warmup_s + f.duration_s;
  for (Worker& w : workers) {
    w.thread = std::thread([&w, &f, steady0, interval, warm_end, end, t_start] {
      struct MarkDone {
        std::atomic<bool>* done;
        ~MarkDone() { done->store(true); }
      } mark_done{&w.done};
      // Stagger the workers over the interval.
      auto next = steady0 + interval;
      for (;;) {
        std::this_thread::sleep_until(next);
        const auto now = std::chrono::steady_clock::now();
        if (now >= end + interval) break;
        const double lag = std::chrono::duration<double>(now - next).count();
        if (now >= warm_end) w.max_lag_s = std::max(w.max_lag_s, lag);  // the figure: after --warmup
        w.max_lag_us.store(std::max(w.max_lag_us.load(std::memory_order_relaxed), static_cast<int64_t>(lag * 1e6)),
                           std::memory_order_relaxed);
        const int64_t until =
            t_start + std::chrono::duration_cast<std::chrono::nanoseconds>(std::min(now, end) - steady0).count();
        for (SimDevice* d : w.devices) {
          v1::EventBatch b;
          d->dev.Generate(until, d->id, &d->seq, b.mutable_events());
          if (b.events_size() == 0) continue;
          const uint64_t last = d->seq - 1;
          Status st = w.session->Send(std::move(b));
          d->sends.Record(last, client::NowNanos());
          if (!st.ok()) {
            w.status = st;
            return;
          }
        }
        if (now >= end) break;
        next += interval;
        if (next < now) next = now;  // behind schedule: catch up with the next chunk
      }
    });
  }
  {
    // Progress by the share of --duration streamed; the tail shows what was acknowledged and
    // how far the generator lags behind its schedule.
    Progress progress(Progress::ModeFor(g.json, f.progress), "simulate", "events");
    auto state = [&](uint64_t* sent) {
      uint64_t acked = 0;
      double lag = 0;
      *sent = 0;
      for (Worker& w : workers) {
        const client::IngestStats s = w.session->stats();
        *sent += s.events_sent;
        acked += s.events_accepted + s.duplicates + s.events_refused;
        lag = std::max(lag, w.max_lag_us.load(std::memory_order_relaxed) * 1e-6);
      }
      char buf[96];
      std::snprintf(buf, sizeof buf, "acked %s  max lag %.0f ms", Progress::Human(static_cast<double>(acked)).c_str(),
                    lag * 1e3);
      return std::string(buf);
    };
    auto all_done = [&] {
      for (const Worker& w : workers)
        if (!w.done.load()) return false;
      return true;
    };
    while (!all_done()) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      if (!warmed && std::chrono::steady_clock::now() >= warm_end) TakeWarmup();
      const double frac = std::chrono::duration<double>(std::chrono::steady_clock::now() - steady0).count() /
                          std::max(1e-9, total_s);
      uint64_t sent = 0;
      const std::string tail = state(&sent);
      progress.Update(std::min(1.0, frac), sent, tail);
    }
    uint64_t sent = 0;
    const std::string tail = state(&sent);
    progress.Finish(1.0, sent, tail);
  }
  for (Worker& w : workers) w.thread.join();
  if (!warmed) TakeWarmup();  // (a run shorter than its warm-up: nothing left to count)
  const double gen_elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - warm_at).count();
  for (Worker& w : workers)
    if (w.status.ok()) w.status = w.session->Drain(60);
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - warm_at).count();
  const double cpu = CpuSeconds() - cpu0;
  for (Worker& w : workers) {
    Status cs = w.session->Close(10);
    if (w.status.ok()) w.status = cs;
  }
  if (f.watch_latency) {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    watch_ctx->TryCancel();
    watcher.join();
  }
  for (auto& c : extra_ctx) c->TryCancel();
  for (auto& t : extra_threads) t.join();
  for (auto& r : extra_readers) {
    v1::WatchResponse resp;
    if (!f.extra_watchers_read)
      while (r->Read(&resp)) {
      }
    r->Finish();  // CANCELLED
  }

  client::IngestStats tot;
  std::vector<double> lat;
  double max_lag = 0;
  Status first;
  for (Worker& w : workers) {
    tot += w.session->stats();
    auto l = w.session->TakeLatencies();
    lat.insert(lat.end(), l.begin(), l.end());
    max_lag = std::max(max_lag, w.max_lag_s);
    if (first.ok() && !w.status.ok()) first = w.status;
    if (first.ok() && !w.session->first_error().ok()) first = w.session->first_error();
  }
  tot -= warm_stats;
  // Sending took gen_elapsed (longer than --duration when the generator fell behind).
  const double window = std::max(gen_elapsed, 1e-9);
  nlohmann::ordered_json j;
  j["server"] = g.conn.server;
  j["site"] = site_name;
  j["vehicles"] = f.vehicles;
  j["handhelds"] = f.handhelds;
  j["streams"] = nstreams;
  j["batch_interval_s"] = f.batch_interval_s;
  j["duration_s"] = f.duration_s;
  j["warmup_s"] = f.warmup_s;
  j["offered_events_per_s"] = offered;
  j["sent_events_per_s"] = tot.events_sent / window;
  j["acked_events_per_s"] = (tot.events_accepted + tot.duplicates + tot.events_refused) / elapsed;
  j["events_sent"] = tot.events_sent;
  j["events_accepted"] = tot.events_accepted;
  j["duplicates"] = tot.duplicates;
  j["rejected"] = tot.rejected;
  j["refused"] = tot.events_refused;
  j["batches"] = tot.batches_sent;
  j["reconnects"] = tot.reconnects;
  j["drain_s"] = elapsed - gen_elapsed;
  j["max_generator_lag_ms"] = max_lag * 1e3;
  j["generator_cpu_percent"] = 100.0 * cpu / elapsed;
  j["ack_latency_ms"] = LatencyJson(lat);
  if (f.watch_latency) {
    std::lock_guard<std::mutex> l(watch_mu);
    j["watch_latency_ms"] = LatencyJson(watch_lat);
    j["estimate_latency_ms"] = LatencyJson(estimate_lat);
  }
  if (f.extra_watchers > 0) {
    j["extra_watchers"] = f.extra_watchers;
    j["extra_watchers_read"] = f.extra_watchers_read;
    j["extra_watcher_updates"] = extra_received.load();
  }
  if (!first.ok()) j["error"] = first.ToString();

  if (!f.no_provision && !f.keep) {
    v1::DeleteSiteRequest req;
    req.set_name(site_name);
    v1::DeleteResponse resp;
    auto ctx = (*admin)->NewContext(site_name, g.timeout_s);
    grpc::Status ds = (*admin)->admin().DeleteSite(ctx.get(), req, &resp);
    if (!ds.ok()) std::cerr << "locctl: DeleteSite " << site_name << ": " << client::GrpcStatusString(ds) << "\n";
  }

  if (g.json) {
    std::cout << j.dump() << "\n";
  } else {
    char buf[1024];
    std::snprintf(buf, sizeof buf,
                  "simulate: %d vehicles + %d handhelds over %d streams for %.1f s into %s\n"
                  "  offered  %10.0f events/s\n"
                  "  sent     %10.0f events/s  (%llu events, %llu batches)\n"
                  "  acked    %10.0f events/s  (accepted %llu, duplicates %llu, rejected %llu, refused %llu)\n"
                  "  ack latency ms: p50 %.2f  p90 %.2f  p99 %.2f  max %.2f\n"
                  "  generator: max lag %.1f ms, CPU %.0f%%, drain %.2f s, reconnects %llu\n",
                  f.vehicles, f.handhelds, nstreams, f.duration_s, site_name.c_str(), offered,
                  tot.events_sent / window, static_cast<unsigned long long>(tot.events_sent),
                  static_cast<unsigned long long>(tot.batches_sent),
                  (tot.events_accepted + tot.duplicates + tot.events_refused) / elapsed,
                  static_cast<unsigned long long>(tot.events_accepted), static_cast<unsigned long long>(tot.duplicates),
                  static_cast<unsigned long long>(tot.rejected), static_cast<unsigned long long>(tot.events_refused),
                  j["ack_latency_ms"]["p50"].get<double>(), j["ack_latency_ms"]["p90"].get<double>(),
                  j["ack_latency_ms"]["p99"].get<double>(), j["ack_latency_ms"]["max"].get<double>(), max_lag * 1e3,
                  100.0 * cpu / elapsed, elapsed - gen_elapsed, static_cast<unsigned long long>(tot.reconnects));
    std::cout << buf;
    if (f.watch_latency)
      std::cout << "  ingest -> watcher latency ms: p50 " << j["watch_latency_ms"]["p50"].get<double>() << "  p99 "
                << j["watch_latency_ms"]["p99"].get<double>() << "  (samples "
                << j["watch_latency_ms"]["samples"].get<size_t>() << ")\n";
    if (!first.ok()) std::cerr << "locctl: " << first.ToString() << "\n";
  }
  return first.ok() ? 0 : 1;
}

}  // namespace locd::locctl
