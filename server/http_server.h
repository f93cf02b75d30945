// HttpServer: the daemon's one embedded HTTP server (--http-listen), on civetweb.
//
// Routes are registered by exact path before Start(); every request is dispatched to its
// route's handler on one of civetweb's worker threads. /metrics is the first route; the web
// map, the read-side JSON API and SSE streams of later issues register theirs on the same
// server (docs/architecture.md "HTTP server"). Only GET and HEAD are served (405 otherwise);
// an unknown path is 404.
//
// Thread safety: Handle() before Start() from one thread; handlers run concurrently on the
// server's threads and must be thread-safe. Stop() (and the destructor) waits for running
// handlers to return.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <string>

#include "core/common/status.h"

struct mg_context;
struct mg_connection;

namespace locd::server {

struct HttpRequest {
  std::string method;  // "GET", "HEAD"
  std::string path;    // "/metrics"
  std::string query;   // after '?', undecoded; "" if none
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
};

using HttpHandler = std::function<HttpResponse(const HttpRequest&)>;

class HttpServer {
 public:
  struct Options {
    std::string listen;  // HOST:PORT (IPv6: [::1]:PORT); port 0 picks a free port
    int threads = 4;     // concurrent requests
  };

  explicit HttpServer(Options options);
  ~HttpServer();  // Stop()
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Registers `handler` for `path` (exact match). Before Start().
  void Handle(const std::string& path, HttpHandler handler);

  // Binds and starts serving. UNAVAILABLE naming the address if it cannot be bound.
  Status Start();
  // The bound port (after Start).
  int port() const { return port_; }
  void Stop();

 private:
  static int Dispatch(mg_connection* conn, void* self);

  // Constant after Start().
  const Options options_;
  std::map<std::string, HttpHandler> routes_;
  mg_context* ctx_ = nullptr;
  int port_ = 0;
};

// Splits "HOST:PORT" / "[v6]:PORT": INVALID_ARGUMENT naming `flag` unless the port is 0..65535
// and the host is not empty.
Status CheckHostPort(const std::string& listen, const std::string& flag);

}  // namespace locd::server
