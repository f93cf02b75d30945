// The HTTP/JSON read API and its SSE stream (server/http_api.h) with a real HTTP client
// (cpp-httplib) against a real LocdServer on 127.0.0.1: every resource's JSON body, the error
// JSON and statuses, pose at time, the VDA 5050 names, SSE poses and zone events, the stream
// limit, the tenant watcher quota shared with gRPC Watch, and Stop() with open streams.
#include <nlohmann/json.hpp>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <limits>
#include <mutex>
#include <set>
#include <thread>

#include <google/protobuf/util/json_util.h>

#include "server/http_server.h"
#include "server/json.h"
#include "server/watch_hub.h"
#include "tests/server/test_server.h"

// After Eigen (test_server.h): httplib brings <resolv.h>, whose `_res` macro breaks Eigen.
#include <httplib.h>

namespace locd::testing {
namespace {

using nlohmann::json;

constexpr int kMaxStreams = 3;

struct Reply {
  int status = 0;
  json body;
  std::string raw;
  std::string www_authenticate;
  std::string retry_after;
};

// One SSE stream read on its own thread; events parsed as they arrive.
class SseClient {
 public:
  SseClient(int port, std::string path, std::string key) {
    thread_ = std::thread([this, port, path = std::move(path), key = std::move(key)] {
      httplib::Client cli("127.0.0.1", port);
      cli.set_read_timeout(20, 0);
      httplib::Headers h;
      if (!key.empty()) h.emplace("Authorization", "Bearer " + key);
      auto res = cli.Get(
          path, h,
          [this](const httplib::Response& r) {
            status_.store(r.status);
            return true;
          },
          [this](const char* data, size_t len) {
            std::lock_guard<std::mutex> l(mu_);
            buf_.append(data, len);
            size_t end;
            while ((end = buf_.find("\n\n")) != std::string::npos) {
              Parse(buf_.substr(0, end));
              buf_.erase(0, end + 2);
            }
            return !stop_.load();
          });
      ended_.store(true);
    });
  }
  ~SseClient() {
    stop_.store(true);
    thread_.join();
  }
  // Stops reading at the next chunk (the client closes the connection).
  void Stop() { stop_.store(true); }
  int status() const { return status_.load(); }
  bool ended() const { return ended_.load(); }
  std::vector<std::pair<std::string, json>> events() const {
    std::lock_guard<std::mutex> l(mu_);
    return events_;
  }
  int comments() const {
    std::lock_guard<std::mutex> l(mu_);
    return comments_;
  }
  std::string raw_unparsed() const {
    std::lock_guard<std::mutex> l(mu_);
    return buf_ + raw_;
  }

 private:
  void Parse(const std::string& block) {
    std::string event = "message", data;
    size_t pos = 0;
    while (pos < block.size()) {
      size_t nl = block.find('\n', pos);
      if (nl == std::string::npos) nl = block.size();
      const std::string line = block.substr(pos, nl - pos);
      pos = nl + 1;
      if (line.rfind(":", 0) == 0) {
        ++comments_;
        continue;
      }
      if (line.rfind("event: ", 0) == 0) event = line.substr(7);
      if (line.rfind("data: ", 0) == 0) data += line.substr(6);
    }
    if (!data.empty()) {
      events_.emplace_back(event, json::parse(data, nullptr, false));
    } else {
      raw_ += block;  // a non-SSE body (an error)
    }
  }

  mutable std::mutex mu_;
  std::string buf_, raw_;
  std::vector<std::pair<std::string, json>> events_;
  int comments_ = 0;
  std::atomic<int> status_{0};
  std::atomic<bool> stop_{false}, ended_{false};
  std::thread thread_;
};

class HttpApiTest : public ServerTest {
 protected:
  void Configure(server::ServerOptions* o) override {
    o->http_listen = "127.0.0.1:0";
    o->http_threads = 2;
    o->http_max_streams = kMaxStreams;
    o->http_keepalive = std::chrono::milliseconds(100);  // a closed client is noticed fast
    o->http_stream_write_timeout = std::chrono::milliseconds(1500);
    // These tests are about the server's limits, not a tenant's share (TenantShareTest).
    o->http_tenant_requests = 8;
    o->http_tenant_streams = kMaxStreams + 1;
  }

  int port() const { return server_->http_port(); }

  Reply Get(const std::string& path, const std::string& key, const httplib::Headers& extra = {}) {
    httplib::Client cli("127.0.0.1", port());
    cli.set_read_timeout(10, 0);
    httplib::Headers h = extra;
    if (!key.empty()) h.emplace("Authorization", "Bearer " + key);
    auto res = cli.Get(path, h);
    Reply r;
    if (!res) {
      ADD_FAILURE() << "GET " << path << ": " << httplib::to_string(res.error());
      return r;
    }
    r.status = res->status;
    r.raw = res->body;
    r.www_authenticate = res->get_header_value("WWW-Authenticate");
    r.retry_after = res->get_header_value("Retry-After");
    if (res->get_header_value("Content-Type").rfind("application/json", 0) == 0)
      r.body = json::parse(res->body, nullptr, false);
    return r;
  }

  static std::string V1(const std::string& rest) { return "/v1/tenants/acme/sites/hall" + rest; }

  // Moves `device` along +x by `step` per flushed batch.
  void Drive(const std::string& device, int n, double step, uint64_t* seq, double* t) {
    for (int i = 0; i < n; ++i) {
      v1::EventBatch b;
      b.set_site(Site());
      *b.add_events() = Odo(device, ++*seq, *t += 0.1, step);
      b.set_flush(true);
      v1::IngestAck ack;
      ASSERT_TRUE(Write(b, &ack).ok());
    }
  }

  void ExpectError(const Reply& r, int http, int code, const char* status, const std::string& in_message = "") {
    EXPECT_EQ(r.status, http) << r.raw;
    EXPECT_EQ(r.body.value("code", -1), code) << r.raw;
    EXPECT_EQ(r.body.value("status", ""), status) << r.raw;
    if (!in_message.empty()) {
      EXPECT_NE(r.body.value("message", "").find(in_message), std::string::npos) << r.raw;
    }
  }

  // A client that asks for `path` and never reads the answer (tiny receive buffer): once the
  // kernel's buffers are full, the server's write of the body blocks and holds its worker until
  // the client goes away or the request times out. Returns the socket.
  int OpenUnreadRequest(const std::string& path, const std::string& key) {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    if (fd < 0) return -1;
    int small = 2048;
    setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<uint16_t>(port()));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    const std::string req = "GET " + path + " HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + key + "\r\n\r\n";
    EXPECT_EQ(send(fd, req.data(), req.size(), 0), static_cast<ssize_t>(req.size()));
    return fd;
  }

  // A client that opens a stream and never reads (tiny receive buffer), and poses until the
  // server's write to it blocks: nothing more is written for 300 ms while poses keep coming.
  // Returns its socket (-1 on failure, reported).
  int OpenStalledStream() {
    const int fd = OpenUnreadRequest(V1("/events"), acme_.read);
    if (fd < 0) return -1;
    EXPECT_TRUE(WaitFor([&] { return server_->http_open_streams() == 1; }));
    // Poses until the stream's writes stall (the kernel's buffers are full): nothing more is
    // written for 300 ms while poses keep coming.
    uint64_t seq = 0;
    double t = 0;
    auto written = [&] { return server_->hub().AllStats().at(0).written; };
    bool stalled = false;
    // Bounded; generous because on a loaded machine (the whole suite beside compilers) the
    // poses come slowly and the buffers take long to fill (seen: not stalled after 15 s).
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(40);
    while (!stalled && std::chrono::steady_clock::now() < deadline) {
      const uint64_t before = written();
      const auto quiet = std::chrono::steady_clock::now() + std::chrono::milliseconds(300);
      while (std::chrono::steady_clock::now() < quiet) Drive("agv-1", 1, 0.01, &seq, &t);
      stalled = written() == before;
    }
    EXPECT_TRUE(stalled) << "the stream never stalled (" << written() << " writes)";
    if (!stalled) {
      close(fd);
      return -1;
    }
    std::printf("stalled after %llu writes\n", static_cast<unsigned long long>(written()));
    return fd;
  }

  void SetMaxWatchers(int64_t n) {
    grpc::ClientContext c;
    Auth(&c, kGlobalKey);
    v1::SetTenantQuotaRequest r;
    r.set_name("tenants/acme");
    r.mutable_quota()->set_max_watchers(n);
    v1::Tenant t;
    ASSERT_TRUE(admin_->SetTenantQuota(&c, r, &t).ok());
  }
};

TEST_F(HttpApiTest, PrincipalAndAuthentication) {
  Reply r = Get("/v1/principal", acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  EXPECT_EQ(r.body["tenant"], "acme");
  EXPECT_EQ(r.body["role"], "read");
  EXPECT_EQ(r.body["global"], false);
  EXPECT_EQ(r.body["keyName"].get<std::string>().rfind("tenants/acme/apiKeys/", 0), 0u);
  r = Get("/v1/principal", kGlobalKey);
  EXPECT_EQ(r.body["global"], true);
  EXPECT_EQ(r.body["role"], "admin");

  r = Get(V1(""), "");
  ExpectError(r, 401, 16, "UNAUTHENTICATED", "authorization");
  EXPECT_EQ(r.www_authenticate, "Bearer");
  ExpectError(Get(V1(""), "not-a-key"), 401, 16, "UNAUTHENTICATED");
  // x-tenant must match the resource, as over gRPC.
  ExpectError(Get(V1(""), acme_.read, {{"x-tenant", "beta"}}), 400, 3, "INVALID_ARGUMENT", "x-tenant");
  EXPECT_EQ(Get(V1(""), acme_.read, {{"x-tenant", "acme"}}).status, 200);
  // Keys are never taken from the URL.
  ExpectError(Get(V1("?key=" + acme_.read), ""), 400, 3, "INVALID_ARGUMENT", "not accepted in the URL");
}

TEST_F(HttpApiTest, EveryReadResourceAsProtoJson) {
  uint64_t seq = 0;
  double t = 0;
  Drive("agv-1", 4, 0.5, &seq, &t);  // x = 2
  ASSERT_TRUE(WaitFor([&] { return GetPose(Dev("agv-1")).seq() == 4u; }));

  Reply r = Get("/v1/tenants", acme_.read);  // a tenant key sees its own tenant
  ASSERT_EQ(r.status, 200) << r.raw;
  ASSERT_EQ(r.body["tenants"].size(), 1u);
  EXPECT_EQ(r.body["tenants"][0]["name"], "tenants/acme");
  EXPECT_EQ(Get("/v1/tenants/acme", acme_.read).body["name"], "tenants/acme");

  r = Get("/v1/tenants/acme/sites", acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  ASSERT_EQ(r.body["sites"].size(), 1u);
  EXPECT_EQ(r.body["sites"][0]["name"], Site());
  EXPECT_EQ(r.body["sites"][0]["deviceCount"], 3);

  r = Get(V1(""), acme_.read);
  EXPECT_EQ(r.body["name"], Site());
  EXPECT_TRUE(r.body["createTime"].is_string());  // RFC 3339

  r = Get(V1("/map"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  EXPECT_EQ(r.body["name"], Site() + "/map");
  EXPECT_EQ(r.body["tagGrids"][0]["rows"], 11);
  EXPECT_EQ(r.body["tagCount"], 121);
  EXPECT_EQ(r.body["accessPoints"].size(), 3u);
  EXPECT_EQ(r.body["zones"].size(), 2u);

  r = Get(V1("/zones"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  ASSERT_EQ(r.body["zones"].size(), 2u);
  EXPECT_EQ(r.body["zones"][0]["id"], "dock");
  EXPECT_EQ(r.body["zones"][0]["polygon"].size(), 4u);

  r = Get(V1("/devices"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  ASSERT_EQ(r.body["devices"].size(), 3u);
  EXPECT_EQ(Get(V1("/devices?kind=HANDHELD"), acme_.read).body["devices"].size(), 1u);
  r = Get(V1("/devices?pageSize=2"), acme_.read);
  ASSERT_EQ(r.body["devices"].size(), 2u);
  r = Get(V1("/devices?pageSize=2&pageToken=" + r.body["nextPageToken"].get<std::string>()), acme_.read);
  ASSERT_EQ(r.body["devices"].size(), 1u);
  EXPECT_EQ(r.body["nextPageToken"], "");

  r = Get(V1("/devices/agv-1"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  EXPECT_EQ(r.body["name"], Dev("agv-1"));
  EXPECT_EQ(r.body["kind"], "DEVICE_KIND_VEHICLE");
  EXPECT_EQ(r.body["filter"]["kind"], "test_integrator");

  r = Get(V1("/poses"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  ASSERT_EQ(r.body["poses"].size(), 3u);
  EXPECT_EQ(r.body["poses"][0]["device"], Dev("agv-1"));
  EXPECT_NEAR(r.body["poses"][0]["x"].get<double>(), 2.0, 1e-9);
  EXPECT_EQ(r.body["poses"][0]["seq"], "4");  // 64-bit integers are strings in proto JSON
  EXPECT_EQ(Get(V1("/poses?kind=DEVICE_KIND_HANDHELD"), acme_.read).body["poses"].size(), 1u);

  r = Get(V1("/devices/agv-1/pose"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  EXPECT_EQ(r.body["status"], "TRACK_STATUS_TRACKING");
  EXPECT_EQ(r.body["covariance"].size(), 9u);
  EXPECT_EQ(r.body["time"], "1970-01-01T00:00:00.400Z");

  r = Get(V1("/devices/agv-1/stats"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  EXPECT_EQ(r.body["device"], Dev("agv-1"));
  EXPECT_EQ(r.body["eventsApplied"], "4");

  r = Get(V1("/devices/agv-1/trajectory?start=1970-01-01T00:00:00.15Z&end=1970-01-01T00:00:00.35Z"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  EXPECT_EQ(r.body["device"], Dev("agv-1"));
  ASSERT_EQ(r.body["poses"].size(), 2u);  // t = 0.2, 0.3
  EXPECT_NEAR(r.body["poses"][0]["x"].get<double>(), 1.0, 1e-9);
  EXPECT_EQ(Get(V1("/devices/agv-1/trajectory?maxPoints=1"), acme_.read).body["truncated"], true);
}

TEST_F(HttpApiTest, Vda5050ViewWithTheSpecsNames) {
  uint64_t seq = 0;
  double t = 0;
  Drive("agv-1", 2, 0.75, &seq, &t);
  ASSERT_TRUE(WaitFor([&] { return GetPose(Dev("agv-1")).seq() == 2u; }));
  Reply r = Get(V1("/devices/agv-1/vda5050"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  std::set<std::string> keys;
  for (auto& [k, v] : r.body["agvPosition"].items()) keys.insert(k);
  EXPECT_EQ(keys, (std::set<std::string>{"x", "y", "theta", "mapId", "positionInitialized", "localizationScore",
                                          "deviationRange"}));
  const json& a = r.body["agvPosition"];
  EXPECT_NEAR(a["x"].get<double>(), 1.5, 1e-9);
  EXPECT_EQ(a["y"], 0.0);  // printed although zero
  EXPECT_EQ(a["mapId"], Site());
  EXPECT_EQ(a["positionInitialized"], true);
  EXPECT_GT(a["localizationScore"].get<double>(), 0.0);
  EXPECT_LE(a["localizationScore"].get<double>(), 1.0);
  EXPECT_GT(a["deviationRange"].get<double>(), 0.0);
  EXPECT_EQ(r.body["timestamp"], "1970-01-01T00:00:00.200Z");
  // At a time: the pose then.
  r = Get(V1("/devices/agv-1/vda5050?time=1970-01-01T00:00:00.15Z"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  EXPECT_NEAR(r.body["agvPosition"]["x"].get<double>(), 0.75, 1e-9);
}

TEST_F(HttpApiTest, ErrorsAsJsonWithTheGrpcCode) {
  TenantKeys beta;
  ProvisionTenant("beta", &beta);
  // Another tenant's resource: 403, whether it exists or not (no existence leak).
  ExpectError(Get("/v1/tenants/beta/sites/hall", acme_.read), 403, 7, "PERMISSION_DENIED");
  ExpectError(Get("/v1/tenants/beta/sites/nowhere", acme_.read), 403, 7, "PERMISSION_DENIED");
  ExpectError(Get("/v1/tenants/beta/sites/hall/devices/agv-1/pose", acme_.read), 403, 7, "PERMISSION_DENIED");
  ExpectError(Get("/v1/tenants/beta/sites/hall/events", acme_.read), 403, 7, "PERMISSION_DENIED");
  // The tenant's own missing resources: 404 naming them.
  ExpectError(Get(V1("/devices/nope"), acme_.read), 404, 5, "NOT_FOUND", "nope");
  ExpectError(Get("/v1/tenants/acme/sites/nowhere/poses", acme_.read), 404, 5, "NOT_FOUND", "nowhere");
  ExpectError(Get(V1("/devices/agv-1/nonsense"), acme_.read), 404, 5, "NOT_FOUND", "no such resource");
  ExpectError(Get("/v1/nothing", acme_.read), 404, 5, "NOT_FOUND");
  // Bad input: 400 naming the parameter.
  ExpectError(Get(V1("/devices/agv-1/pose?time=yesterday"), acme_.read), 400, 3, "INVALID_ARGUMENT",
              "time: 'yesterday' is not an RFC 3339 time");
  ExpectError(Get(V1("/poses?time=2026-13-01T00:00:00Z"), acme_.read), 400, 3, "INVALID_ARGUMENT", "time");
  ExpectError(Get(V1("/devices?pageSize=ten"), acme_.read), 400, 3, "INVALID_ARGUMENT", "pageSize");
  ExpectError(Get(V1("/devices?pageSize=-1"), acme_.read), 400, 3, "INVALID_ARGUMENT", "page_size");
  ExpectError(Get(V1("/devices?color=red"), acme_.read), 400, 3, "INVALID_ARGUMENT", "'color': unknown");
  ExpectError(Get(V1("/poses?status=FLYING"), acme_.read), 400, 3, "INVALID_ARGUMENT", "status");
  ExpectError(Get(V1("/poses?zone=nowhere"), acme_.read), 404, 5, "NOT_FOUND", "zone");
  ExpectError(Get(V1("/devices?a=%zz"), acme_.read), 400, 3, "INVALID_ARGUMENT", "%-escape");
  ExpectError(Get("/v1/tenants/ACME!/sites", acme_.read), 400, 3, "INVALID_ARGUMENT");
  ExpectError(Get(V1("/devices/agv-1/pose?time=1970-01-01T00:00:00Z"), acme_.read), 400, 11, "OUT_OF_RANGE");
  ExpectError(Get(V1("/events?maxRateHz=5000"), acme_.read), 400, 3, "INVALID_ARGUMENT", "max_rate_hz");
  ExpectError(Get(V1("/events?devices=ghost"), acme_.read), 404, 5, "NOT_FOUND", "ghost");
  // Only GET and HEAD.
  httplib::Client cli("127.0.0.1", port());
  auto res = cli.Post(V1("/devices").c_str(), "{}", "application/json");
  ASSERT_TRUE(res);
  EXPECT_EQ(res->status, 405);
}

TEST_F(HttpApiTest, PosesOfASiteAtATime) {
  uint64_t seq = 0;
  double t = 0;
  Drive("agv-1", 10, 0.5, &seq, &t);  // t = 0.1 .. 1.0, x = 0.5 .. 5.0
  Drive("agv-2", 3, 1.0, &seq, &t);   // t = 1.1 .. 1.3, x = 1 .. 3
  ASSERT_TRUE(WaitFor([&] { return GetPose(Dev("agv-2")).seq() == 13u; }));
  Reply r = Get(V1("/poses?time=1970-01-01T00:00:00.5Z"), acme_.read);
  ASSERT_EQ(r.status, 200) << r.raw;
  ASSERT_EQ(r.body["poses"].size(), 1u) << r.raw;  // agv-2 and hh-1 have no history then
  EXPECT_EQ(r.body["missing"], 2);
  EXPECT_EQ(r.body["poses"][0]["device"], Dev("agv-1"));
  // The same answer as gRPC GetPoseAt.
  grpc::ClientContext c;
  Auth(&c, acme_.read);
  v1::GetPoseAtRequest at;
  at.set_device(Dev("agv-1"));
  SetTime(0.5, at.mutable_time());
  v1::Pose p;
  ASSERT_TRUE(query_->GetPoseAt(&c, at, &p).ok());
  EXPECT_NEAR(r.body["poses"][0]["x"].get<double>(), p.x(), 1e-12);
  EXPECT_NEAR(p.x(), 2.5, 1e-9);
  // It is gRPC ListPoses with `time`: the same poses and count.
  grpc::ClientContext lc;
  Auth(&lc, acme_.read);
  v1::ListPosesRequest lr;
  lr.set_site(Site());
  SetTime(0.5, lr.mutable_time());
  v1::ListPosesResponse list;
  ASSERT_TRUE(query_->ListPoses(&lc, lr, &list).ok());
  ASSERT_EQ(list.poses_size(), 1);
  EXPECT_EQ(list.missing(), 2);
  EXPECT_EQ(list.poses(0).x(), p.x());
  r = Get(V1("/poses?time=1970-01-01T00:00:01.25Z"), acme_.read);
  ASSERT_EQ(r.body["poses"].size(), 2u) << r.raw;
  EXPECT_NEAR(r.body["poses"][1]["x"].get<double>(), 2.0, 1e-9);  // agv-2 at t = 1.2
  EXPECT_EQ(r.body["missing"], 1);
  r = Get(V1("/poses?time=1970-01-01T00:00:01.25Z&zone=dock"), acme_.read);
  ASSERT_EQ(r.body["poses"].size(), 1u) << r.raw;  // agv-1 at x = 5
  EXPECT_EQ(r.body["poses"][0]["zones"][0], "dock");
  // The device resource at a time too.
  r = Get(V1("/devices/agv-1/pose?time=1970-01-01T00:00:00.3Z"), acme_.read);
  EXPECT_NEAR(r.body["x"].get<double>(), 1.5, 1e-9);
}

TEST_F(HttpApiTest, SsePosesAndZoneEvents) {
  SseClient sse(port(), V1("/events?devices=agv-1"), acme_.read);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 1; }));
  EXPECT_TRUE(WaitFor([&] { return sse.status() == 200; }));
  // send_initial: the current pose of agv-1 first.
  ASSERT_TRUE(WaitFor([&] { return !sse.events().empty(); })) << sse.raw_unparsed();
  EXPECT_EQ(sse.events()[0].first, "pose");
  EXPECT_EQ(sse.events()[0].second["device"], Dev("agv-1"));
  uint64_t seq = 0;
  double t = 0;
  Drive("agv-1", 16, 0.5, &seq, &t);  // through dock = [4, 6] x [-1, 1] to x = 8
  Drive("agv-2", 2, 0.5, &seq, &t);   // filtered out
  auto last_x = [&] {
    double x = -1;
    for (auto& [e, d] : sse.events())
      if (e == "pose") x = d["x"].get<double>();
    return x;
  };
  ASSERT_TRUE(WaitFor([&] { return last_x() == 8.0; })) << sse.raw_unparsed();
  std::vector<std::string> transitions;
  for (auto& [e, d] : sse.events()) {
    if (e == "pose") {
      EXPECT_EQ(d["device"], Dev("agv-1"));
      EXPECT_EQ(d["vda5050"]["positionInitialized"], true);
    }
    if (e == "zone") {
      EXPECT_EQ(d["zone"], "dock");
      transitions.push_back(d["transition"].get<std::string>());
    }
  }
  EXPECT_EQ(transitions, (std::vector<std::string>{"TRANSITION_ENTER", "TRANSITION_EXIT"}));
  // Keep-alive comments while idle (100 ms in this test).
  EXPECT_TRUE(WaitFor([&] { return sse.comments() >= 3; }));
  // The client goes away: the server notices at its next write, the watcher is released.
  sse.Stop();
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 0; }, std::chrono::seconds(5)));
}

TEST_F(HttpApiTest, SseZoneEventsOnlyAndNoInitial) {
  SseClient sse(port(), V1("/events?zones=dock&zoneEventsOnly=true&sendInitial=false"), acme_.read);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 1; }));
  uint64_t seq = 0;
  double t = 0;
  Drive("agv-2", 10, 0.5, &seq, &t);  // enters dock at x = 4
  ASSERT_TRUE(WaitFor([&] { return !sse.events().empty(); })) << sse.raw_unparsed();
  for (auto& [e, d] : sse.events()) {
    EXPECT_EQ(e, "zone");
    EXPECT_EQ(d["device"], Dev("agv-2"));
  }
  EXPECT_EQ(sse.events()[0].second["transition"], "TRANSITION_ENTER");
}

TEST_F(HttpApiTest, StreamLimitRefusesWith429AndNeverStarvesRequests) {
  std::vector<std::unique_ptr<SseClient>> streams;
  for (int i = 0; i < kMaxStreams; ++i)
    streams.push_back(std::make_unique<SseClient>(port(), V1("/events"), acme_.read));
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == static_cast<size_t>(kMaxStreams); }));
  Reply r = Get(V1("/events"), acme_.read);
  ExpectError(r, 429, 8, "RESOURCE_EXHAUSTED", "--http-max-streams");
  EXPECT_NE(r.body.value("message", "").find(std::to_string(kMaxStreams)), std::string::npos);
  // /metrics and the JSON API still answer, several at once.
  std::vector<std::thread> clients;
  std::atomic<int> ok{0};
  for (int i = 0; i < 4; ++i)
    clients.emplace_back([&, i] {
      httplib::Client cli("127.0.0.1", port());
      cli.set_read_timeout(5, 0);
      auto res = i % 2 ? cli.Get("/metrics") : cli.Get(V1("/poses"), {{"Authorization", "Bearer " + acme_.read}});
      if (res && res->status == 200) ok.fetch_add(1);
    });
  for (auto& c : clients) c.join();
  EXPECT_EQ(ok.load(), 4);
  // A stream ends: its slot is free again.
  streams[0]->Stop();
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == kMaxStreams - 1u; }, std::chrono::seconds(5)));
  ASSERT_TRUE(WaitFor([&] { return server_->http_open_streams() == kMaxStreams - 1; }, std::chrono::seconds(5)));
  SseClient again(port(), V1("/events"), acme_.read);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == static_cast<size_t>(kMaxStreams); }));
  EXPECT_TRUE(WaitFor([&] { return again.status() == 200; }));
}

TEST_F(HttpApiTest, TenantWatcherQuotaCountsSseStreams) {
  SetMaxWatchers(1);
  SseClient sse(port(), V1("/events"), acme_.read);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 1; }));
  // The slot is taken by the SSE stream: a gRPC Watch and a second SSE stream are refused.
  ExpectError(Get(V1("/events"), acme_.read), 429, 8, "RESOURCE_EXHAUSTED", "max_watchers");
  {
    grpc::ClientContext c;
    Auth(&c, acme_.read);
    v1::WatchRequest req;
    req.set_site(Site());
    auto reader = watch_->Watch(&c, req);
    v1::WatchResponse resp;
    while (reader->Read(&resp)) {
    }
    EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  }
  // Another tenant is not affected.
  TenantKeys beta;
  ProvisionTenant("beta", &beta);
  SseClient other(port(), "/v1/tenants/beta/sites/hall/events", beta.read);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 2; }));
  // The SSE stream ends: the slot is back.
  sse.Stop();
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 1; }, std::chrono::seconds(5)));
  SseClient next(port(), V1("/events"), acme_.read);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 2; }));
  EXPECT_TRUE(WaitFor([&] { return next.status() == 200; }));
}

TEST_F(HttpApiTest, ShutdownWithOpenStreamsIsBounded) {
  SseClient a(port(), V1("/events"), acme_.read);
  SseClient b(port(), V1("/events?zoneEventsOnly=true"), acme_.read);
  ASSERT_TRUE(WaitFor([&] { return server_->http_open_streams() == 2; }));
  const auto t0 = std::chrono::steady_clock::now();
  server_->Shutdown();
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_LT(took, std::chrono::seconds(1)) << std::chrono::duration<double>(took).count() << " s";
  std::printf("Shutdown with 2 open SSE streams: %.3f s\n", std::chrono::duration<double>(took).count());
  ASSERT_TRUE(WaitFor([&] { return a.ended() && b.ended(); }, std::chrono::seconds(5)));
  // The server said why.
  bool told = false;
  for (auto& [e, d] : a.events()) told = told || (e == "error" && d["status"] == "UNAVAILABLE");
  EXPECT_TRUE(told);
}

// A stalled client (OpenStalledStream): Shutdown must still end its stream promptly.
TEST_F(HttpApiTest, ShutdownWithAStalledClientIsBounded) {
  const int fd = OpenStalledStream();
  ASSERT_GE(fd, 0);
  const auto t0 = std::chrono::steady_clock::now();
  server_->Shutdown();
  const auto took = std::chrono::steady_clock::now() - t0;
  std::printf("Shutdown with a stalled SSE client: %.3f s\n", std::chrono::duration<double>(took).count());
  EXPECT_LT(took, std::chrono::seconds(1)) << std::chrono::duration<double>(took).count() << " s";
  close(fd);
}

// The same stalled client without a shutdown: its blocked write is given up after the stream
// write timeout (1.5 s here, 10 s by default), and the stream slot and watcher come back.
TEST_F(HttpApiTest, StalledClientIsDroppedAfterTheWriteTimeout) {
  const int fd = OpenStalledStream();
  ASSERT_GE(fd, 0);
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_TRUE(WaitFor([&] { return server_->http_open_streams() == 0; }, std::chrono::seconds(5)));
  EXPECT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 0; }, std::chrono::seconds(2)));
  std::printf("stalled stream dropped %.3f s after the stall was seen\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  close(fd);
}

// server/json.h writes what MessageToJsonString (always_print_primitive_fields) writes, for
// every response type of the API, taken from the running server.
TEST_F(HttpApiTest, FastJsonMatchesTheProtobufLibrary) {
  uint64_t seq = 0;
  double t = 0;
  Drive("agv-1", 12, 0.5, &seq, &t);  // into and out of dock: zone events
  ASSERT_TRUE(WaitFor([&] { return GetPose(Dev("agv-1")).seq() == 12u; }));
  std::vector<std::unique_ptr<google::protobuf::Message>> msgs;
  auto call = [&](auto method, auto req, auto resp) {
    grpc::ClientContext c;
    Auth(&c, kGlobalKey);
    grpc::Status st = method(&c, req, resp.get());
    ASSERT_TRUE(st.ok()) << st.error_message();
    msgs.push_back(std::move(resp));
  };
  v1::GetPoseRequest gp;
  gp.set_device(Dev("agv-1"));
  call([&](auto* c, auto& r, auto* o) { return query_->GetPose(c, r, o); }, gp, std::make_unique<v1::Pose>());
  gp.set_device(Dev("hh-1"));
  call([&](auto* c, auto& r, auto* o) { return query_->GetPose(c, r, o); }, gp, std::make_unique<v1::Pose>());
  v1::ListPosesRequest lp;
  lp.set_site(Site());
  call([&](auto* c, auto& r, auto* o) { return query_->ListPoses(c, r, o); }, lp,
       std::make_unique<v1::ListPosesResponse>());
  v1::GetTrajectoryRequest tr;
  tr.set_device(Dev("agv-1"));
  call([&](auto* c, auto& r, auto* o) { return query_->GetTrajectory(c, r, o); }, tr,
       std::make_unique<v1::Trajectory>());
  v1::GetDeviceStatsRequest ds;
  ds.set_device(Dev("agv-1"));
  call([&](auto* c, auto& r, auto* o) { return query_->GetDeviceStats(c, r, o); }, ds,
       std::make_unique<v1::DeviceStats>());
  v1::GetDeviceRequest gd;
  gd.set_name(Dev("agv-1"));
  call([&](auto* c, auto& r, auto* o) { return admin_->GetDevice(c, r, o); }, gd, std::make_unique<v1::Device>());
  v1::GetSiteMapRequest gm;
  gm.set_name(Site() + "/map");
  call([&](auto* c, auto& r, auto* o) { return admin_->GetSiteMap(c, r, o); }, gm, std::make_unique<v1::SiteMap>());
  v1::ListSitesRequest ls;
  ls.set_parent("tenants/acme");
  call([&](auto* c, auto& r, auto* o) { return admin_->ListSites(c, r, o); }, ls,
       std::make_unique<v1::ListSitesResponse>());
  v1::ListTenantsRequest lt;
  call([&](auto* c, auto& r, auto* o) { return admin_->ListTenants(c, r, o); }, lt,
       std::make_unique<v1::ListTenantsResponse>());
  // A zone event, and the corner cases of the mapping.
  auto z = std::make_unique<v1::ZoneEvent>();
  z->set_device(Dev("agv-1"));
  z->set_zone("dock <&> \"quoted\"\n");
  z->set_transition(v1::ZoneEvent::TRANSITION_EXIT);
  z->set_x(std::numeric_limits<double>::quiet_NaN());
  z->set_y(-std::numeric_limits<double>::infinity());
  SetTime(1.5e9 + 0.125, z->mutable_time());
  msgs.push_back(std::move(z));
  auto p = std::make_unique<v1::Pose>();
  p->set_x(1e-300);
  p->set_y(123456789.123456789);
  p->set_seq(std::numeric_limits<uint64_t>::max());
  p->add_covariance(0.1);
  p->add_covariance(-0.0);
  msgs.push_back(std::move(p));
  google::protobuf::util::JsonPrintOptions o;
  o.always_print_primitive_fields = true;
  for (const auto& m : msgs) {
    std::string lib;
    ASSERT_TRUE(google::protobuf::util::MessageToJsonString(*m, &lib, o).ok());
    const std::string ours = server::ProtoJson(*m);
    ASSERT_FALSE(json::parse(ours, nullptr, false).is_discarded()) << ours;
    EXPECT_EQ(json::parse(ours, nullptr, false), json::parse(lib, nullptr, false))
        << m->GetTypeName() << "\nours: " << ours << "\nlib:  " << lib;
  }
}

TEST(HttpQueryTest, DecodesAndRefusesDuplicates) {
  auto q = server::ParseQuery("a=1&b=x%20y+z&c=&d");
  ASSERT_TRUE(q.ok());
  EXPECT_EQ((*q)["a"], "1");
  EXPECT_EQ((*q)["b"], "x y z");
  EXPECT_EQ((*q)["c"], "");
  EXPECT_EQ((*q)["d"], "");
  EXPECT_EQ(server::ParseQuery("a=1&a=2").status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(server::ParseQuery("a=%4").status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(server::ParseQuery("=1").status().code(), StatusCode::kInvalidArgument);
}

// One tenant's share of the HTTP workers (--http-tenant-requests / --http-tenant-streams): a
// tenant whose requests hold workers (slow reads, a client that stops reading its response)
// cannot take the workers another tenant's requests and the scrape need.
class TenantShareTest : public HttpApiTest {
 protected:
  void Configure(server::ServerOptions* o) override {
    HttpApiTest::Configure(o);
    o->http_threads = 2;
    o->http_tenant_requests = 1;
    o->http_tenant_streams = 1;
  }

  // Site "big" of acme with `tags` explicit tags: its /map is a large JSON body (~60 B per tag).
  void CreateBigSite(int tags) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::CreateSiteRequest cs;
    cs.set_parent("tenants/acme");
    cs.set_site_id("big");
    v1::SiteMap* m = cs.mutable_map();
    m->set_name("tenants/acme/sites/big/map");
    for (int i = 0; i < tags; ++i) {
      v1::Tag* t = m->add_tags();
      t->set_id("tag-" + std::to_string(i));
      t->set_x(0.25 * (i % 400));
      t->set_y(0.25 * (i / 400));
    }
    v1::Site site;
    grpc::Status st = admin_->CreateSite(&c, cs, &site);
    ASSERT_TRUE(st.ok()) << st.error_message();
  }
};

TEST_F(TenantShareTest, ATenantsUnreadResponsesCannotTakeTheOtherTenantsWorkers) {
  CreateBigSite(250'000);  // ~15 MB of JSON: more than the socket buffers of a client that does not read
  TenantKeys beta;
  ProvisionTenant("beta", &beta);
  // acme's clients ask for the big map and stop reading, on more connections than the server
  // has workers (--http-threads + --http-max-streams): without a share per tenant every worker
  // would block writing an answer nobody reads, and beta would wait for the request timeout.
  std::vector<int> stalled;
  for (int i = 0; i < 2 + kMaxStreams + 1; ++i)
    stalled.push_back(OpenUnreadRequest("/v1/tenants/acme/sites/big/map", acme_.read));
  // acme's next request is refused at once, naming the limit.
  Reply refused;
  ASSERT_TRUE(WaitFor([&] {
    refused = Get(V1("/devices"), acme_.read);
    return refused.status == 429;
  })) << "acme's request was never refused: " << refused.status << " " << refused.raw;
  ExpectError(refused, 429, 8, "RESOURCE_EXHAUSTED", "--http-tenant-requests");
  EXPECT_NE(refused.body.value("message", "").find("tenant 'acme'"), std::string::npos) << refused.raw;
  EXPECT_EQ(refused.retry_after, "1");
  // The unread answer keeps its worker and acme's slot for as long as it is not written.
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  ExpectError(Get(V1("/devices"), acme_.read), 429, 8, "RESOURCE_EXHAUSTED", "--http-tenant-requests");
  // Meanwhile beta, the global admin and the scrape are served — each of them, several times.
  for (int i = 0; i < 5; ++i) {
    Reply b = Get("/v1/tenants/beta/sites/hall/devices", beta.read);
    EXPECT_EQ(b.status, 200) << b.raw;
    EXPECT_EQ(Get("/v1/tenants", kGlobalKey).status, 200);
    httplib::Client cli("127.0.0.1", port());
    cli.set_read_timeout(5, 0);
    auto m = cli.Get("/metrics");
    ASSERT_TRUE(m);
    EXPECT_EQ(m->status, 200);
  }
  // A request without valid credentials takes no slot and is answered as before.
  EXPECT_EQ(Get(V1("/devices"), "").status, 401);
  // The clients go away: the worker and acme's slot are free again.
  for (int fd : stalled) close(fd);
  Reply again;
  EXPECT_TRUE(WaitFor([&] {
    again = Get(V1("/devices"), acme_.read);
    return again.status == 200;
  }, std::chrono::seconds(15))) << again.status << " " << again.raw;
  // /metrics counts the answers by tenant, route template and status; an unknown path is
  // "other", whatever it was.
  EXPECT_EQ(Get("/v1/no/such/thing-" + std::string(40, 'x'), beta.read).status, 404);
  httplib::Client cli("127.0.0.1", port());
  auto m = cli.Get("/metrics");
  ASSERT_TRUE(m);
  auto counter = [&](const std::string& labels) {
    const std::string key = "locd_http_requests_total{" + labels + "} ";
    const size_t at = m->body.find(key);
    return at == std::string::npos ? -1.0 : std::stod(m->body.substr(at + key.size()));
  };
  EXPECT_GE(counter("tenant=\"acme\",route=\"/v1/tenants/{tenant}/sites/{site}/devices\",code=\"429\""), 2);
  EXPECT_GE(counter("tenant=\"acme\",route=\"/v1/tenants/{tenant}/sites/{site}/devices\",code=\"200\""), 1);
  EXPECT_GE(counter("tenant=\"beta\",route=\"/v1/tenants/{tenant}/sites/{site}/devices\",code=\"200\""), 5);
  EXPECT_GE(counter("tenant=\"\",route=\"/v1/tenants\",code=\"200\""), 5);
  EXPECT_GE(counter("tenant=\"\",route=\"other\",code=\"404\""), 1);
  EXPECT_EQ(m->body.find("thing-"), std::string::npos);
}

TEST_F(TenantShareTest, ATenantsStreamsAreCappedAndTheOthersStillOpenTheirs) {
  TenantKeys beta;
  ProvisionTenant("beta", &beta);
  SseClient a(port(), V1("/events"), acme_.read);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 1; }));
  Reply r = Get(V1("/events"), acme_.read);
  ExpectError(r, 429, 8, "RESOURCE_EXHAUSTED", "--http-tenant-streams");
  EXPECT_EQ(r.retry_after, "1");
  // A stream does not use up the tenant's share of requests.
  EXPECT_EQ(Get(V1("/devices"), acme_.read).status, 200);
  SseClient b(port(), "/v1/tenants/beta/sites/hall/events", beta.read);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 2; }));
  EXPECT_TRUE(WaitFor([&] { return b.status() == 200; }));
  // acme's stream ends: its slot is back.
  a.Stop();
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 1; }, std::chrono::seconds(5)));
  SseClient next(port(), V1("/events"), acme_.read);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 2; }));
  EXPECT_TRUE(WaitFor([&] { return next.status() == 200; }));
}

}  // namespace
}  // namespace locd::testing
