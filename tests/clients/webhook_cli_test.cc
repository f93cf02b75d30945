// `locctl webhook create|list|get|delete` against the real `locd` binary (durable data dir,
// --webhook-allow 127.0.0.1/32) with a cpp-httplib receiver on 127.0.0.1: zone events produced
// by real ingest arrive signed, and the verbs show the delivery counters.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <mutex>
#include <thread>

#include "tests/clients/locd_harness.h"

// After the harness (Eigen): <resolv.h>, included by httplib.h, defines the macro `_res`.
#include <httplib.h>

namespace locd {
namespace {

namespace v1 = locd::v1;

constexpr char kAdminKey[] = "test-admin-key-0123456789";
constexpr char kSite[] = "tenants/wh/sites/hall";

TEST(WebhookCliTest, CreateListGetDeleteAndDeliver) {
  httplib::Server rx;
  std::mutex mu;
  std::vector<std::string> bodies;
  rx.Post("/zone", [&](const httplib::Request& req, httplib::Response& res) {
    std::lock_guard<std::mutex> l(mu);
    bodies.push_back(req.body);
    res.status = 204;
  });
  const int port = rx.bind_to_any_port("127.0.0.1");
  std::thread rx_thread([&] { rx.listen_after_bind(); });
  struct Stop {
    httplib::Server* s;
    std::thread* t;
    ~Stop() {
      s->stop();
      t->join();
    }
  } stop{&rx, &rx_thread};

  testing::LocdProcess locd({"--admin-key", kAdminKey, "--webhook-allow", "127.0.0.1/32"}, "locd_webhook_cli");
  ASSERT_TRUE(locd.WaitReady(kAdminKey)) << locd.Output();
  auto c = locd.Connect(kAdminKey);
  auto call = [&](auto method, const auto& req, auto* resp) {
    auto ctx = c->NewContext(kSite, 10);
    grpc::Status st = ((c->admin()).*method)(ctx.get(), req, resp);
    ASSERT_TRUE(st.ok()) << st.error_message();
  };
  {
    v1::CreateTenantRequest r;
    r.set_tenant_id("wh");
    v1::Tenant t;
    call(&v1::Admin::Stub::CreateTenant, r, &t);
    v1::CreateSiteRequest s;
    s.set_parent("tenants/wh");
    s.set_site_id("hall");
    auto* g = s.mutable_map()->add_tag_grids();  // the odometry filter wants a map with tags
    g->set_pitch(1.0);
    g->set_rows(3);
    g->set_cols(10);
    auto* z = s.mutable_map()->add_zones();
    z->set_id("dock");
    for (auto [x, y] : {std::pair{4.0, -1.0}, {6.0, -1.0}, {6.0, 1.0}, {4.0, 1.0}}) {
      auto* v = z->add_polygon();
      v->set_x(x);
      v->set_y(y);
    }
    v1::Site site;
    call(&v1::Admin::Stub::CreateSite, s, &site);
    v1::CreateDeviceRequest d;
    d.set_parent(kSite);
    d.set_device_id("agv-1");
    d.mutable_device()->set_kind(v1::DEVICE_KIND_VEHICLE);
    d.mutable_device()->mutable_filter()->set_kind("odometry");
    v1::Device dev;
    call(&v1::Admin::Stub::CreateDevice, d, &dev);
    v1::SetPoseRequest p;
    p.set_device(std::string(kSite) + "/devices/agv-1");
    p.mutable_time()->set_seconds(1000);
    for (int i = 0; i < 9; ++i) p.add_covariance(i % 4 == 0 ? 0.01 : 0);
    v1::Pose pose;
    call(&v1::Admin::Stub::SetPose, p, &pose);
  }
  auto locctl = [&](std::vector<std::string> args, std::string* out) {
    std::vector<std::string> argv = {LOCCTL_BIN, "--server", locd.address(), "--key", kAdminKey};
    argv.insert(argv.end(), args.begin(), args.end());
    return testing::RunProgram(argv, testing::TempPath("locctl_webhook.out"), out, 60);
  };
  const std::string url = "http://127.0.0.1:" + std::to_string(port) + "/zone";
  std::string out;
  ASSERT_EQ(locctl({"webhook", "create", kSite, "wms", "--url", url, "--secret", "cli-secret-0123456789", "--event",
                    "enter", "--zone", "dock"},
                   &out),
            0)
      << out;
  EXPECT_NE(out.find("created tenants/wh/sites/hall/webhooks/wms"), std::string::npos) << out;
  EXPECT_NE(out.find("secret: cli-secret-0123456789"), std::string::npos) << out;
  // A destination outside --webhook-allow: exit 1, the message names the host and the flag.
  EXPECT_EQ(locctl({"webhook", "create", kSite, "evil", "--url", "http://10.9.9.9/x"}, &out), 1);
  EXPECT_NE(out.find("PERMISSION_DENIED"), std::string::npos) << out;
  EXPECT_NE(out.find("'10.9.9.9'"), std::string::npos) << out;
  EXPECT_NE(out.find("--webhook-allow"), std::string::npos) << out;
  EXPECT_EQ(locctl({"webhook", "create", kSite, "x", "--url", url, "--event", "sideways"}, &out), 1);
  EXPECT_NE(out.find("--event"), std::string::npos) << out;

  // Four steps in and out of the dock: two enters (the webhook filters exits out).
  {
    v1::EventBatch b;
    b.set_site(kSite);
    b.set_flush(true);
    for (int i = 1; i <= 4; ++i) {
      v1::Event* e = b.add_events();
      e->set_device("agv-1");
      e->set_seq(static_cast<uint64_t>(i));
      e->mutable_time()->set_seconds(1000 + i);
      e->mutable_odometry()->set_dx(i % 2 ? 5.0 : -5.0);
    }
    v1::IngestAck ack;
    auto ctx = c->NewContext(kSite, 10);
    grpc::Status st = c->ingest().WriteEvents(ctx.get(), b, &ack);
    ASSERT_TRUE(st.ok()) << st.error_message();
  }
  for (int i = 0; i < 200; ++i) {
    {
      std::lock_guard<std::mutex> l(mu);
      if (bodies.size() >= 2) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  {
    std::lock_guard<std::mutex> l(mu);
    ASSERT_EQ(bodies.size(), 2u);
    for (const auto& b : bodies) EXPECT_EQ(nlohmann::json::parse(b)["type"], "zone.enter") << b;
  }
  for (int i = 0; i < 100; ++i) {  // the counter follows the receiver's answer
    locctl({"--json", "webhook", "get", std::string(kSite) + "/webhooks/wms"}, &out);
    if (out.find("\"delivered\":\"2\"") != std::string::npos) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_EQ(locctl({"--json", "webhook", "get", std::string(kSite) + "/webhooks/wms"}, &out), 0) << out;
  auto j = nlohmann::json::parse(out);
  EXPECT_EQ(j["url"], url);
  EXPECT_EQ(j["status"]["delivered"], "2") << out;  // proto JSON: uint64 as a string
  EXPECT_EQ(j.value("secret", ""), "") << "never shown again";
  EXPECT_EQ(j["secret_hint"], "6789");
  ASSERT_EQ(locctl({"webhook", "list", kSite}, &out), 0) << out;
  EXPECT_NE(out.find("DELIVERED"), std::string::npos) << out;
  EXPECT_NE(out.find("wms"), std::string::npos) << out;
  ASSERT_EQ(locctl({"webhook", "get", std::string(kSite) + "/webhooks/wms"}, &out), 0) << out;
  EXPECT_NE(out.find("delivered:         2"), std::string::npos) << out;
  EXPECT_NE(out.find("zones:             dock"), std::string::npos) << out;
  ASSERT_EQ(locctl({"webhook", "delete", std::string(kSite) + "/webhooks/wms"}, &out), 0) << out;
  EXPECT_EQ(locctl({"webhook", "get", std::string(kSite) + "/webhooks/wms"}, &out), 1);
  EXPECT_NE(out.find("NOT_FOUND"), std::string::npos) << out;
}

}  // namespace
}  // namespace locd
