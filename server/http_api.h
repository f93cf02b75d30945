// The HTTP/JSON read API (/v1/..., docs/api.md "HTTP/JSON API"): the read side of the gRPC API
// for systems that do not speak gRPC, on the daemon's HTTP server (server/http_server.h).
//
// Same keys (Authorization: Bearer, x-tenant), same logic (server/reads.h: the very functions
// the gRPC Query, Admin and Watch services call), same messages: bodies are the protobuf JSON
// mapping of the gRPC responses, errors `{"code", "status", "message"}` with the gRPC code and
// an HTTP status mapped from it (HttpStatusOf). /events is a Server-Sent Events stream fed by the
// WatchHub exactly like Watch (same conflation, tenant watcher quota and watch budget).
//
// Thread safety: the handlers are thread-safe (they run on the HTTP server's workers); an SSE
// handler blocks its worker only (never an engine worker), waiting on its own condition variable.
#pragma once

#include <chrono>

#include "core/common/status.h"
#include "server/edge.h"
#include "server/http_server.h"

namespace locd::server {

struct HttpApiOptions {
  std::chrono::milliseconds keepalive{15000};  // an SSE ": keepalive" comment when idle this long
  // What one caller's tenant (the global admin counts as one) may hold of the HTTP server's
  // workers at a time: requests being served or written, and SSE streams open. Beyond it a
  // request is answered 429 RESOURCE_EXHAUSTED naming the flag, with Retry-After.
  int tenant_requests = 2;
  int tenant_streams = 16;
  // How long one request of a tenant at its limit may wait for a slot (server/key_limiter.h):
  // a client's next request can arrive before the worker of its last one has let go.
  std::chrono::milliseconds tenant_grace{20};
};

// Registers the API under /v1/ on `http` (before Start). `env` is copied.
void RegisterHttpApi(HttpServer* http, const ServiceEnv& env, HttpApiOptions options = {});

// grpc-gateway's mapping of a status code to an HTTP status (OK 200, NOT_FOUND 404, ...).
int HttpStatusOf(StatusCode code);
// `{"code": 5, "status": "NOT_FOUND", "message": "..."}` with HttpStatusOf(st.code()).
HttpResponse JsonError(const Status& st);

}  // namespace locd::server
