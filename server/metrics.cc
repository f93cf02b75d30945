#include "server/metrics.h"

#include <dirent.h>
#include <sys/resource.h>
#include <unistd.h>

#include <prometheus/metric_family.h>
#include <prometheus/text_serializer.h>

#include <algorithm>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/filters/filter_spec.h"
#include "server/catalog.h"
#include "server/device.h"
#include "server/quota.h"
#include "server/store.h"

namespace locd::server {

namespace {

using prometheus::ClientMetric;
using prometheus::MetricFamily;
using prometheus::MetricType;

// Latency buckets: 100 µs .. 10 s.
std::vector<double> LatencyBounds() {
  return {0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10};
}
// Filter update buckets: 100 ns .. 10 ms (a PF with 10,000 particles takes ~0.7 ms).
std::vector<double> FilterBounds() {
  return {1e-7, 2.5e-7, 5e-7, 1e-6, 2.5e-6, 5e-6, 1e-5, 2.5e-5, 5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 1e-2};
}

MetricFamily Family(std::string name, std::string help, MetricType type) {
  MetricFamily f;
  f.name = std::move(name);
  f.help = std::move(help);
  f.type = type;
  return f;
}

ClientMetric Labeled(std::vector<ClientMetric::Label> labels) {
  ClientMetric m;
  m.label = std::move(labels);
  return m;
}

void AddCounter(MetricFamily* f, std::vector<ClientMetric::Label> labels, double v) {
  ClientMetric m = Labeled(std::move(labels));
  m.counter.value = v;
  f->metric.push_back(std::move(m));
}

void AddGauge(MetricFamily* f, std::vector<ClientMetric::Label> labels, double v) {
  ClientMetric m = Labeled(std::move(labels));
  m.gauge.value = v;
  f->metric.push_back(std::move(m));
}

void AddHistogram(MetricFamily* f, std::vector<ClientMetric::Label> labels, const LatencyHistogram& h) {
  const LatencyHistogram::Snapshot s = h.Read();
  ClientMetric m = Labeled(std::move(labels));
  m.histogram.sample_count = s.count;
  m.histogram.sample_sum = s.sum_s;
  for (size_t i = 0; i < s.bounds_s.size(); ++i) m.histogram.bucket.push_back({s.cumulative[i], s.bounds_s[i]});
  m.histogram.bucket.push_back({s.count, std::numeric_limits<double>::infinity()});
  f->metric.push_back(std::move(m));
}

// "tenant/status/filter" gauges and per-tenant sums over the catalog.
struct TenantTotals {
  uint64_t applied = 0, duplicates = 0, late = 0, invalid = 0, by_filter = 0, buffer_overflows = 0;
  uint64_t wifi_ignored = 0, wifi_gated = 0;
  uint64_t history_entries = 0;
  int64_t sites = 0, quarantined = 0;
  std::map<std::pair<std::string, std::string>, int64_t> devices;  // (status, filter) -> count
};

std::string FilterFamily(const std::string& filter) { return filter.substr(0, filter.find(':')); }

}  // namespace

LatencyHistogram::LatencyHistogram(std::vector<double> bounds_s) : bounds_s_(std::move(bounds_s)) {
  if (bounds_s_.size() > kMaxBuckets) bounds_s_.resize(kMaxBuckets);
  for (double b : bounds_s_) bounds_ns_.push_back(static_cast<int64_t>(b * 1e9 + 0.5));
}

void LatencyHistogram::ObserveNs(int64_t ns) {
  if (ns < 0) ns = 0;
  size_t i = 0;
  while (i < bounds_ns_.size() && ns > bounds_ns_[i]) ++i;
  counts_[i].fetch_add(1, std::memory_order_relaxed);
  sum_ns_.fetch_add(static_cast<uint64_t>(ns), std::memory_order_relaxed);
}

LatencyHistogram::Snapshot LatencyHistogram::Read() const {
  Snapshot s;
  s.bounds_s = bounds_s_;
  uint64_t cum = 0;
  for (size_t i = 0; i <= bounds_ns_.size(); ++i) {
    cum += counts_[i].load(std::memory_order_relaxed);
    s.cumulative.push_back(cum);
  }
  s.count = cum;
  s.sum_s = static_cast<double>(sum_ns_.load(std::memory_order_relaxed)) / 1e9;
  return s;
}

FilterTiming::FilterTiming() : kinds_(KnownFilterKinds()) {
  kinds_.push_back("other");
  for (size_t i = 0; i < kinds_.size(); ++i) h_.push_back(std::make_unique<LatencyHistogram>(FilterBounds()));
}

LatencyHistogram& FilterTiming::ForKind(std::string_view kind) {
  for (size_t i = 0; i + 1 < kinds_.size(); ++i)
    if (kind == kinds_[i]) return *h_[i];
  return *h_.back();
}

std::vector<std::pair<std::string, const LatencyHistogram*>> FilterTiming::All() const {
  std::vector<std::pair<std::string, const LatencyHistogram*>> out;
  for (size_t i = 0; i < kinds_.size(); ++i) out.emplace_back(kinds_[i], h_[i].get());
  return out;
}

Metrics::Metrics() : ingest_apply(LatencyBounds()), ack(LatencyBounds()), watch_delivery(LatencyBounds()) {}

void Metrics::CountRpc(const std::string& tenant, const std::string& method, int code) {
  MutexLock l(&mu_);
  ++rpcs_[{tenant, method, code}];
}

void Metrics::CountHttp(const std::string& tenant, const std::string& route, int status) {
  MutexLock l(&mu_);
  ++http_[{tenant, route, status}];
}

std::vector<MetricFamily> Metrics::Collect(const Catalog& catalog, const Store* store, const ServingState& state) const {
  std::vector<MetricFamily> out;

  // Per-tenant aggregates, read now.
  std::map<std::string, TenantTotals> totals;
  std::map<std::string, std::shared_ptr<TenantUsage>> usage;
  for (const TenantInfo& t : catalog.ListTenants()) {
    TenantTotals& tt = totals[t.id];
    auto u = catalog.Usage(t.id);
    if (u.ok()) usage[t.id] = *u;
    auto sites = catalog.ListSites(t.id);
    if (!sites.ok()) continue;
    for (const SiteInfo& si : *sites) {
      auto site = catalog.FindSite(t.id, si.id);
      if (!site.ok()) continue;
      ++tt.sites;
      for (const auto& d : (*site)->Devices()) {
        const DeviceStatsSnapshot st = d->stats();
        tt.applied += st.events_applied;
        tt.duplicates += st.duplicates_dropped;
        tt.late += st.rejected_late;
        tt.invalid += st.rejected_invalid;
        tt.by_filter += st.rejected_by_filter;
        tt.buffer_overflows += st.buffer_overflows;
        tt.wifi_ignored += st.wifi_readings_ignored;
        tt.wifi_gated += st.wifi_readings_gated;
        tt.history_entries += d->history_size();
        const auto latest = d->latest();
        std::string filter = latest->filter.empty() ? d->spec().config.filter.kind : latest->filter;
        ++tt.devices[{TrackStatusName(latest->est.status), FilterFamily(filter)}];
        if (d->quarantine()) ++tt.quarantined;
      }
    }
  }

  auto per_tenant_counter = [&](const char* name, const char* help, auto value) {
    MetricFamily f = Family(name, help, MetricType::Counter);
    for (const auto& [t, tt] : totals) AddCounter(&f, {{"tenant", t}}, static_cast<double>(value(t, tt)));
    out.push_back(std::move(f));
  };
  auto usage_of = [&](const std::string& t) -> const TenantUsage* {
    auto it = usage.find(t);
    return it == usage.end() ? nullptr : it->second.get();
  };
  // A counter kept in TenantUsage (recorded as it happens).
  auto usage_counter = [&](const char* name, const char* help, const std::atomic<uint64_t> TenantUsage::*field) {
    per_tenant_counter(name, help, [&](const std::string& t, const TenantTotals&) -> uint64_t {
      const TenantUsage* u = usage_of(t);
      return u ? (u->*field).load(std::memory_order_relaxed) : 0;
    });
  };
  usage_counter("locd_ingest_batches_total", "Event batches accepted by the ingest edge and queued for the shards",
                &TenantUsage::ingest_batches);
  usage_counter("locd_events_accepted_total",
                "Events in accepted batches (validated; resent duplicates dropped at the edge excluded)",
                &TenantUsage::ingest_events);
  usage_counter("locd_webhook_deliveries_total", "Zone events delivered to a webhook (the receiver answered 2xx)",
                &TenantUsage::webhook_delivered);
  usage_counter("locd_webhook_failures_total",
                "Failed webhook POST attempts (connect/timeout, non-2xx, redirect, destination not allowed); each "
                "is retried",
                &TenantUsage::webhook_failed_attempts);
  usage_counter("locd_webhook_dropped_total",
                "Zone events dropped undelivered (queue full: the oldest; webhook deleted; shutdown)",
                &TenantUsage::webhook_dropped);
  per_tenant_counter("locd_events_applied_total", "Events applied to a filter (sum over the tenant's current devices)",
                     [](const std::string&, const TenantTotals& tt) { return tt.applied; });
  per_tenant_counter("locd_events_duplicate_total", "Events dropped as duplicates (seq already accepted)",
                     [](const std::string&, const TenantTotals& tt) { return tt.duplicates; });
  per_tenant_counter("locd_events_late_total", "Events refused as late (older than the reorder window)",
                     [](const std::string&, const TenantTotals& tt) { return tt.late; });
  per_tenant_counter("locd_events_invalid_total", "Events refused as invalid",
                     [](const std::string&, const TenantTotals& tt) { return tt.invalid; });
  per_tenant_counter("locd_events_rejected_by_filter_total",
                     "Events the filter refused (numerical failure, quarantined device)",
                     [](const std::string&, const TenantTotals& tt) { return tt.by_filter; });
  per_tenant_counter("locd_reorder_buffer_overflows_total",
                     "Events applied early because a device's reorder buffer was full",
                     [](const std::string&, const TenantTotals& tt) { return tt.buffer_overflows; });
  per_tenant_counter("locd_wifi_readings_ignored_total",
                     "Wi-Fi readings of access points not in the site map (foreign networks), ignored",
                     [](const std::string&, const TenantTotals& tt) { return tt.wifi_ignored; });
  per_tenant_counter("locd_wifi_readings_gated_total",
                     "Wi-Fi readings the filters treated as outliers (chi-square gate, pf_wifi's outlier model)",
                     [](const std::string&, const TenantTotals& tt) { return tt.wifi_gated; });

  {
    MetricFamily f = Family("locd_rpcs_total", "Finished RPCs by tenant (x-tenant of a known tenant, else empty), "
                                               "method and gRPC status code",
                            MetricType::Counter);
    MutexLock l(&mu_);
    for (const auto& [k, n] : rpcs_) {
      const auto& [tenant, method, code] = k;
      AddCounter(&f, {{"tenant", tenant}, {"method", method}, {"code", std::to_string(code)}},
                 static_cast<double>(n));
    }
    out.push_back(std::move(f));
  }
  {
    MetricFamily f = Family("locd_http_requests_total",
                            "Answered requests of the HTTP/JSON API (/v1/...) by tenant (of the path, if known), "
                            "route template and HTTP status; 429 with the tenant's share of the workers taken",
                            MetricType::Counter);
    MutexLock l(&mu_);
    for (const auto& [k, n] : http_) {
      const auto& [tenant, route, status] = k;
      AddCounter(&f, {{"tenant", tenant}, {"route", route}, {"code", std::to_string(status)}},
                 static_cast<double>(n));
    }
    out.push_back(std::move(f));
  }

  {
    MetricFamily dev = Family("locd_devices", "Devices by tenant, track status and filter kind", MetricType::Gauge);
    MetricFamily sites = Family("locd_sites", "Sites per tenant", MetricType::Gauge);
    MetricFamily watchers = Family("locd_watchers", "Open Watch streams per tenant", MetricType::Gauge);
    MetricFamily queued =
        Family("locd_queued_events", "Events queued for the shards or held in reorder buffers", MetricType::Gauge);
    MetricFamily webhook_queued =
        Family("locd_webhook_queued_events", "Zone events waiting for webhook delivery", MetricType::Gauge);
    MetricFamily quarantined = Family("locd_devices_quarantined",
                                      "Devices quarantined (an update beyond the work budget, or an event that stalled a "
                                      "worker before a restart): their events are refused until ResetDevice",
                                      MetricType::Gauge);
    MetricFamily hist_entries = Family("locd_history_entries", "Retained pose history entries", MetricType::Gauge);
    MetricFamily hist_bytes = Family(
        "locd_history_bytes", "Memory of the retained pose history (entries x sizeof(HistoryEntry))", MetricType::Gauge);
    for (const auto& [t, tt] : totals) {
      for (const auto& [k, n] : tt.devices)
        AddGauge(&dev, {{"tenant", t}, {"status", k.first}, {"filter", k.second}}, static_cast<double>(n));
      AddGauge(&sites, {{"tenant", t}}, static_cast<double>(tt.sites));
      AddGauge(&quarantined, {{"tenant", t}}, static_cast<double>(tt.quarantined));
      const TenantUsage* u = usage_of(t);
      AddGauge(&watchers, {{"tenant", t}}, u ? static_cast<double>(u->watchers.load()) : 0);
      AddGauge(&queued, {{"tenant", t}}, u ? static_cast<double>(u->queued_events.load()) : 0);
      AddGauge(&webhook_queued, {{"tenant", t}}, u ? static_cast<double>(u->webhook_queued.load()) : 0);
      AddGauge(&hist_entries, {{"tenant", t}}, static_cast<double>(tt.history_entries));
      AddGauge(&hist_bytes, {{"tenant", t}}, static_cast<double>(tt.history_entries * sizeof(HistoryEntry)));
    }
    for (MetricFamily* f : {&dev, &sites, &quarantined, &watchers, &queued, &webhook_queued, &hist_entries, &hist_bytes}) out.push_back(std::move(*f));
  }

  {
    MetricFamily f = Family("locd_tenants", "Tenants", MetricType::Gauge);
    AddGauge(&f, {}, static_cast<double>(totals.size()));
    out.push_back(std::move(f));
    MetricFamily r = Family("locd_ready", "1 once recovery is done and the daemon serves (health SERVING)",
                            MetricType::Gauge);
    AddGauge(&r, {}, state.ready ? 1 : 0);
    out.push_back(std::move(r));
    MetricFamily ws = Family("locd_workers_stalled",
                             "Shard workers running one task beyond --stall-budget-ms now (their devices wait)",
                             MetricType::Gauge);
    AddGauge(&ws, {}, static_cast<double>(state.workers_stalled));
    out.push_back(std::move(ws));
    MetricFamily st = Family("locd_worker_stalls_total", "Times a shard worker ran one task beyond --stall-budget-ms",
                             MetricType::Counter);
    AddCounter(&st, {}, static_cast<double>(state.worker_stalls));
    out.push_back(std::move(st));
  }

  if (store != nullptr) {
    const Store::Sizes s = store->ApproximateSizes();
    MetricFamily f = Family("locd_store_bytes",
                            "Bytes of the data dir's store by family (SST files + memtables); total = every file",
                            MetricType::Gauge);
    AddGauge(&f, {{"family", "catalog"}}, static_cast<double>(s.catalog));
    AddGauge(&f, {{"family", "log"}}, static_cast<double>(s.log));
    AddGauge(&f, {{"family", "snapshot"}}, static_cast<double>(s.snapshot));
    AddGauge(&f, {{"family", "history"}}, static_cast<double>(s.history));
    AddGauge(&f, {{"family", "total"}}, static_cast<double>(s.total_files));
    out.push_back(std::move(f));
  }

  {
    MetricFamily f = Family("locd_ingest_apply_seconds",
                            "Batch received by the ingest edge -> applied (or buffered for reordering) by its shards",
                            MetricType::Histogram);
    AddHistogram(&f, {}, ingest_apply);
    out.push_back(std::move(f));
    MetricFamily a = Family("locd_ingest_ack_seconds", "Batch received -> its IngestAck handed to gRPC",
                            MetricType::Histogram);
    AddHistogram(&a, {}, ack);
    out.push_back(std::move(a));
    MetricFamily w = Family("locd_watch_delivery_seconds", "Pose published by its shard -> written to a Watch stream",
                            MetricType::Histogram);
    AddHistogram(&w, {}, watch_delivery);
    out.push_back(std::move(w));
    MetricFamily fu = Family("locd_filter_update_seconds",
                             "Estimator update time per filter kind (1 in 16 updates of each device timed)",
                             MetricType::Histogram);
    for (const auto& [kind, h] : filter_update.All()) AddHistogram(&fu, {{"filter", kind}}, *h);
    out.push_back(std::move(fu));
  }

  CollectProcessMetrics(&out);
  return out;
}

std::string Metrics::RenderText(const Catalog& catalog, const Store* store, const ServingState& state) const {
  return prometheus::TextSerializer().Serialize(Collect(catalog, store, state));
}

void CollectProcessMetrics(std::vector<MetricFamily>* out) {
  const double ticks = static_cast<double>(sysconf(_SC_CLK_TCK));
  const double page = static_cast<double>(sysconf(_SC_PAGESIZE));
  std::ifstream stat("/proc/self/stat");
  std::string line;
  std::getline(stat, line);
  // Fields after the command name "(...)": 3 state ... 14 utime 15 stime ... 20 num_threads
  // ... 22 starttime 23 vsize 24 rss.
  const size_t close = line.rfind(')');
  std::vector<std::string> f;
  if (close != std::string::npos) {
    std::istringstream rest(line.substr(close + 2));
    std::string x;
    while (rest >> x) f.push_back(x);
  }
  auto field = [&](size_t n) { return n >= 3 && n - 3 < f.size() ? std::stod(f[n - 3]) : 0.0; };
  double boot_time = 0;
  std::ifstream ps("/proc/stat");
  for (std::string l; std::getline(ps, l);)
    if (l.rfind("btime ", 0) == 0) boot_time = std::stod(l.substr(6));

  auto gauge = [&](const char* name, const char* help, MetricType type, double v) {
    MetricFamily m = Family(name, help, type);
    if (type == MetricType::Counter)
      AddCounter(&m, {}, v);
    else
      AddGauge(&m, {}, v);
    out->push_back(std::move(m));
  };
  gauge("process_cpu_seconds_total", "Total user and system CPU time spent in seconds", MetricType::Counter,
        (field(14) + field(15)) / ticks);
  gauge("process_resident_memory_bytes", "Resident memory size in bytes", MetricType::Gauge, field(24) * page);
  gauge("process_virtual_memory_bytes", "Virtual memory size in bytes", MetricType::Gauge, field(23));
  gauge("process_start_time_seconds", "Start time of the process since unix epoch in seconds", MetricType::Gauge,
        boot_time + field(22) / ticks);
  gauge("process_threads", "Number of OS threads in the process", MetricType::Gauge, field(20));
  int fds = 0;
  if (DIR* d = opendir("/proc/self/fd")) {
    while (dirent* e = readdir(d))
      if (e->d_name[0] != '.') ++fds;
    closedir(d);
    --fds;  // the directory stream itself
  }
  gauge("process_open_fds", "Number of open file descriptors", MetricType::Gauge, fds);
  rlimit rl{};
  if (getrlimit(RLIMIT_NOFILE, &rl) == 0)
    gauge("process_max_fds", "Maximum number of open file descriptors", MetricType::Gauge,
          static_cast<double>(rl.rlim_cur));
}

}  // namespace locd::server
