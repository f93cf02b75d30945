// Helpers shared by the gRPC services: who is calling, may they, pagination.
//
// Thread safety: ServiceEnv is constant after construction and points at thread-safe objects.
#pragma once

#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <functional>
#include <utility>
#include <string>
#include <vector>

#include "core/common/status.h"
#include "server/auth.h"

namespace locd::server {

class Catalog;
class Engine;
class KeyStore;
class WatchHub;
class StreamRegistry;
class FairExecutor;
class Metrics;

// Everything a service needs; owned by LocdServer.
struct ServiceEnv {
  Catalog* catalog = nullptr;
  Engine* engine = nullptr;
  KeyStore* keys = nullptr;
  WatchHub* hub = nullptr;
  StreamRegistry* streams = nullptr;
  FairExecutor* admin_executor = nullptr;  // admin calls run here (null: inline)
  FairExecutor* query_executor = nullptr;  // Query calls run here (null: inline)
  Metrics* metrics = nullptr;              // null: no --http-listen, nothing recorded
  bool insecure_dev = false;
  size_t max_batch_events = 10000;
  int max_inflight_batches = 8;
  int64_t max_clock_skew_ns = 300'000'000'000;  // device/SetPose times further ahead are refused
  uint64_t max_seq_gap = 1'000'000;              // a seq further ahead of the accepted one is refused
  const std::atomic<bool>* shutting_down = nullptr;  // new streams are refused once set
  const std::atomic<bool>* ready = nullptr;          // false while recovering: every call UNAVAILABLE
  // Admin Backup: writes a checkpoint to a directory; returns (last LSN, bytes).
  std::function<StatusOr<std::pair<uint64_t, uint64_t>>(const std::string&)> backup;
};

// Who is calling: the outcome of authenticating the request's "authorization: Bearer <key>"
// and its optional "x-tenant" header. Built once per request from gRPC metadata (CallerOf) or
// HTTP headers (CallerFromHeaders, server/http_api.cc); the read logic shared by both APIs
// (server/reads.h) takes it. A failed authentication is kept, not returned at once, so that a
// request's own field errors are reported in the same order by both APIs.
struct Caller {
  StatusOr<Principal> principal = Status::Unauthenticated("no credentials");
  std::string x_tenant;  // "" = no header
};

// `authorization`: the header's value, null if the header is absent. Without a header:
// UNAUTHENTICATED, unless insecure_dev (then a global principal). A presented key is always
// checked, also in insecure-dev mode. UNAVAILABLE while the server recovers its state.
Caller CallerFromHeaders(const std::string* authorization, std::string x_tenant, const ServiceEnv& env);
// The caller of a gRPC call (its metadata).
Caller CallerOf(const grpc::CallbackServerContext* ctx, const ServiceEnv& env);

// CallerOf(ctx, env).principal.
StatusOr<Principal> Authenticate(const grpc::CallbackServerContext* ctx, const ServiceEnv& env);

// The caller is authenticated, its x-tenant header (if any) matches `tenant`, and CheckAccess.
Status Authorize(const Caller& caller, const std::string& tenant, Access access, Principal* principal = nullptr);
// Authorize(CallerOf(ctx, env), ...).
Status Authorize(const grpc::CallbackServerContext* ctx, const ServiceEnv& env, const std::string& tenant,
                 Access access, Principal* principal = nullptr);

// AIP-158 style pagination over items sorted by key: the page token is the key of the last
// item returned. INVALID_ARGUMENT for a negative page_size.
template <typename T, typename KeyFn>
Status Paginate(std::vector<T>* items, int32_t page_size, const std::string& token, KeyFn key,
                std::string* next_token) {
  if (page_size < 0) return Status::InvalidArgument("page_size: must be >= 0");
  const size_t size = page_size == 0 ? 100 : std::min<size_t>(static_cast<size_t>(page_size), 1000);
  auto begin = items->begin();
  if (!token.empty())
    begin = std::find_if(items->begin(), items->end(), [&](const T& t) { return key(t) > token; });
  std::vector<T> page;
  for (auto it = begin; it != items->end() && page.size() < size; ++it) page.push_back(std::move(*it));
  const bool more = static_cast<size_t>(begin - items->begin()) + page.size() < items->size();
  next_token->clear();
  if (more && !page.empty()) *next_token = key(page.back());
  *items = std::move(page);
  return Status::Ok();
}

}  // namespace locd::server
