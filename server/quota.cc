#include "server/quota.h"

#include <algorithm>
#include <cmath>
#include <ctime>

#include "locd/v1/resources.pb.h"

namespace locd::server {

Status QuotaExceeded(const std::string& tenant, const char* quota, int64_t limit, const std::string& detail) {
  return Status::ResourceExhausted("tenant '" + tenant + "': quota " + quota + " (" + std::to_string(limit) +
                                   ") exceeded" + (detail.empty() ? "" : ": " + detail) +
                                   "; the global admin raises it with SetTenantQuota");
}

StatusOr<TenantUsage::Reservation> TenantUsage::Reserve(const char* quota, int64_t limit,
                                                         const std::function<int64_t()>& count) const {
  std::lock_guard<std::mutex> l(admission_mu_);
  int64_t& held = reserved_[quota];
  if (count() + held >= limit) return QuotaExceeded(tenant_, quota, limit);
  ++held;
  return Reservation(this, quota);
}

int64_t TenantUsage::reserved(const char* quota) const {
  std::lock_guard<std::mutex> l(admission_mu_);
  auto it = reserved_.find(quota);
  return it == reserved_.end() ? 0 : it->second;
}

void TenantUsage::Reservation::Publish(const std::function<void()>& fn) {
  if (usage_ == nullptr) return;
  std::lock_guard<std::mutex> l(usage_->admission_mu_);
  fn();
  --usage_->reserved_[quota_];
  usage_ = nullptr;
}

double TenantUsage::Bucket::Refill(double rate) {
  const auto now = std::chrono::steady_clock::now();
  if (tokens < 0) {
    tokens = rate;
  } else {
    tokens = std::min(rate, tokens + rate * std::chrono::duration<double>(now - refill).count());
  }
  refill = now;
  return tokens;
}

void TenantUsage::RefillQuery() {
  const auto now = std::chrono::steady_clock::now();
  const double rate = static_cast<double>(quota_.max_query_cpu_ms_per_s);
  if (!query_started_) {
    query_started_ = true;
    query_ms_ = rate;
  } else {
    query_ms_ = std::min(rate, query_ms_ + rate * std::chrono::duration<double>(now - query_refill_).count());
  }
  query_refill_ = now;
}

Status TenantUsage::AdmitQuery() {
  std::lock_guard<std::mutex> l(mu_);
  RefillQuery();
  if (query_ms_ > 0) return Status::Ok();
  const double rate = static_cast<double>(quota_.max_query_cpu_ms_per_s);
  const std::string when = rate > 0 ? "retry in " + std::to_string(static_cast<int64_t>(std::ceil(1e3 * (-query_ms_ + 1e-3) / rate))) + " ms"
                                    : "no reads are allowed";
  return QuotaExceeded(tenant_, "max_query_cpu_ms_per_s", quota_.max_query_cpu_ms_per_s,
                       "the tenant's reads used their CPU budget; " + when);
}

void TenantUsage::ChargeQuery(double cpu_ms) {
  std::lock_guard<std::mutex> l(mu_);
  RefillQuery();
  query_ms_ -= cpu_ms;
}

Status MeteredRead(TenantUsage* usage, const std::function<void()>& read) {
  if (usage == nullptr) {
    read();
    return Status::Ok();
  }
  LOCD_RETURN_IF_ERROR(usage->AdmitQuery());
  auto cpu_ms = [] {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return 1e3 * static_cast<double>(ts.tv_sec) + 1e-6 * static_cast<double>(ts.tv_nsec);
  };
  const double t0 = cpu_ms();
  read();
  usage->ChargeQuery(cpu_ms() - t0);
  return Status::Ok();
}

Status TenantUsage::TakeIngestTokens(int64_t events) {
  std::lock_guard<std::mutex> l(mu_);
  if (static_cast<double>(events) > ingest_.Refill(static_cast<double>(quota_.max_ingest_events_per_s)))
    return QuotaExceeded(tenant_, "max_ingest_events_per_s", quota_.max_ingest_events_per_s,
                         "a batch of " + std::to_string(events) + " events; retry later");
  ingest_.tokens -= static_cast<double>(events);
  return Status::Ok();
}

bool TenantUsage::TakeWatchToken(std::chrono::nanoseconds* retry_after) {
  std::lock_guard<std::mutex> l(mu_);
  const double rate = static_cast<double>(quota_.max_watch_updates_per_s);
  if (watch_.Refill(rate) >= 1) {
    watch_.tokens -= 1;
    return true;
  }
  // A quota of 0 stops pose delivery; check again in a second (SetTenantQuota may raise it).
  const double wait_s = rate > 0 ? (1 - watch_.tokens) / rate : 1.0;
  *retry_after = std::chrono::nanoseconds(static_cast<int64_t>(std::ceil(wait_s * 1e9)));
  return false;
}

void TenantUsage::RefundWatchToken() {
  std::lock_guard<std::mutex> l(mu_);
  watch_.tokens += 1;
}

// One list of the quota fields for both directions.
#define LOCD_QUOTA_FIELDS(X) \
  X(max_sites)               \
  X(max_devices)             \
  X(max_map_tags)            \
  X(max_particles)           \
  X(max_api_keys)            \
  X(max_watchers)            \
  X(max_ingest_events_per_s) \
  X(max_queued_events)       \
  X(max_watch_updates_per_s) \
  X(max_query_cpu_ms_per_s) \
  X(max_webhooks)            \
  X(max_radio_map_readings)

void QuotaToProto(const TenantQuota& q, v1::TenantQuota* out) {
#define LOCD_TO(f) out->set_##f(q.f);
  LOCD_QUOTA_FIELDS(LOCD_TO)
#undef LOCD_TO
}

Status MergeQuota(const v1::TenantQuota& in, TenantQuota* q) {
#define LOCD_CHECK(f) \
  if (in.has_##f() && in.f() < 0) return Status::InvalidArgument("quota." #f ": must be >= 0");
  LOCD_QUOTA_FIELDS(LOCD_CHECK)
#undef LOCD_CHECK
#define LOCD_FROM(f) \
  if (in.has_##f()) q->f = in.f();
  LOCD_QUOTA_FIELDS(LOCD_FROM)
#undef LOCD_FROM
  return Status::Ok();
}

}  // namespace locd::server
