#include "server/http_server.h"

#include <civetweb.h>

#include <cstring>
#include <string_view>

namespace locd::server {

namespace {

const char* ReasonPhrase(int status) {
  switch (status) {
    case 200: return "OK";
    case 400: return "Bad Request";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 500: return "Internal Server Error";
    case 503: return "Service Unavailable";
    default: return "";
  }
}

void Send(mg_connection* conn, const HttpResponse& r, bool head, const char* extra_headers = "") {
  mg_printf(conn,
            "HTTP/1.1 %d %s\r\nContent-Type: %s\r\nContent-Length: %zu\r\nCache-Control: no-store\r\n%s"
            "Connection: close\r\n\r\n",
            r.status, ReasonPhrase(r.status), r.content_type.c_str(), r.body.size(), extra_headers);
  if (!head && !r.body.empty()) mg_write(conn, r.body.data(), r.body.size());
}

}  // namespace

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

HttpServer::HttpServer(Options options) : options_(std::move(options)) {}

HttpServer::~HttpServer() { Stop(); }

void HttpServer::Handle(const std::string& path, HttpHandler handler) { routes_[path] = std::move(handler); }

Status HttpServer::Start() {
  LOCD_RETURN_IF_ERROR(CheckHostPort(options_.listen, "--http-listen"));
  const std::string threads = std::to_string(options_.threads);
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
  return Status::Ok();
}

void HttpServer::Stop() {
  if (ctx_ != nullptr) {
    mg_stop(ctx_);
    ctx_ = nullptr;
  }
}

int HttpServer::Dispatch(mg_connection* conn, void* self_ptr) {
  const HttpServer* self = static_cast<const HttpServer*>(self_ptr);
  const mg_request_info* ri = mg_get_request_info(conn);
  HttpRequest req;
  req.method = ri->request_method ? ri->request_method : "";
  req.path = ri->local_uri ? ri->local_uri : "";
  req.query = ri->query_string ? ri->query_string : "";
  const bool head = req.method == "HEAD";
  if (req.method != "GET" && !head) {
    Send(conn, {405, "text/plain; charset=utf-8", "method " + req.method + " not allowed: only GET and HEAD\n"}, false,
         "Allow: GET, HEAD\r\n");
    return 405;
  }
  auto it = self->routes_.find(req.path);
  if (it == self->routes_.end()) {
    std::string known;
    for (const auto& [p, h] : self->routes_) known += (known.empty() ? "" : ", ") + p;
    Send(conn, {404, "text/plain; charset=utf-8", "not found: " + req.path + " (served: " + known + ")\n"}, head);
    return 404;
  }
  HttpResponse resp;
  try {
    resp = it->second(req);
  } catch (const std::exception& e) {
    resp = {500, "text/plain; charset=utf-8", std::string("internal error: ") + e.what() + "\n"};
  }
  Send(conn, resp, head);
  return resp.status;
}

}  // namespace locd::server
