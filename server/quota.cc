#include "server/quota.h"

#include <algorithm>

#include "locd/v1/resources.pb.h"

namespace locd::server {

Status QuotaExceeded(const std::string& tenant, const char* quota, int64_t limit, const std::string& detail) {
  return Status::ResourceExhausted("tenant '" + tenant + "': quota " + quota + " (" + std::to_string(limit) +
                                   ") exceeded" + (detail.empty() ? "" : ": " + detail) +
                                   "; the global admin raises it with SetTenantQuota");
}

Status TenantUsage::TakeIngestTokens(int64_t events) {
  std::lock_guard<std::mutex> l(mu_);
  const double rate = static_cast<double>(quota_.max_ingest_events_per_s);
  const auto now = std::chrono::steady_clock::now();
  if (tokens_ < 0) {
    tokens_ = rate;
  } else {
    tokens_ = std::min(rate, tokens_ + rate * std::chrono::duration<double>(now - refill_).count());
  }
  refill_ = now;
  if (static_cast<double>(events) > tokens_)
    return QuotaExceeded(tenant_, "max_ingest_events_per_s", quota_.max_ingest_events_per_s,
                         "a batch of " + std::to_string(events) + " events; retry later");
  tokens_ -= static_cast<double>(events);
  return Status::Ok();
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
  X(max_queued_events)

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
