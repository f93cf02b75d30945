// Prometheus metrics of locd (docs/operations.md "Metrics").
//
// Two kinds of sources, so that the hot path pays almost nothing:
// - Recorded as they happen, lock-free: the latency histograms below (relaxed atomic
//   increments, one per batch or per sampled filter update) and the per-tenant batch/event
//   counters in TenantUsage (server/quota.h, one atomic add per batch). The RPC table takes a
//   short mutex once per finished RPC (not per event; an ingest stream is one RPC).
// - Read at scrape time: per-device counters the shard workers already keep
//   (DeviceStatsSnapshot), device status and filter kind, watchers, queued events, history and
//   store sizes — summed per tenant while /metrics is rendered.
//
// Labels are bounded: tenant (only tenants that exist), filter kind, status, method, code,
// store family. Never a device or a site.
//
// Thread safety: every member function is thread-safe.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <tuple>
#include <vector>

#include "server/thread_annotations.h"

namespace prometheus {
struct MetricFamily;
}

namespace locd::server {

class Catalog;
class Store;

// A fixed-bucket histogram of durations, lock-free: Observe is a few relaxed atomic adds.
class LatencyHistogram {
 public:
  static constexpr size_t kMaxBuckets = 20;
  // Upper bounds in seconds, ascending (at most kMaxBuckets; +Inf is implicit).
  explicit LatencyHistogram(std::vector<double> bounds_s);
  LatencyHistogram(const LatencyHistogram&) = delete;
  LatencyHistogram& operator=(const LatencyHistogram&) = delete;

  void ObserveNs(int64_t ns);

  struct Snapshot {
    std::vector<double> bounds_s;
    std::vector<uint64_t> cumulative;  // one per bound, then +Inf
    uint64_t count = 0;
    double sum_s = 0;
  };
  Snapshot Read() const;

 private:
  // Constant after construction.
  std::vector<double> bounds_s_;
  std::vector<int64_t> bounds_ns_;
  std::array<std::atomic<uint64_t>, kMaxBuckets + 1> counts_{};
  std::atomic<uint64_t> sum_ns_{0};
};

// Estimator update time per filter kind, sampled: the pipeline times one update in
// kSampleEvery per device (two clock reads), so the cost per event stays a counter test.
class FilterTiming {
 public:
  static constexpr uint64_t kSampleEvery = 16;
  FilterTiming();  // one histogram per KnownFilterKinds() entry, and "other"
  // The histogram of `kind` ("cekf", "pf", ...; unknown kinds share "other").
  LatencyHistogram& ForKind(std::string_view kind);
  // (kind, histogram) for every kind, in a fixed order.
  std::vector<std::pair<std::string, const LatencyHistogram*>> All() const;

 private:
  // Constant after construction.
  std::vector<std::string> kinds_;  // the last is "other"
  std::vector<std::unique_ptr<LatencyHistogram>> h_;
};

class Metrics {
 public:
  Metrics();
  Metrics(const Metrics&) = delete;
  Metrics& operator=(const Metrics&) = delete;

  // Batch received by the ingest edge -> applied by every shard it touched (its events are
  // applied or held in the reorder buffer).
  LatencyHistogram ingest_apply;
  // Batch received -> its IngestAck handed to gRPC (ingest_apply plus the stream's ordering).
  LatencyHistogram ack;
  // Pose published by its shard -> written to a Watch stream (queueing and rate limiting).
  LatencyHistogram watch_delivery;
  FilterTiming filter_update;

  // One finished RPC: full method name ("/locd.v1.Query/GetPose"), gRPC code number, and the
  // tenant it was for ("" when unknown; the caller checks the tenant exists).
  void CountRpc(const std::string& tenant, const std::string& method, int code);
  // One answered request of the HTTP/JSON API: the tenant it was for ("" when unknown), the
  // route's template ("/v1/tenants/{tenant}/sites/{site}/poses", "other" for an unknown path:
  // the label set stays bounded) and the HTTP status.
  void CountHttp(const std::string& tenant, const std::string& route, int status);

  // What the daemon reports of itself besides the catalog: serving, and the engine's watchdog.
  struct ServingState {
    bool ready = false;
    int workers_stalled = 0;      // shard workers running one task beyond --stall-budget-ms now
    uint64_t worker_stalls = 0;   // stalls seen since the start
  };
  // Every metric family: the recorded ones, the catalog's per-tenant aggregates, the store's
  // sizes (store may be null: ephemeral) and the process metrics.
  std::vector<prometheus::MetricFamily> Collect(const Catalog& catalog, const Store* store,
                                                const ServingState& state) const;
  // Collect() in the Prometheus text exposition format (version 0.0.4).
  std::string RenderText(const Catalog& catalog, const Store* store, const ServingState& state) const;

 private:
  mutable Mutex mu_;
  std::map<std::tuple<std::string, std::string, int>, uint64_t> rpcs_ LOCD_GUARDED_BY(mu_);
  std::map<std::tuple<std::string, std::string, int>, uint64_t> http_ LOCD_GUARDED_BY(mu_);
};

// The process_* metrics of the Prometheus client conventions, read from /proc/self.
void CollectProcessMetrics(std::vector<prometheus::MetricFamily>* out);

}  // namespace locd::server
