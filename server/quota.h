// Per-tenant quotas and the usage counters they are checked against (docs/api.md "Quotas").
//
// Every tenant has limits on what it may create and on the load it may put on the daemon, so
// that nothing one tenant does changes what another tenant sees, waits for or pays. The
// defaults below apply to every tenant; the global admin changes a tenant's with
// Admin.SetTenantQuota (persisted in the catalog). A refusal is RESOURCE_EXHAUSTED naming the
// tenant, the quota and its value.
//
// Thread safety: TenantUsage is thread-safe (atomics and a mutex for the token bucket).
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>

#include "core/common/status.h"

namespace locd::server {

struct TenantQuota {
  int64_t max_sites = 100;
  int64_t max_devices = 10'000;            // over all the tenant's sites
  int64_t max_map_tags = 2'000'000;        // per site map (grids expanded)
  int64_t max_radio_map_readings = 500'000;  // survey readings of one site map's radio map
  int64_t max_particles = 10'000;          // per particle-filter device
  int64_t max_api_keys = 100;
  int64_t max_watchers = 100;              // concurrent Watch streams
  int64_t max_ingest_events_per_s = 500'000;  // sustained (1000 vehicles at native rates: 383 k/s)
  int64_t max_queued_events = 200'000;     // queued for the workers and held for reordering
  int64_t max_watch_updates_per_s = 20'000;  // poses written to all its Watch streams
  int64_t max_webhooks = 20;               // over all the tenant's sites (one delivery thread each)
  int64_t max_query_cpu_ms_per_s = 500;    // CPU of its reads (Query calls, HTTP API): half a core
};

// The quota's field names, as in the API and error messages.
Status QuotaExceeded(const std::string& tenant, const char* quota, int64_t limit, const std::string& detail = "");

class TenantUsage {
 public:
  explicit TenantUsage(std::string tenant, TenantQuota q = {}) : tenant_(std::move(tenant)), quota_(q) {}

  const std::string& tenant() const { return tenant_; }
  TenantQuota quota() const {
    std::lock_guard<std::mutex> l(mu_);
    return quota_;
  }
  void set_quota(const TenantQuota& q) {
    std::lock_guard<std::mutex> l(mu_);
    quota_ = q;
  }

  // A count-then-commit quota (max_devices, max_webhooks) kept exact without holding a lock
  // across the commit (an fsync with --sync always): Reserve checks `count()` plus the places
  // held by creations in progress against `limit` and holds one place; the creation builds and
  // commits meanwhile, then Publish(fn) runs `fn` — which makes count() include the new object —
  // and lets the place go in one step. A Reservation dropped unpublished (the creation failed)
  // gives its place back. So creations in different sites of one tenant (a tenant admin's
  // beside the global admin's) cannot both pass the check, and none waits for another's commit.
  class Reservation {
   public:
    Reservation(Reservation&& o) noexcept : usage_(o.usage_), quota_(o.quota_) { o.usage_ = nullptr; }
    Reservation(const Reservation&) = delete;
    Reservation& operator=(const Reservation&) = delete;
    Reservation& operator=(Reservation&&) = delete;
    ~Reservation() { Publish([] {}); }
    void Publish(const std::function<void()>& fn);

   private:
    friend class TenantUsage;
    Reservation(const TenantUsage* usage, const char* quota) : usage_(usage), quota_(quota) {}
    const TenantUsage* usage_;  // null once published
    const char* quota_;
  };
  // RESOURCE_EXHAUSTED naming `quota` and `limit` if count() + the places reserved for `quota`
  // reach `limit`. count() runs under the reservation mutex (take no lock there that is held
  // around a Reserve or a Publish).
  StatusOr<Reservation> Reserve(const char* quota, int64_t limit, const std::function<int64_t()>& count) const;
  // Places of `quota` held now (tests).
  int64_t reserved(const char* quota) const;

  // Ingest rate: takes `events` tokens from a bucket refilled at max_ingest_events_per_s
  // (capacity one second's worth). RESOURCE_EXHAUSTED if not enough are there.
  Status TakeIngestTokens(int64_t events);
  // Watch delivery: takes one token from a bucket refilled at max_watch_updates_per_s. If
  // there is none, returns false and sets *retry_after to when the next one is there.
  bool TakeWatchToken(std::chrono::nanoseconds* retry_after);
  void RefundWatchToken();
  // Reads (Query calls, HTTP API requests): a read may start while the tenant's bucket of CPU
  // milliseconds (refilled at max_query_cpu_ms_per_s, capacity one second's worth) is above
  // zero, else RESOURCE_EXHAUSTED naming the quota and when to retry; ChargeQuery takes the CPU
  // the read measured afterwards, so a costly read leaves a debt the next ones wait out.
  Status AdmitQuery();
  void ChargeQuery(double cpu_ms);

  // Events of this tenant queued or buffered: admission against max_queued_events.
  std::atomic<int64_t> queued_events{0};
  std::atomic<int64_t> watchers{0};
  // Metrics (server/metrics.h): batches the ingest edge accepted and handed to the shards, and
  // their events. One relaxed add per batch.
  std::atomic<uint64_t> ingest_batches{0};
  std::atomic<uint64_t> ingest_events{0};
  // Webhooks (server/webhooks.h): deliveries acknowledged, failed attempts, events dropped, and
  // events queued now over all the tenant's webhooks.
  std::atomic<uint64_t> webhook_delivered{0};
  std::atomic<uint64_t> webhook_failed_attempts{0};
  std::atomic<uint64_t> webhook_dropped{0};
  std::atomic<int64_t> webhook_queued{0};

 private:
  const std::string tenant_;
  mutable std::mutex mu_;
  mutable std::mutex admission_mu_;
  mutable std::map<std::string, int64_t> reserved_;  // per quota name; protected by admission_mu_
  struct Bucket {
    double tokens = -1;  // < 0: full (first use)
    std::chrono::steady_clock::time_point refill;
    // Refills at `rate` per second, capacity one second's worth; returns the tokens there.
    double Refill(double rate);
  };
  TenantQuota quota_;  // protected by mu_
  Bucket ingest_;      // protected by mu_
  Bucket watch_;       // protected by mu_
  // Query CPU, ms; may go below zero (a debt). Protected by mu_.
  double query_ms_ = 0;
  bool query_started_ = false;
  std::chrono::steady_clock::time_point query_refill_;
  void RefillQuery();  // requires mu_
};

// Runs `read`, one read of `usage`'s tenant (null: not metered — the global admin's): while the
// tenant's max_query_cpu_ms_per_s budget is spent it is not run and AdmitQuery's refusal is
// returned; else the calling thread's CPU time during `read` is charged.
Status MeteredRead(TenantUsage* usage, const std::function<void()>& read);

}  // namespace locd::server

namespace locd::v1 {
class TenantQuota;
}

namespace locd::server {

void QuotaToProto(const TenantQuota& q, v1::TenantQuota* out);
// Applies the fields set in `in` to `q`; INVALID_ARGUMENT naming a negative field.
Status MergeQuota(const v1::TenantQuota& in, TenantQuota* q);

}  // namespace locd::server
