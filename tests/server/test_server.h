// Test fixture: a real LocdServer on a free loopback port, real gRPC stubs, a provisioned
// tenant/site/devices and keys of every role. Bounded waits only.
#pragma once

#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "locd/v1/admin.grpc.pb.h"
#include "locd/v1/ingest.grpc.pb.h"
#include "locd/v1/query.grpc.pb.h"
#include "locd/v1/watch.grpc.pb.h"
#include "proto/convert/convert.h"
#include "server/auth.h"
#include "server/server.h"
#include "tests/server/test_estimator.h"

namespace locd::testing {

namespace v1 = locd::v1;

inline constexpr const char* kGlobalKey = "test-global-admin-key-0001";

// Polls `cond` every 5 ms for at most `timeout`. Returns its last value.
inline bool WaitFor(const std::function<bool()>& cond, std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    if (cond()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return cond();
}

inline void SetTime(double t, google::protobuf::Timestamp* ts) { *ts = convert::TimestampFromSeconds(t); }

inline v1::Event Odo(const std::string& device, uint64_t seq, double t, double dx, double dtheta = 0) {
  v1::Event e;
  e.set_device(device);
  e.set_seq(seq);
  SetTime(t, e.mutable_time());
  e.mutable_odometry()->set_dx(dx);
  e.mutable_odometry()->set_dtheta(dtheta);
  return e;
}

inline v1::Event Rfid(const std::string& device, uint64_t seq, double t, std::vector<std::string> tags) {
  v1::Event e;
  e.set_device(device);
  e.set_seq(seq);
  SetTime(t, e.mutable_time());
  auto* r = e.mutable_rfid();
  for (auto& tag : tags) r->add_tag_ids(tag);
  return e;
}

// 11 x 11 tag grid (pitch 1 m, ids T<row>-<col>), 3 APs, zone "dock" = [4,6] x [-1,1] and zone
// "yard" = [20,30] x [20,30].
inline v1::SiteMap TestMap(const std::string& name) {
  v1::SiteMap m;
  m.set_name(name);
  auto* g = m.add_tag_grids();
  g->set_id_prefix("T");
  g->set_pitch(1.0);
  g->set_rows(11);
  g->set_cols(11);
  const double aps[3][2] = {{0, 0}, {10, 0}, {5, 10}};
  for (int i = 0; i < 3; ++i) {
    auto* ap = m.add_access_points();
    ap->set_id("ap" + std::to_string(i + 1));
    ap->set_x(aps[i][0]);
    ap->set_y(aps[i][1]);
    ap->set_a_dbm(-40);
    ap->set_n(3);
    ap->set_r_db2(1);
  }
  auto add_zone = [&](const char* id, double x0, double y0, double x1, double y1) {
    auto* z = m.add_zones();
    z->set_id(id);
    for (auto [x, y] : {std::pair{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}}) {
      auto* v = z->add_polygon();
      v->set_x(x);
      v->set_y(y);
    }
  };
  add_zone("dock", 4, -1, 6, 1);
  add_zone("yard", 20, 20, 30, 30);
  return m;
}

class ServerTest : public ::testing::Test {
 protected:
  // Override to tweak options before the server starts.
  virtual void Configure(server::ServerOptions* o) {}

  void SetUp() override {
    server::ServerOptions o;
    o.listen = "127.0.0.1:0";
    o.admin_key = kGlobalKey;
    o.engine.workers = 2;
    o.engine.pipeline.reorder_window_ns = 50'000'000;
    o.engine.pipeline.history_interval_ns = 0;
    o.engine.idle_flush = std::chrono::milliseconds(50);
    o.max_batch_events = 1000;
    o.shutdown_grace = std::chrono::milliseconds(2000);
    o.estimator_factory = TestEstimatorFactory();
    Configure(&o);
    options_ = o;
    StartServer(o);
    ProvisionTenant("acme", &acme_);
  }

  // (Re)starts the server with `o` (after shutting down the running one) and reconnects the stubs.
  void StartServer(const server::ServerOptions& o) {
    if (server_) server_->Shutdown();
    server_ = std::make_unique<server::LocdServer>(o);
    const Status st = server_->Start();
    ASSERT_TRUE(st.ok()) << st.ToString();
    grpc::ChannelArguments args;
    ConfigureChannel(&args);
    channel_ = grpc::CreateCustomChannel(server_->loopback_address(), grpc::InsecureChannelCredentials(), args);
    admin_ = v1::Admin::NewStub(channel_);
    ingest_ = v1::Ingest::NewStub(channel_);
    query_ = v1::Query::NewStub(channel_);
    watch_ = v1::Watch::NewStub(channel_);
  }

  void TearDown() override {
    if (server_) server_->Shutdown();
  }

  virtual void ConfigureChannel(grpc::ChannelArguments*) {}

  struct TenantKeys {
    std::string admin, ingest, read;
  };

  // Creates tenant `t` with site "hall" (TestMap), devices "agv-1", "agv-2" (vehicles) and
  // "hh-1" (handheld), all with the test integrator, and keys of every role.
  void ProvisionTenant(const std::string& t, TenantKeys* keys) {
    grpc::ClientContext c1;
    Auth(&c1, kGlobalKey);
    v1::CreateTenantRequest ct;
    ct.set_tenant_id(t);
    v1::Tenant tenant;
    ASSERT_TRUE(admin_->CreateTenant(&c1, ct, &tenant).ok());
    auto make_key = [&](v1::Role role, std::string* out) {
      grpc::ClientContext c;
      Auth(&c, kGlobalKey);
      v1::CreateApiKeyRequest r;
      r.set_parent("tenants/" + t);
      r.mutable_api_key()->set_role(role);
      v1::CreateApiKeyResponse resp;
      ASSERT_TRUE(admin_->CreateApiKey(&c, r, &resp).ok());
      *out = resp.secret();
    };
    make_key(v1::ROLE_ADMIN, &keys->admin);
    make_key(v1::ROLE_INGEST, &keys->ingest);
    make_key(v1::ROLE_READ, &keys->read);
    grpc::ClientContext c2;
    Auth(&c2, keys->admin);
    v1::CreateSiteRequest cs;
    cs.set_parent("tenants/" + t);
    cs.set_site_id("hall");
    *cs.mutable_map() = TestMap("tenants/" + t + "/sites/hall/map");
    v1::Site site;
    grpc::Status st = admin_->CreateSite(&c2, cs, &site);
    ASSERT_TRUE(st.ok()) << st.error_message();
    for (auto [id, kind] : {std::pair{"agv-1", v1::DEVICE_KIND_VEHICLE}, {"agv-2", v1::DEVICE_KIND_VEHICLE},
                            {"hh-1", v1::DEVICE_KIND_HANDHELD}}) {
      grpc::ClientContext c;
      Auth(&c, keys->admin);
      v1::CreateDeviceRequest cd;
      cd.set_parent("tenants/" + t + "/sites/hall");
      cd.set_device_id(id);
      cd.mutable_device()->set_kind(kind);
      cd.mutable_device()->mutable_filter()->set_kind(FilterFor(id));
      v1::Device d;
      st = admin_->CreateDevice(&c, cd, &d);
      ASSERT_TRUE(st.ok()) << st.error_message();
    }
  }

  // The filter kind ProvisionTenant gives each device (override for real filters).
  virtual std::string FilterFor(const std::string& /*device_id*/) { return "test_integrator"; }

  static void Auth(grpc::ClientContext* c, const std::string& key) {
    if (!key.empty()) c->AddMetadata("authorization", "Bearer " + key);
    c->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  }

  static std::string Site(const std::string& t = "acme") { return "tenants/" + t + "/sites/hall"; }
  static std::string Dev(const std::string& d, const std::string& t = "acme") { return Site(t) + "/devices/" + d; }

  grpc::Status Write(const v1::EventBatch& b, v1::IngestAck* ack, const std::string& key = "") {
    grpc::ClientContext c;
    Auth(&c, key.empty() ? acme_.ingest : key);
    return ingest_->WriteEvents(&c, b, ack);
  }

  // One call of `method` ("/pkg.Service/Method") with raw request bytes over a generic stub;
  // `prepare` adds metadata. Returns the status, the response bytes in *response.
  grpc::Status RawCall(const std::string& method, const std::string& request,
                       const std::function<void(grpc::ClientContext*)>& prepare, grpc::ByteBuffer* response) {
    grpc::GenericStub stub(channel_);
    grpc::Slice slice(request);
    grpc::ByteBuffer in(&slice, 1);
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    if (prepare) prepare(&ctx);
    grpc::CompletionQueue cq;
    auto call = stub.PrepareUnaryCall(&ctx, method, in, &cq);
    call->StartCall();
    grpc::Status st;
    call->Finish(response, &st, reinterpret_cast<void*>(1));
    void* tag;
    bool ok;
    EXPECT_TRUE(cq.Next(&tag, &ok));
    return st;
  }

  v1::Pose GetPose(const std::string& device, const std::string& key = "") {
    grpc::ClientContext c;
    Auth(&c, key.empty() ? acme_.read : key);
    v1::GetPoseRequest r;
    r.set_device(device);
    v1::Pose p;
    grpc::Status st = query_->GetPose(&c, r, &p);
    EXPECT_TRUE(st.ok()) << st.error_message();
    return p;
  }

  // The site's map (GetSiteMap with the tenant's read key).
  v1::SiteMap GetSiteMap(const std::string& site = Site(), const std::string& key = "") {
    grpc::ClientContext c;
    Auth(&c, key.empty() ? acme_.read : key);
    v1::GetSiteMapRequest r;
    r.set_name(site + "/map");
    v1::SiteMap m;
    grpc::Status st = admin_->GetSiteMap(&c, r, &m);
    EXPECT_TRUE(st.ok()) << st.error_message();
    return m;
  }

  v1::DeviceStats Stats(const std::string& device, const std::string& key = "") {
    grpc::ClientContext c;
    Auth(&c, key.empty() ? acme_.read : key);
    v1::GetDeviceStatsRequest r;
    r.set_device(device);
    v1::DeviceStats s;
    EXPECT_TRUE(query_->GetDeviceStats(&c, r, &s).ok());
    return s;
  }

  server::ServerOptions options_;  // what SetUp started the server with
  std::unique_ptr<server::LocdServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::Admin::Stub> admin_;
  std::unique_ptr<v1::Ingest::Stub> ingest_;
  std::unique_ptr<v1::Query::Stub> query_;
  std::unique_ptr<v1::Watch::Stub> watch_;
  TenantKeys acme_;
};

}  // namespace locd::testing
