// Zone webhooks end to end: a real LocdServer, real gRPC admin calls, zone events produced by
// real ingest, and a real HTTP receiver (cpp-httplib server) on 127.0.0.1 that fails, redirects,
// hangs and recovers. Plus units of the allow list, URL parser and signature.
// Eigen (through test_server.h) before httplib.h: <resolv.h>, which httplib includes, defines
// a macro `_res` that Eigen uses as a parameter name.
#include "tests/server/test_server.h"

#include <httplib.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>

#include <atomic>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <nlohmann/json.hpp>

#include "server/quota.h"
#include "server/webhooks.h"

namespace locd::testing {
namespace {

using server::IpAddress;
using server::WebhookAllowList;
using server::WebhookUrl;

// ---- units ------------------------------------------------------------------------------------

TEST(WebhookAllowListTest, ParsesHostsAddressesAndCidrs) {
  auto l = WebhookAllowList::Parse(" hooks.example.com, *.wms.test ,10.0.0.0/8, 192.168.1.5, fd00::/8, ::1 ");
  ASSERT_TRUE(l.ok()) << l.status().ToString();
  IpAddress a;
  ASSERT_TRUE(IpAddress::Parse("10.200.3.4", &a));
  EXPECT_TRUE(l->ListsAddress(a));
  ASSERT_TRUE(IpAddress::Parse("11.0.0.1", &a));
  EXPECT_FALSE(l->ListsAddress(a));
  ASSERT_TRUE(IpAddress::Parse("192.168.1.5", &a));
  EXPECT_TRUE(l->ListsAddress(a));
  ASSERT_TRUE(IpAddress::Parse("192.168.1.6", &a));
  EXPECT_FALSE(l->ListsAddress(a));
  ASSERT_TRUE(IpAddress::Parse("[fd12::1]", &a));
  EXPECT_TRUE(l->ListsAddress(a));
  ASSERT_TRUE(IpAddress::Parse("::ffff:10.1.1.1", &a));  // IPv4-mapped: checked as IPv4
  EXPECT_FALSE(a.v6);
  EXPECT_TRUE(l->ListsAddress(a));
  EXPECT_TRUE(l->ListsName("HOOKS.example.com"));
  EXPECT_TRUE(l->ListsName("a.wms.test"));
  EXPECT_FALSE(l->ListsName("wms.test"));
  EXPECT_FALSE(l->ListsName("evil.com"));
  // A name-listed host may not reach loopback/link-local unless an address entry allows it.
  ASSERT_TRUE(IpAddress::Parse("169.254.169.254", &a));
  EXPECT_FALSE(l->AllowsConnection("hooks.example.com", a));
  ASSERT_TRUE(IpAddress::Parse("127.0.0.1", &a));
  EXPECT_FALSE(l->AllowsConnection("hooks.example.com", a));
  ASSERT_TRUE(IpAddress::Parse("::1", &a));
  EXPECT_TRUE(l->AllowsConnection("hooks.example.com", a));  // ::1 is listed
  ASSERT_TRUE(IpAddress::Parse("203.0.113.7", &a));
  EXPECT_TRUE(l->AllowsConnection("hooks.example.com", a));
  EXPECT_FALSE(l->AllowsConnection("other.example.com", a));

  EXPECT_TRUE(WebhookAllowList::Parse("").ok());
  EXPECT_TRUE(WebhookAllowList::Parse("")->empty());
  for (const char* bad : {"10.0.0.0/33", "fd00::/129", "10.0.0.0/", "bad host", "http://x", "1.2.3.4/x"}) {
    auto b = WebhookAllowList::Parse(bad);
    ASSERT_FALSE(b.ok()) << bad;
    EXPECT_NE(b.status().message().find("--webhook-allow"), std::string::npos) << b.status().message();
  }
}

TEST(WebhookUrlTest, ParsesAndRefuses) {
  auto u = WebhookUrl::Parse("https://Hooks.Example.com:8443/a/b?c=d", "url");
  ASSERT_TRUE(u.ok());
  EXPECT_TRUE(u->https);
  EXPECT_EQ(u->host, "hooks.example.com");
  EXPECT_EQ(u->port, 8443);
  EXPECT_EQ(u->target, "/a/b?c=d");
  u = WebhookUrl::Parse("http://[::1]/x", "url");
  ASSERT_TRUE(u.ok());
  EXPECT_EQ(u->host, "::1");
  EXPECT_EQ(u->port, 80);
  EXPECT_EQ(u->HostPort(), "[::1]:80");
  u = WebhookUrl::Parse("http://10.0.0.1", "url");
  ASSERT_TRUE(u.ok());
  EXPECT_EQ(u->target, "/");
  for (const char* bad : {"", "ftp://x/", "http://user:pw@x/", "http://x:0/", "http://x:99999/", "http:///p",
                          "http://x/#frag", "http://x y/", "http://[::1/"}) {
    auto b = WebhookUrl::Parse(bad, "webhook.url");
    EXPECT_FALSE(b.ok()) << bad;
    if (!b.ok()) {
      EXPECT_NE(b.status().message().find("webhook.url"), std::string::npos);
    }
  }
}

std::string Hmac(const std::string& key, const std::string& body) {
  unsigned char mac[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  HMAC(EVP_sha256(), key.data(), static_cast<int>(key.size()), reinterpret_cast<const unsigned char*>(body.data()),
       body.size(), mac, &len);
  std::string hex;
  char b[3];
  for (unsigned i = 0; i < len; ++i) {
    std::snprintf(b, sizeof b, "%02x", mac[i]);
    hex += b;
  }
  return "sha256=" + hex;
}

TEST(WebhookSignatureTest, MatchesAnIndependentHmac) {
  // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?".
  EXPECT_EQ(server::WebhookSignature("Jefe", "what do ya want for nothing?"),
            "sha256=5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
  EXPECT_EQ(server::WebhookSignature("k", "{}"), Hmac("k", "{}"));
}

// ---- the receiver -----------------------------------------------------------------------------

// An HTTP server on 127.0.0.1 (HTTPS with a certificate and key file) with a switchable
// behaviour; records every request.
class Receiver {
 public:
  enum Mode { kOk, kFail, kRedirect, kHang };
  struct Request {
    std::string path, body, signature, event_id, timestamp;
    int status = 0;
  };

  Receiver(const std::string& cert_file = "", const std::string& key_file = "")
      : https_(!cert_file.empty()),
        srv_(https_ ? std::make_unique<httplib::SSLServer>(cert_file.c_str(), key_file.c_str())
                    : std::make_unique<httplib::Server>()) {
    auto handler = [this](const httplib::Request& req, httplib::Response& res) {
      Mode m = mode_.load();
      if (m == kHang) {
        std::unique_lock<std::mutex> l(hang_mu_);
        hang_cv_.wait_for(l, std::chrono::seconds(3), [&] { return released_; });
      }
      Request r{req.path, req.body, req.get_header_value("X-Locd-Signature"),
                req.get_header_value("X-Locd-Event-Id"), req.get_header_value("X-Locd-Timestamp")};
      if (req.path == "/elsewhere" || m == kOk) {
        r.status = 200;
      } else if (m == kFail) {
        r.status = 500;
      } else if (m == kRedirect) {
        r.status = 302;
        res.set_header("Location", "http://127.0.0.1:" + std::to_string(port_) + "/elsewhere");
      } else {
        r.status = 200;
      }
      res.status = r.status;
      res.set_content("{}", "application/json");
      std::lock_guard<std::mutex> l(mu_);
      requests_.push_back(std::move(r));
    };
    srv_->Post("/hook", handler);
    srv_->Post("/elsewhere", handler);
    port_ = srv_->bind_to_any_port("127.0.0.1");
    thread_ = std::thread([this] { srv_->listen_after_bind(); });
    // Connections queue in the listen backlog until the thread accepts them.
  }
  ~Receiver() {
    {
      std::lock_guard<std::mutex> l(hang_mu_);
      released_ = true;
    }
    hang_cv_.notify_all();
    srv_->stop();
    thread_.join();
  }

  int port() const { return port_; }
  std::string url(const std::string& path = "/hook") const {
    return (https_ ? "https://127.0.0.1:" : "http://127.0.0.1:") + std::to_string(port_) + path;
  }
  void set_mode(Mode m) { mode_.store(m); }
  std::vector<Request> requests() const {
    std::lock_guard<std::mutex> l(mu_);
    return requests_;
  }
  // Bodies answered with 2xx on /hook, in arrival order.
  std::vector<std::string> delivered() const {
    std::vector<std::string> out;
    for (const auto& r : requests())
      if (r.status == 200 && r.path == "/hook") out.push_back(r.body);
    return out;
  }
  size_t count() const {
    std::lock_guard<std::mutex> l(mu_);
    return requests_.size();
  }

 private:
  bool https_;
  std::unique_ptr<httplib::Server> srv_;
  std::thread thread_;
  int port_ = 0;
  std::atomic<Mode> mode_{kOk};
  mutable std::mutex mu_;
  std::vector<Request> requests_;
  std::mutex hang_mu_;
  std::condition_variable hang_cv_;
  bool released_ = false;
};

// ---- end to end -------------------------------------------------------------------------------

class WebhookTest : public ServerTest {
 protected:
  void Configure(server::ServerOptions* o) override {
    o->webhook_allow = allow_;
    o->webhook_queue = 50;
    o->webhook_retry_min = std::chrono::milliseconds(10);
    o->webhook_retry_max = std::chrono::milliseconds(80);
    o->webhook_connect_timeout = std::chrono::milliseconds(1000);
    o->webhook_timeout = std::chrono::milliseconds(1500);
    o->http_listen = "127.0.0.1:0";
    if (durable_) {
      dir_ = std::filesystem::temp_directory_path() /
             ("locd-webhook-test-" + std::to_string(::getpid()) + "-" +
              ::testing::UnitTest::GetInstance()->current_test_info()->name());
      std::filesystem::remove_all(dir_);
      o->data_dir = dir_.string();
    }
    opts_ = *o;
  }
  void TearDown() override {
    ServerTest::TearDown();
    if (!dir_.empty()) std::filesystem::remove_all(dir_);
  }

  // Restarts the server on the same data dir (options changed by `tweak`).
  void Restart(const std::function<void(server::ServerOptions*)>& tweak = nullptr) {
    server_->Shutdown();
    server_.reset();
    server::ServerOptions o = opts_;
    if (tweak) tweak(&o);
    server_ = std::make_unique<server::LocdServer>(o);
    const Status st = server_->Start();
    ASSERT_TRUE(st.ok()) << st.ToString();
    channel_ = grpc::CreateChannel(server_->loopback_address(), grpc::InsecureChannelCredentials());
    admin_ = v1::Admin::NewStub(channel_);
    ingest_ = v1::Ingest::NewStub(channel_);
  }

  grpc::Status Create(const std::string& id, const std::string& url, v1::Webhook* out, const std::string& key = "",
                      const std::string& site = "", const std::string& secret = "") {
    grpc::ClientContext c;
    Auth(&c, key.empty() ? acme_.admin : key);
    v1::CreateWebhookRequest r;
    r.set_parent(site.empty() ? Site() : site);
    r.set_webhook_id(id);
    r.mutable_webhook()->set_url(url);
    r.mutable_webhook()->set_secret(secret);
    return admin_->CreateWebhook(&c, r, out);
  }

  v1::Webhook Get(const std::string& name) {
    grpc::ClientContext c;
    Auth(&c, acme_.read);
    v1::GetWebhookRequest r;
    r.set_name(name);
    v1::Webhook w;
    grpc::Status st = admin_->GetWebhook(&c, r, &w);
    EXPECT_TRUE(st.ok()) << st.error_message();
    return w;
  }

  // `n` (even) odometry steps of agv-1 alternating +5 m / -5 m along x: each one is a zone
  // transition of "dock" ([4,6] x [-1,1]): enter, exit, enter, ...
  void Transitions(int n) {
    v1::EventBatch b;
    for (int i = 0; i < n; ++i) {
      const uint64_t seq = ++seq_;
      *b.add_events() = Odo("agv-1", seq, 1000.0 + 0.01 * static_cast<double>(seq), (seq % 2) ? 5.0 : -5.0);
    }
    b.set_site(Site());
    b.set_flush(true);
    v1::IngestAck ack;
    grpc::Status st = Write(b, &ack);
    ASSERT_TRUE(st.ok()) << st.error_message();
  }

  std::string Metrics() {
    httplib::Client cli("127.0.0.1", server_->http_port());
    auto res = cli.Get("/metrics");
    return res ? res->body : "";
  }

  std::string allow_ = "127.0.0.1/32";
  bool durable_ = false;
  std::filesystem::path dir_;
  server::ServerOptions opts_;
  uint64_t seq_ = 0;
};

TEST_F(WebhookTest, FailingReceiverRecoversAndGetsEveryEventInOrderSigned) {
  Receiver rx;
  rx.set_mode(Receiver::kFail);
  v1::Webhook w;
  grpc::Status st = Create("wms", rx.url(), &w, "", "", "a-secret-of-the-receiver");
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(w.name(), Site() + "/webhooks/wms");
  EXPECT_EQ(w.secret(), "a-secret-of-the-receiver");  // Create shows it
  EXPECT_EQ(w.secret_hint(), "iver");

  Transitions(20);
  // It fails a few times (retried with backoff), then the receiver recovers.
  ASSERT_TRUE(WaitFor([&] { return rx.count() >= 4; }));
  rx.set_mode(Receiver::kOk);
  ASSERT_TRUE(WaitFor([&] { return rx.delivered().size() >= 20; }));

  const auto bodies = rx.delivered();
  ASSERT_EQ(bodies.size(), 20u);  // at least once, and here exactly once (every 2xx pops)
  std::set<std::string> ids;
  for (size_t i = 0; i < bodies.size(); ++i) {
    auto j = nlohmann::json::parse(bodies[i]);
    EXPECT_EQ(j["sequence"].get<uint64_t>(), i + 1) << "order per target";
    EXPECT_EQ(j["type"], i % 2 == 0 ? "zone.enter" : "zone.exit");
    EXPECT_EQ(j["enter"].get<bool>(), i % 2 == 0);
    EXPECT_EQ(j["zone"], "dock");
    EXPECT_EQ(j["tenant"], "acme");
    EXPECT_EQ(j["site"], Site());
    EXPECT_EQ(j["device"], Dev("agv-1"));
    EXPECT_EQ(j["device_id"], "agv-1");
    EXPECT_EQ(j["webhook"], Site() + "/webhooks/wms");
    EXPECT_NEAR(static_cast<double>(j["time_ns"].get<int64_t>()), (1000.0 + 0.01 * static_cast<double>(i + 1)) * 1e9,
                1e3)
        << "device time of the event";
    EXPECT_NEAR(j["x"].get<double>(), i % 2 == 0 ? 5.0 : 0.0, 1e-9);
    ids.insert(j["event_id"].get<std::string>());
  }
  EXPECT_EQ(ids.size(), 20u) << "event ids are unique per event";
  // Every request (failed ones too) is signed with the secret, and carries the event id.
  for (const auto& r : rx.requests()) {
    EXPECT_EQ(r.signature, Hmac("a-secret-of-the-receiver", r.body));
    EXPECT_EQ(r.event_id, nlohmann::json::parse(r.body)["event_id"].get<std::string>());
    EXPECT_FALSE(r.timestamp.empty());
  }

  ASSERT_TRUE(WaitFor([&] { return Get(w.name()).status().delivered() == 20; }));
  const v1::Webhook got = Get(w.name());
  EXPECT_EQ(got.secret(), "") << "never returned after Create";
  EXPECT_EQ(got.secret_hint(), "iver");
  EXPECT_EQ(got.url(), rx.url());
  EXPECT_EQ(got.status().dropped(), 0u);
  EXPECT_EQ(got.status().queued(), 0u);
  EXPECT_GE(got.status().failed_attempts(), 4u);
  EXPECT_EQ(got.status().failed_attempts(), rx.count() - 20);
  EXPECT_NE(got.status().last_error().find("HTTP 500"), std::string::npos) << got.status().last_error();
  EXPECT_TRUE(got.status().has_last_success_time());
  EXPECT_EQ(got.status().consecutive_failures(), 0u);

  const std::string m = Metrics();
  EXPECT_NE(m.find("locd_webhook_deliveries_total{tenant=\"acme\"} 20"), std::string::npos) << m;
  EXPECT_NE(m.find("locd_webhook_dropped_total{tenant=\"acme\"} 0"), std::string::npos);
  EXPECT_NE(m.find("locd_webhook_failures_total{tenant=\"acme\"} " + std::to_string(rx.count() - 20)),
            std::string::npos);
  EXPECT_NE(m.find("locd_webhook_queued_events{tenant=\"acme\"} 0"), std::string::npos);
}

TEST_F(WebhookTest, OverflowDropsTheOldestAndCountsThem) {
  Receiver rx;
  rx.set_mode(Receiver::kFail);
  v1::Webhook w;
  ASSERT_TRUE(Create("wms", rx.url(), &w).ok());
  ASSERT_EQ(w.secret().size(), 64u) << "a generated secret, shown once";
  Transitions(80);  // the queue holds 50
  ASSERT_TRUE(WaitFor([&] {
    auto s = Get(w.name()).status();
    return s.queued() == 50 && s.dropped() == 30;
  }));
  EXPECT_NE(Metrics().find("locd_webhook_queued_events{tenant=\"acme\"} 50"), std::string::npos);
  rx.set_mode(Receiver::kOk);
  ASSERT_TRUE(WaitFor([&] { return Get(w.name()).status().delivered() == 50; }));
  const auto bodies = rx.delivered();
  ASSERT_EQ(bodies.size(), 50u);
  for (size_t i = 0; i < bodies.size(); ++i) {
    auto j = nlohmann::json::parse(bodies[i]);
    EXPECT_EQ(j["sequence"].get<uint64_t>(), 31 + i) << "the 30 oldest were dropped; the rest in order";
  }
  for (const auto& r : rx.requests()) EXPECT_EQ(r.signature, Hmac(w.secret(), r.body));
  const auto s = Get(w.name()).status();
  EXPECT_EQ(s.dropped(), 30u);
  EXPECT_EQ(s.queued(), 0u);
  EXPECT_NE(Metrics().find("locd_webhook_dropped_total{tenant=\"acme\"} 30"), std::string::npos);
}

TEST_F(WebhookTest, DestinationOutsideTheAllowListIsRefusedAtCreate) {
  v1::Webhook w;
  for (const char* url : {"http://10.1.2.3/hook", "http://169.254.169.254/latest/meta-data", "http://[::1]:9/x",
                          "http://127.0.0.2:80/"}) {
    grpc::Status st = Create("evil", url, &w);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::PERMISSION_DENIED) << url;
    EXPECT_NE(st.error_message().find("--webhook-allow"), std::string::npos) << st.error_message();
    WebhookUrl u = *WebhookUrl::Parse(url, "u");
    EXPECT_NE(st.error_message().find("'" + u.host + "'"), std::string::npos) << st.error_message();
  }
  // Bad input is INVALID_ARGUMENT naming the field.
  grpc::Status st = Create("evil", "ftp://127.0.0.1/", &w);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("webhook.url"), std::string::npos);
  st = Create("evil", "http://127.0.0.1/", &w, "", "", "short");
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("webhook.secret"), std::string::npos);
  st = Create("Bad Id", "http://127.0.0.1/", &w);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("webhook_id"), std::string::npos);
  // A host name resolving into the listed CIDR is allowed.
  st = Create("local", "http://localhost:9/hook", &w);
  EXPECT_TRUE(st.ok()) << st.error_message();
}

class WebhookNameOnlyTest : public WebhookTest {
 protected:
  void SetUp() override {
    allow_ = "localhost";  // listed by name only: its loopback address is not
    WebhookTest::SetUp();
  }
};

TEST_F(WebhookNameOnlyTest, ResolvedAddressIsCheckedAtDelivery) {
  Receiver rx;
  v1::Webhook w;
  grpc::Status st = Create("wms", "http://localhost:" + std::to_string(rx.port()) + "/hook", &w);
  ASSERT_TRUE(st.ok()) << st.error_message();  // the name is listed
  Transitions(2);
  ASSERT_TRUE(WaitFor([&] { return Get(w.name()).status().failed_attempts() >= 3; }));
  const auto s = Get(w.name()).status();
  EXPECT_EQ(rx.count(), 0u) << "no connection to an address the allow list does not cover";
  EXPECT_EQ(s.delivered(), 0u);
  EXPECT_NE(s.last_error().find("does not allow"), std::string::npos) << s.last_error();
}

TEST_F(WebhookTest, RedirectIsNotFollowed) {
  Receiver rx;
  rx.set_mode(Receiver::kRedirect);
  v1::Webhook w;
  ASSERT_TRUE(Create("wms", rx.url(), &w).ok());
  Transitions(2);
  ASSERT_TRUE(WaitFor([&] { return Get(w.name()).status().failed_attempts() >= 3; }));
  for (const auto& r : rx.requests()) {
    EXPECT_EQ(r.path, "/hook") << "the Location was never fetched";
    EXPECT_EQ(r.status, 302);
  }
  const auto s = Get(w.name()).status();
  EXPECT_EQ(s.delivered(), 0u);
  EXPECT_NE(s.last_error().find("redirect"), std::string::npos) << s.last_error();
}

TEST_F(WebhookTest, SlowTargetDoesNotDelayAnother) {
  Receiver slow, fast;
  slow.set_mode(Receiver::kHang);  // answers after 3 s, beyond the 1.5 s timeout
  v1::Webhook ws, wf;
  ASSERT_TRUE(Create("slow", slow.url(), &ws).ok());
  ASSERT_TRUE(Create("fast", fast.url(), &wf).ok());
  Transitions(20);
  ASSERT_TRUE(WaitFor([&] { return fast.delivered().size() == 20; }));
  EXPECT_EQ(Get(ws.name()).status().delivered(), 0u) << "every attempt of the slow one timed out meanwhile";
  ASSERT_TRUE(WaitFor([&] { return Get(ws.name()).status().failed_attempts() >= 1; }));
  EXPECT_NE(Get(ws.name()).status().last_error().find("POST"), std::string::npos)
      << Get(ws.name()).status().last_error();
}

TEST_F(WebhookTest, TenantIsolationAndRoles) {
  TenantKeys other;
  ProvisionTenant("other", &other);
  Receiver rx;
  v1::Webhook w;
  ASSERT_TRUE(Create("wms", rx.url(), &w).ok());
  // Another tenant's admin: PERMISSION_DENIED on an existing and on a missing webhook alike.
  for (const std::string& name : {w.name(), Site() + "/webhooks/missing"}) {
    grpc::ClientContext c;
    Auth(&c, other.admin);
    v1::GetWebhookRequest r;
    r.set_name(name);
    v1::Webhook out;
    grpc::Status st = admin_->GetWebhook(&c, r, &out);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::PERMISSION_DENIED) << name;
    EXPECT_EQ(st.error_message().find("not found"), std::string::npos) << "no existence leak: " << st.error_message();
    grpc::ClientContext c2;
    Auth(&c2, other.admin);
    v1::DeleteWebhookRequest d;
    d.set_name(name);
    v1::DeleteResponse dr;
    EXPECT_EQ(admin_->DeleteWebhook(&c2, d, &dr).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  }
  {
    grpc::ClientContext c;
    Auth(&c, other.admin);
    v1::ListWebhooksRequest r;
    r.set_parent(Site());
    v1::ListWebhooksResponse out;
    EXPECT_EQ(admin_->ListWebhooks(&c, r, &out).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  }
  EXPECT_EQ(Create("x", rx.url(), &w, other.admin).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  // Read role: Get/List yes, Create/Delete no.
  EXPECT_EQ(Create("x", rx.url(), &w, acme_.read).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  {
    grpc::ClientContext c;
    Auth(&c, acme_.read);
    v1::ListWebhooksRequest r;
    r.set_parent(Site());
    v1::ListWebhooksResponse out;
    ASSERT_TRUE(admin_->ListWebhooks(&c, r, &out).ok());
    ASSERT_EQ(out.webhooks_size(), 1);
    EXPECT_EQ(out.webhooks(0).secret(), "");
    EXPECT_EQ(out.webhooks(0).name(), Site() + "/webhooks/wms");
  }
  // The other tenant's events never reach acme's webhook, and its own webhook sees only its own.
  Receiver rx2;
  v1::Webhook w2;
  ASSERT_TRUE(Create("wms", rx2.url(), &w2, other.admin, Site("other")).ok());
  {
    v1::EventBatch b;
    *b.add_events() = Odo("agv-1", 1, 1000.01, 5.0);
    b.set_site(Site("other"));
    b.set_flush(true);
    v1::IngestAck ack;
    ASSERT_TRUE(Write(b, &ack, other.ingest).ok());
  }
  ASSERT_TRUE(WaitFor([&] { return rx2.delivered().size() == 1; }));
  EXPECT_EQ(nlohmann::json::parse(rx2.delivered()[0])["tenant"], "other");
  EXPECT_EQ(rx.count(), 0u);
  // Quota: max_webhooks (RESOURCE_EXHAUSTED naming it).
  {
    grpc::ClientContext c;
    Auth(&c, kGlobalKey);
    v1::SetTenantQuotaRequest q;
    q.set_name("tenants/acme");
    q.mutable_quota()->set_max_webhooks(1);
    v1::Tenant t;
    ASSERT_TRUE(admin_->SetTenantQuota(&c, q, &t).ok());
    EXPECT_EQ(t.quota().max_webhooks(), 1);
  }
  grpc::Status st = Create("second", rx.url(), &w);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(st.error_message().find("max_webhooks"), std::string::npos) << st.error_message();
  EXPECT_EQ(Create("wms", rx.url(), &w, other.admin, Site("other")).error_code(), grpc::StatusCode::ALREADY_EXISTS);
}

class WebhookDurableTest : public WebhookTest {
 protected:
  // The test integrator has no state snapshots: agv-1 becomes a dead-reckoning ("odometry")
  // vehicle set at the origin, and the other devices go.
  void SetUp() override {
    durable_ = true;
    WebhookTest::SetUp();
    for (const char* id : {"agv-1", "agv-2", "hh-1"}) {
      grpc::ClientContext c;
      Auth(&c, acme_.admin);
      v1::DeleteDeviceRequest r;
      r.set_name(Dev(id));
      v1::DeleteResponse out;
      ASSERT_TRUE(admin_->DeleteDevice(&c, r, &out).ok());
    }
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::CreateDeviceRequest cd;
    cd.set_parent(Site());
    cd.set_device_id("agv-1");
    cd.mutable_device()->set_kind(v1::DEVICE_KIND_VEHICLE);
    cd.mutable_device()->mutable_filter()->set_kind("odometry");
    v1::Device d;
    ASSERT_TRUE(admin_->CreateDevice(&c, cd, &d).ok());
    grpc::ClientContext c2;
    Auth(&c2, acme_.admin);
    v1::SetPoseRequest sp;
    sp.set_device(Dev("agv-1"));
    SetTime(999.0, sp.mutable_time());
    for (int i = 0; i < 9; ++i) sp.add_covariance(i % 4 == 0 ? 0.01 : 0.0);
    v1::Pose p;
    grpc::Status st = admin_->SetPose(&c2, sp, &p);
    ASSERT_TRUE(st.ok()) << st.error_message();
    ASSERT_EQ(p.status(), v1::TRACK_STATUS_TRACKING);
  }
};

TEST_F(WebhookDurableTest, ConfigSurvivesRestartAndDeliveryIsCheckedAgain) {
  Receiver rx;
  v1::Webhook w;
  ASSERT_TRUE(Create("wms", rx.url(), &w, "", "", "durable-secret-0123").ok());
  {
    v1::CreateWebhookRequest r;  // a filtered one: only exits of agv-2
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    r.set_parent(Site());
    r.set_webhook_id("exits");
    r.mutable_webhook()->set_url(rx.url("/elsewhere"));
    r.mutable_webhook()->add_event_types(v1::WEBHOOK_EVENT_TYPE_ZONE_EXIT);
    r.mutable_webhook()->add_devices("agv-2");
    r.mutable_webhook()->add_zones("dock");
    v1::Webhook out;
    ASSERT_TRUE(admin_->CreateWebhook(&c, r, &out).ok());
  }
  Restart();
  EXPECT_EQ(server_->recovery().webhooks, 2u);
  v1::Webhook got = Get(w.name());
  EXPECT_EQ(got.url(), rx.url());
  EXPECT_EQ(got.secret_hint(), "0123");
  v1::Webhook exits = Get(Site() + "/webhooks/exits");
  ASSERT_EQ(exits.event_types_size(), 1);
  EXPECT_EQ(exits.event_types(0), v1::WEBHOOK_EVENT_TYPE_ZONE_EXIT);
  ASSERT_EQ(exits.devices_size(), 1);
  EXPECT_EQ(exits.devices(0), "agv-2");
  // It still delivers, signed with the stored secret; the filtered one sees nothing of agv-1.
  Transitions(2);
  ASSERT_TRUE(WaitFor([&] { return rx.delivered().size() == 2; }));
  for (const auto& r : rx.requests()) EXPECT_EQ(r.signature, Hmac("durable-secret-0123", r.body));
  EXPECT_EQ(Get(exits.name()).status().delivered(), 0u);

  // The operator narrows --webhook-allow: the stored webhook is refused at delivery.
  Restart([](server::ServerOptions* o) { o->webhook_allow = "10.0.0.0/8"; });
  const size_t before = rx.count();
  Transitions(2);
  ASSERT_TRUE(WaitFor([&] { return Get(w.name()).status().failed_attempts() >= 2; }));
  EXPECT_EQ(rx.count(), before);
  EXPECT_NE(Get(w.name()).status().last_error().find("does not allow"), std::string::npos);

  // Deleted with its site, also in the store.
  {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::DeleteSiteRequest r;
    r.set_name(Site());
    v1::DeleteResponse out;
    ASSERT_TRUE(admin_->DeleteSite(&c, r, &out).ok());
  }
  Restart();
  EXPECT_EQ(server_->recovery().webhooks, 0u);
}

TEST_F(WebhookTest, DeleteStopsDeliveryAndCountsTheQueueAsDropped) {
  Receiver rx;
  rx.set_mode(Receiver::kFail);
  v1::Webhook w;
  ASSERT_TRUE(Create("wms", rx.url(), &w).ok());
  Transitions(10);
  ASSERT_TRUE(WaitFor([&] { return Get(w.name()).status().queued() == 10; }));
  grpc::ClientContext c;
  Auth(&c, acme_.admin);
  v1::DeleteWebhookRequest r;
  r.set_name(w.name());
  v1::DeleteResponse out;
  ASSERT_TRUE(admin_->DeleteWebhook(&c, r, &out).ok());
  grpc::ClientContext c2;
  Auth(&c2, acme_.read);
  v1::GetWebhookRequest g;
  g.set_name(w.name());
  v1::Webhook gone;
  EXPECT_EQ(admin_->GetWebhook(&c2, g, &gone).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_NE(Metrics().find("locd_webhook_dropped_total{tenant=\"acme\"} 10"), std::string::npos);
  EXPECT_NE(Metrics().find("locd_webhook_queued_events{tenant=\"acme\"} 0"), std::string::npos);
}

// ---- https ------------------------------------------------------------------------------------

// Self-signed certificates made with the openssl CLI: "server" for 127.0.0.1 / localhost (the
// receiver's), "other" for another name.
class WebhookHttpsTest : public WebhookTest {
 protected:
  static void SetUpTestSuite() {
    dir_https_ = ::testing::TempDir() + "/locd_webhook_https_" + std::to_string(::getpid());
    std::filesystem::create_directories(dir_https_);
    for (const char* name : {"server", "other"}) {
      const std::string san = std::string(name) == "server" ? "DNS:localhost,IP:127.0.0.1" : "DNS:elsewhere.example";
      const std::string cmd = "cd " + dir_https_ + " && openssl req -x509 -newkey rsa:2048 -nodes -keyout " + name +
                              ".key -out " + name + ".pem -days 2 -subj /CN=" + name + " -addext subjectAltName=" +
                              san + " >/dev/null 2>&1";
      ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    }
  }
  static void TearDownTestSuite() { std::filesystem::remove_all(dir_https_); }
  void Configure(server::ServerOptions* o) override {
    WebhookTest::Configure(o);
    o->webhook_ca_file = ca_file_;
  }
  static std::string File(const std::string& name) { return dir_https_ + "/" + name; }
  // A webhook to `rx` whose TLS handshake must fail: two zone events, then its status once two
  // attempts failed; nothing delivered, nothing reached the receiver's handler, both still queued.
  v1::WebhookStatus RefusedByTls(const Receiver& rx) {
    v1::Webhook w;
    grpc::Status st = Create("wms", rx.url(), &w);
    EXPECT_TRUE(st.ok()) << st.error_message();
    Transitions(2);
    for (int i = 0; i < 300 && Get(w.name()).status().failed_attempts() < 2; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    const v1::WebhookStatus now = Get(w.name()).status();
    EXPECT_GE(now.failed_attempts(), 2u);
    EXPECT_EQ(now.delivered(), 0u);
    EXPECT_EQ(now.queued(), 2u);  // kept for the retries, not lost
    EXPECT_EQ(rx.count(), 0u);    // the handshake failed: nothing reached the handler
    EXPECT_NE(now.last_error().find("POST 127.0.0.1:" + std::to_string(rx.port()) + ": TLS: "), std::string::npos)
        << now.last_error();
    return now;
  }

  static std::string dir_https_;
  std::string ca_file_;
};
std::string WebhookHttpsTest::dir_https_;

class WebhookHttpsTrustedTest : public WebhookHttpsTest {
 protected:
  void SetUp() override {
    ca_file_ = File("server.pem");
    WebhookHttpsTest::SetUp();
  }
};

TEST_F(WebhookHttpsTrustedTest, HttpsTargetVerifiedAgainstTheConfiguredCaGetsSignedEvents) {
  Receiver rx(File("server.pem"), File("server.key"));
  ASSERT_EQ(rx.url().rfind("https://", 0), 0u);
  v1::Webhook w;
  grpc::Status st = Create("wms", rx.url(), &w, "", "", "a-secret-of-the-receiver");
  ASSERT_TRUE(st.ok()) << st.error_message();
  Transitions(4);
  for (int i = 0; i < 500 && rx.delivered().size() < 4; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const auto got = rx.requests();
  ASSERT_EQ(rx.delivered().size(), 4u);
  for (const auto& r : got) EXPECT_EQ(r.signature, Hmac("a-secret-of-the-receiver", r.body));
  // The receiver records a request before it answers: the server counts it once the 2xx is back.
  for (int i = 0; i < 500 && Get(w.name()).status().delivered() < 4; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const v1::Webhook now = Get(w.name());
  EXPECT_EQ(now.status().delivered(), 4u);
  EXPECT_EQ(now.status().failed_attempts(), 0u) << now.status().last_error();
}

// Both certificates trusted as roots: the chain verifies, the host name must still match.
class WebhookHttpsBothTrustedTest : public WebhookHttpsTest {
 protected:
  void SetUp() override {
    ca_file_ = File("both.pem");
    {
      std::ofstream both(ca_file_);
      std::ifstream a(File("server.pem")), b(File("other.pem"));
      both << a.rdbuf() << b.rdbuf();
    }
    WebhookHttpsTest::SetUp();
  }
};

TEST_F(WebhookHttpsBothTrustedTest, CertificateForAnotherNameIsRefusedEvenFromATrustedCa) {
  // The receiver presents "other" (SAN elsewhere.example) for 127.0.0.1.
  Receiver rx(File("other.pem"), File("other.key"));
  const v1::WebhookStatus now = RefusedByTls(rx);
  EXPECT_NE(now.last_error().find("TLS: the server certificate is not for host '127.0.0.1'"), std::string::npos)
      << now.last_error();
}

class WebhookHttpsSystemRootsTest : public WebhookHttpsTest {};

TEST_F(WebhookHttpsSystemRootsTest, SelfSignedTargetIsNotTrustedByTheSystemRoots) {
  Receiver rx(File("server.pem"), File("server.key"));
  const v1::WebhookStatus now = RefusedByTls(rx);
  EXPECT_NE(now.last_error().find("TLS: the server certificate does not verify against the system's roots"),
            std::string::npos)
      << now.last_error();
}

}  // namespace
}  // namespace locd::testing
