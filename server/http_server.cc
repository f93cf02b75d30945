#include "server/http_server.h"

#include <arpa/inet.h>
#include <civetweb.h>
#include <dirent.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/stat.h>
#include <strings.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <string_view>
#include <thread>

namespace locd::server {

namespace {

std::string ExtraHeaders(const HttpResponse& r) {
  std::string h;
  for (const auto& [k, v] : r.headers) h += k + ": " + v + "\r\n";
  return h;
}

void Send(mg_connection* conn, const HttpResponse& r, bool head, const std::string& extra_headers = "") {
  mg_printf(conn,
            "HTTP/1.1 %d %s\r\nContent-Type: %s\r\nContent-Length: %zu\r\nCache-Control: no-store\r\n%s%s"
            "Connection: close\r\n\r\n",
            r.status, HttpReasonPhrase(r.status), r.content_type.c_str(), r.body.size(), ExtraHeaders(r).c_str(),
            extra_headers.c_str());
  if (!head && !r.body.empty()) mg_write(conn, r.body.data(), r.body.size());
}

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

StatusOr<std::string> UrlDecode(std::string_view s, std::string_view what) {
  std::string out;
  out.reserve(s.size());
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '+') {
      out += ' ';
    } else if (s[i] == '%') {
      const int hi = i + 1 < s.size() ? HexValue(s[i + 1]) : -1;
      const int lo = i + 2 < s.size() ? HexValue(s[i + 2]) : -1;
      if (hi < 0 || lo < 0)
        return Status::InvalidArgument("query parameter '" + std::string(what) + "': malformed %-escape");
      out += static_cast<char>(hi * 16 + lo);
      i += 2;
    } else {
      out += s[i];
    }
  }
  return out;
}

// Connects to `listen`'s port once and closes (a wildcard host: its loopback). civetweb's
// listener polls with a 2 s quantum; a connection wakes it up to see that it must stop.
void Poke(const std::string& listen, int port) {
  std::string host = listen.substr(0, listen.rfind(':'));
  if (host.size() >= 2 && host.front() == '[') host = host.substr(1, host.size() - 2);
  if (host == "0.0.0.0" || host.empty()) host = "127.0.0.1";
  if (host == "::") host = "::1";
  addrinfo hints{};
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  if (getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &res) != 0 || res == nullptr) return;
  const int fd = socket(res->ai_family, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd >= 0) {
    (void)connect(fd, res->ai_addr, res->ai_addrlen);
    close(fd);
  }
  freeaddrinfo(res);
}

// The socket of the connection from `remote_addr`:`remote_port` to our `local_port` (-1 if
// not found). civetweb does not expose a connection's socket; a stream needs it to interrupt a
// write blocked on a client that stopped reading (Stop). One scan of /proc/self/fd per stream.
int FindSocket(const char* remote_addr, int remote_port, int local_port) {
  DIR* dir = opendir("/proc/self/fd");
  if (dir == nullptr) return -1;
  int found = -1;
  while (dirent* e = readdir(dir)) {
    const int fd = std::atoi(e->d_name);
    struct stat st;
    if (e->d_name[0] < '0' || e->d_name[0] > '9' || fstat(fd, &st) != 0 || !S_ISSOCK(st.st_mode)) continue;
    sockaddr_storage peer{}, local{};
    socklen_t plen = sizeof peer, llen = sizeof local;
    if (getpeername(fd, reinterpret_cast<sockaddr*>(&peer), &plen) != 0 ||
        getsockname(fd, reinterpret_cast<sockaddr*>(&local), &llen) != 0)
      continue;
    char text[INET6_ADDRSTRLEN] = {0};
    int pport = 0, lport = 0;
    if (peer.ss_family == AF_INET) {
      const auto* a = reinterpret_cast<const sockaddr_in*>(&peer);
      inet_ntop(AF_INET, &a->sin_addr, text, sizeof text);
      pport = ntohs(a->sin_port);
      lport = ntohs(reinterpret_cast<const sockaddr_in*>(&local)->sin_port);
    } else if (peer.ss_family == AF_INET6) {
      const auto* a = reinterpret_cast<const sockaddr_in6*>(&peer);
      inet_ntop(AF_INET6, &a->sin6_addr, text, sizeof text);
      pport = ntohs(a->sin6_port);
      lport = ntohs(reinterpret_cast<const sockaddr_in6*>(&local)->sin6_port);
    } else {
      continue;
    }
    if (pport == remote_port && lport == local_port && std::strcmp(text, remote_addr) == 0) {
      found = fd;
      break;
    }
  }
  closedir(dir);
  return found;
}

}  // namespace

const char* HttpReasonPhrase(int status) {
  switch (status) {
    case 200: return "OK";
    case 400: return "Bad Request";
    case 401: return "Unauthorized";
    case 403: return "Forbidden";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 409: return "Conflict";
    case 429: return "Too Many Requests";
    case 499: return "Client Closed Request";
    case 500: return "Internal Server Error";
    case 501: return "Not Implemented";
    case 503: return "Service Unavailable";
    case 504: return "Gateway Timeout";
    default: return "";
  }
}

const std::string* HttpRequest::Header(std::string_view name) const {
  for (const auto& [k, v] : headers)
    if (k.size() == name.size() && strncasecmp(k.data(), name.data(), name.size()) == 0) return &v;
  return nullptr;
}

StatusOr<std::map<std::string, std::string>> ParseQuery(std::string_view query) {
  std::map<std::string, std::string> out;
  while (!query.empty()) {
    const size_t amp = query.find('&');
    const std::string_view part = query.substr(0, amp);
    query = amp == std::string_view::npos ? std::string_view() : query.substr(amp + 1);
    if (part.empty()) continue;
    const size_t eq = part.find('=');
    LOCD_ASSIGN_OR_RETURN(std::string key, UrlDecode(part.substr(0, eq), part.substr(0, eq)));
    std::string value;
    if (eq != std::string_view::npos) {
      LOCD_ASSIGN_OR_RETURN(value, UrlDecode(part.substr(eq + 1), key));
    }
    if (key.empty()) return Status::InvalidArgument("query: a parameter without a name");
    if (!out.emplace(key, std::move(value)).second)
      return Status::InvalidArgument("query parameter '" + key + "': given more than once");
  }
  return out;
}

Status CheckHostPort(const std::string& listen, const std::string& flag) {
  const size_t colon = listen.rfind(':');
  auto bad = [&](const std::string& why) {
    return Status::InvalidArgument(flag + " '" + listen + "': " + why + " (expected HOST:PORT, e.g. 127.0.0.1:9464)");
  };
  if (colon == std::string::npos) return bad("no port");
  const std::string host = listen.substr(0, colon);
  const std::string port = listen.substr(colon + 1);
  if (host.empty() || host == "[]") return bad("no host");
  if (host.front() == '[' && host.back() != ']') return bad("unterminated [IPv6] host");
  if (host.front() != '[' && host.find(':') != std::string::npos) return bad("an IPv6 host needs brackets");
  if (port.empty() || port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos ||
      std::stoi(port) > 65535)
    return bad("port must be 0..65535");
  return Status::Ok();
}

// The HttpStream of one connection: writes go straight to the socket; Close() (Stop, or a
// failed write) makes every later write fail and runs the handler's OnClose callback.
class HttpServer::Stream final : public HttpStream {
 public:
  Stream(mg_connection* conn, int local_port) : conn_(conn) {
    const mg_request_info* ri = mg_get_request_info(conn);
    fd_ = FindSocket(ri->remote_addr, ri->remote_port, local_port);
  }

  bool Write(std::string_view data) override {
    if (closed_.load(std::memory_order_acquire)) return false;
    if (data.empty()) return true;
    write_start_ns_.store(std::chrono::steady_clock::now().time_since_epoch().count());
    const bool ok = mg_write(conn_, data.data(), data.size()) == static_cast<int>(data.size());
    write_start_ns_.store(0);
    if (!ok) {
      Close();
      return false;
    }
    return true;
  }
  // True iff a write has been blocked since before `deadline_ns` (steady clock).
  bool WriteBlockedSince(int64_t deadline_ns) const {
    const int64_t t = write_start_ns_.load();
    return t != 0 && t < deadline_ns;
  }
  bool closed() const override { return closed_.load(std::memory_order_acquire); }
  void OnClose(std::function<void()> fn) override {
    {
      MutexLock l(&mu_);
      if (!closed_.load()) {
        on_close_ = std::move(fn);
        return;
      }
    }
    fn();
  }
  void Close() {
    std::function<void()> fn;
    {
      MutexLock l(&mu_);
      if (closed_.exchange(true)) return;
      fn = std::move(on_close_);
    }
    // A write blocked on a client that stopped reading returns at once (civetweb would
    // otherwise wait out its poll quantum); the connection is still open while we are
    // registered, so the descriptor is ours.
    if (fd_ >= 0) shutdown(fd_, SHUT_RDWR);
    if (fn) fn();
  }

 private:
  mg_connection* const conn_;
  int fd_ = -1;
  std::atomic<int64_t> write_start_ns_{0};  // steady clock; 0 = no write in progress
  std::atomic<bool> closed_{false};
  Mutex mu_;
  std::function<void()> on_close_ LOCD_GUARDED_BY(mu_);
};

HttpServer::HttpServer(Options options) : options_(std::move(options)) {}

HttpServer::~HttpServer() { Stop(); }

void HttpServer::Handle(const std::string& path, HttpHandler handler) { routes_[path] = std::move(handler); }

void HttpServer::HandlePrefix(const std::string& prefix, HttpHandler handler) {
  prefixes_[prefix] = std::move(handler);
}

Status HttpServer::Start() {
  LOCD_RETURN_IF_ERROR(CheckHostPort(options_.listen, "--http-listen"));
  // Streams hold a worker each: `threads` more stay for the requests.
  const std::string threads = std::to_string(std::max(1, options_.threads) + std::max(0, options_.max_streams));
  const char* opts[] = {"listening_ports", options_.listen.c_str(), "num_threads", threads.c_str(),
                        "request_timeout_ms", "10000", "enable_keep_alive", "no", nullptr};
  mg_callbacks callbacks;
  std::memset(&callbacks, 0, sizeof callbacks);
  char error_text[256] = {0};
  unsigned error_code = 0;
  mg_error_data error;
  error.code = &error_code;
  error.text = error_text;
  error.text_buffer_size = sizeof error_text;
  mg_init_data init;
  init.callbacks = &callbacks;
  init.user_data = this;
  init.configuration_options = opts;
  ctx_ = mg_start2(&init, &error);
  if (ctx_ == nullptr)
    return Status::Unavailable("--http-listen '" + options_.listen + "': cannot serve HTTP: " +
                               (error_text[0] ? std::string(error_text) : std::string("civetweb failed to start")));
  mg_set_request_handler(ctx_, "/", &HttpServer::Dispatch, this);
  mg_server_port ports[4];
  const int n = mg_get_server_ports(ctx_, 4, ports);
  if (n > 0) port_ = ports[0].port;
  reaper_ = std::thread([this] {
    const auto period = std::min<std::chrono::milliseconds>(std::chrono::milliseconds(1000),
                                                            options_.stream_write_timeout / 4 + std::chrono::milliseconds(1));
    UniqueLock l(&mu_);
    while (!stopping_) {
      l.WaitFor(reaper_cv_, period, [&]() LOCD_REQUIRES(mu_) { return stopping_; });
      const int64_t deadline = (std::chrono::steady_clock::now() - options_.stream_write_timeout).time_since_epoch().count();
      for (Stream* s : streams_)
        if (s->WriteBlockedSince(deadline)) s->Close();
    }
  });
  return Status::Ok();
}

void HttpServer::Stop() {
  if (ctx_ == nullptr) return;
  {
    MutexLock l(&mu_);
    stopping_ = true;
    for (Stream* s : streams_) s->Close();
  }
  reaper_cv_.notify_all();
  if (reaper_.joinable()) reaper_.join();
  std::atomic<bool> stopped{false};
  std::thread poker([&] {
    while (!stopped.load()) {
      Poke(options_.listen, port_);
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  });
  mg_stop(ctx_);  // joins the workers: every stream handler has returned
  stopped.store(true);
  poker.join();
  ctx_ = nullptr;
}

const HttpHandler* HttpServer::Route(const std::string& path) const {
  auto it = routes_.find(path);
  if (it != routes_.end()) return &it->second;
  const HttpHandler* best = nullptr;
  size_t best_len = 0;
  for (const auto& [prefix, handler] : prefixes_)
    if (path.compare(0, prefix.size(), prefix) == 0 && prefix.size() >= best_len) {
      best = &handler;
      best_len = prefix.size();
    }
  return best;
}

void HttpServer::RunStream(mg_connection* conn, const HttpResponse& resp, bool head) {
  auto refuse = [&](int status, const std::string& message) {
    HttpResponse r = options_.refuse_stream ? options_.refuse_stream(message)
                                            : HttpResponse{status, "text/plain; charset=utf-8", message + "\n"};
    Send(conn, r, head);
  };
  if (open_streams_.fetch_add(1) >= options_.max_streams) {
    open_streams_.fetch_sub(1);
    refuse(429, "too many open streams on this server: the limit is " + std::to_string(options_.max_streams) +
                    " (--http-max-streams)");
    return;
  }
  Stream stream(conn, port_);
  {
    MutexLock l(&mu_);
    if (stopping_) stream.Close();
    streams_.insert(&stream);
  }
  mg_printf(conn, "HTTP/1.1 %d %s\r\nContent-Type: %s\r\nCache-Control: no-store\r\nX-Accel-Buffering: no\r\n%s"
            "Connection: close\r\n\r\n",
            resp.status, HttpReasonPhrase(resp.status), resp.content_type.c_str(), ExtraHeaders(resp).c_str());
  if (!head && !stream.closed()) {
    try {
      resp.stream(stream);
    } catch (const std::exception&) {
      // The headers are out; the client sees the stream end.
    }
  }
  {
    MutexLock l(&mu_);
    streams_.erase(&stream);
  }
  open_streams_.fetch_sub(1);
}

int HttpServer::Dispatch(mg_connection* conn, void* self_ptr) {
  HttpServer* self = static_cast<HttpServer*>(self_ptr);
  const mg_request_info* ri = mg_get_request_info(conn);
  HttpRequest req;
  req.method = ri->request_method ? ri->request_method : "";
  req.path = ri->local_uri ? ri->local_uri : "";
  req.query = ri->query_string ? ri->query_string : "";
  for (int i = 0; i < ri->num_headers; ++i)
    req.headers.emplace_back(ri->http_headers[i].name ? ri->http_headers[i].name : "",
                             ri->http_headers[i].value ? ri->http_headers[i].value : "");
  const bool head = req.method == "HEAD";
  if (req.method != "GET" && !head) {
    Send(conn, {405, "text/plain; charset=utf-8", "method " + req.method + " not allowed: only GET and HEAD\n"}, false,
         "Allow: GET, HEAD\r\n");
    return 405;
  }
  const HttpHandler* handler = self->Route(req.path);
  if (handler == nullptr) {
    std::string known;
    for (const auto& [p, h] : self->routes_) known += (known.empty() ? "" : ", ") + p;
    for (const auto& [p, h] : self->prefixes_) known += (known.empty() ? "" : ", ") + p + "...";
    Send(conn, {404, "text/plain; charset=utf-8", "not found: " + req.path + " (served: " + known + ")\n"}, head);
    return 404;
  }
  HttpResponse resp;
  try {
    resp = (*handler)(req);
  } catch (const std::exception& e) {
    resp = {500, "text/plain; charset=utf-8", std::string("internal error: ") + e.what() + "\n"};
  }
  if (resp.stream) {
    self->RunStream(conn, resp, head);
    return resp.status;
  }
  Send(conn, resp, head);
  return resp.status;
}

}  // namespace locd::server
