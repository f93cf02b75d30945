// HttpServer: the daemon's one embedded HTTP server (--http-listen), on civetweb.
//
// Routes are registered before Start(): exact paths first, then prefixes (the longest
// registered prefix that starts the path wins). Every request is dispatched to its route's
// handler on one of civetweb's worker threads. /metrics, the read-side JSON API (/v1/...,
// server/http_api.h) and the web map share the server (docs/architecture.md "HTTP server").
// Only GET and HEAD are served (405 otherwise); an unknown path is 404.
//
// Streaming (SSE): a handler may return a response with `stream` set; the server then sends
// the status line and headers without a length and calls stream(writer) on the same worker
// thread, which writes chunks until it returns (the client went away, the server stops, or the
// handler is done). A stream holds its worker thread, so the pool has `threads` workers for
// requests plus `max_streams` for streams, and a stream beyond max_streams is refused
// (`refuse_stream`, default 503 text), so streams never starve /metrics or JSON requests.
// A stream whose write stays blocked for stream_write_timeout (a client that stopped reading) is
// closed by the server's reaper thread. Stop() closes every open stream (a write fails at once,
// even a blocked one, HttpStream::OnClose callbacks run)
// and returns once the handlers did: bounded by how long a handler takes to notice, which for
// the API's SSE handler is a condition-variable wake-up.
//
// Thread safety: Handle*() before Start() from one thread; handlers run concurrently on the
// server's threads and must be thread-safe. Stop() (and the destructor) waits for running
// handlers to return.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "core/common/status.h"
#include "server/thread_annotations.h"

struct mg_context;
struct mg_connection;

namespace locd::server {

struct HttpRequest {
  std::string method;  // "GET", "HEAD"
  std::string path;    // "/metrics", URL-decoded by civetweb
  std::string query;   // after '?', undecoded; "" if none
  std::vector<std::pair<std::string, std::string>> headers;  // as received
  // The value of header `name` (case-insensitive), null if absent.
  const std::string* Header(std::string_view name) const;
};

// The decoded query string: ?a=1&b=x%20y → {a: "1", b: "x y"}. INVALID_ARGUMENT naming the
// parameter for a malformed escape or a parameter given twice. '+' decodes to a space.
StatusOr<std::map<std::string, std::string>> ParseQuery(std::string_view query);

// The writer of a streaming response. Thread safety: Write from the handler's thread only;
// closed() and OnClose from any thread.
class HttpStream {
 public:
  virtual ~HttpStream() = default;
  // Writes `data` to the client. False once the client went away or the server is stopping:
  // the handler then returns.
  virtual bool Write(std::string_view data) = 0;
  virtual bool closed() const = 0;
  // `fn` runs once when the stream closes (Stop(), or a failed write), on the closing thread,
  // at once if it is already closed. Lets a handler that waits for its own events wake up.
  // One callback per stream; a second call replaces the first.
  virtual void OnClose(std::function<void()> fn) = 0;
};

struct HttpResponse {
  HttpResponse() = default;
  HttpResponse(int status, std::string content_type, std::string body)
      : status(status), content_type(std::move(content_type)), body(std::move(body)) {}

  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;  // extra response headers
  // Set: a streaming response (body ignored); called on the worker thread after the headers.
  std::function<void(HttpStream&)> stream;
  // Kept by the server until the response is written (a stream: until it ends), then released:
  // what the request holds while it occupies a worker (a tenant's slot, server/key_limiter.h).
  std::shared_ptr<const void> hold;
};

using HttpHandler = std::function<HttpResponse(const HttpRequest&)>;

class HttpServer {
 public:
  struct Options {
    std::string listen;    // HOST:PORT (IPv6: [::1]:PORT); port 0 picks a free port
    int threads = 4;       // concurrent non-streaming requests
    int max_streams = 64;  // concurrent streaming responses (each holds a worker thread)
    // A stream whose write has been blocked this long (the client stopped reading) is closed,
    // so a stalled client cannot hold a worker and a stream slot for ever.
    std::chrono::milliseconds stream_write_timeout{10000};
    // The response to a stream beyond max_streams; `message` names the limit.
    std::function<HttpResponse(const std::string& message)> refuse_stream;
  };

  explicit HttpServer(Options options);
  ~HttpServer();  // Stop()
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Registers `handler` for `path` (exact match). Before Start().
  void Handle(const std::string& path, HttpHandler handler);
  // Registers `handler` for every path starting with `prefix` that has no exact route (the
  // longest matching prefix wins). Before Start().
  void HandlePrefix(const std::string& prefix, HttpHandler handler);

  // Binds and starts serving. UNAVAILABLE naming the address if it cannot be bound.
  Status Start();
  // The bound port (after Start).
  int port() const { return port_; }
  // Streams open now.
  int open_streams() const { return open_streams_.load(); }
  // Closes every open stream, waits for running handlers and stops. Idempotent.
  void Stop();

  class Stream;  // the HttpStream of one connection (http_server.cc)

 private:
  static int Dispatch(mg_connection* conn, void* self);
  const HttpHandler* Route(const std::string& path) const;
  void RunStream(mg_connection* conn, const HttpResponse& resp, bool head);

  // Constant after Start().
  const Options options_;
  std::map<std::string, HttpHandler> routes_;
  std::map<std::string, HttpHandler> prefixes_;
  mg_context* ctx_ = nullptr;
  int port_ = 0;

  std::atomic<int> open_streams_{0};
  Mutex mu_;
  bool stopping_ LOCD_GUARDED_BY(mu_) = false;
  std::set<Stream*> streams_ LOCD_GUARDED_BY(mu_);
  std::condition_variable reaper_cv_;
  std::thread reaper_;  // closes streams whose write is blocked beyond stream_write_timeout
};

// The reason phrase of an HTTP status ("Not Found"), "" if unknown.
const char* HttpReasonPhrase(int status);

// Splits "HOST:PORT" / "[v6]:PORT": INVALID_ARGUMENT naming `flag` unless the port is 0..65535
// and the host is not empty.
Status CheckHostPort(const std::string& listen, const std::string& flag);

}  // namespace locd::server
