// Query, admin operations on poses and maps, health and reflection, and the real core filters
// behind the API.
#include <grpcpp/generic/generic_stub.h>

#include "tests/server/test_server.h"

namespace locd::testing {
namespace {

class QueryTest : public ServerTest {
 protected:
  void DriveAll() {
    // agv-1: along +x to x = 5 (inside dock), agv-2: to x = 2, hh-1: to x = 25, y = 25 (yard).
    v1::EventBatch b;
    b.set_site(Site());
    for (int i = 1; i <= 10; ++i) *b.add_events() = Odo("agv-1", i, 0.1 * i, 0.5);
    for (int i = 1; i <= 4; ++i) *b.add_events() = Odo("agv-2", i, 0.1 * i, 0.5);
    *b.add_events() = Odo("hh-1", 1, 0.1, 0.0, M_PI / 4);
    for (int i = 2; i <= 6; ++i) *b.add_events() = Odo("hh-1", i, 0.1 * i, 5 * std::sqrt(2.0));
    b.set_flush(true);
    v1::IngestAck ack;
    ASSERT_TRUE(Write(b, &ack).ok());
  }
  v1::ListPosesResponse List(const std::function<void(v1::ListPosesRequest*)>& fill) {
    grpc::ClientContext c;
    Auth(&c, acme_.read);
    v1::ListPosesRequest r;
    r.set_site(Site());
    fill(&r);
    v1::ListPosesResponse resp;
    grpc::Status st = query_->ListPoses(&c, r, &resp);
    EXPECT_TRUE(st.ok()) << st.error_message();
    return resp;
  }
};

TEST_F(QueryTest, ListPosesFiltersByKindZoneAndBox) {
  DriveAll();
  EXPECT_EQ(List([](auto*) {}).poses_size(), 3);
  EXPECT_EQ(List([](auto* r) { r->set_kind(v1::DEVICE_KIND_HANDHELD); }).poses_size(), 1);
  auto dock = List([](auto* r) { r->set_zone("dock"); });
  ASSERT_EQ(dock.poses_size(), 1);
  EXPECT_EQ(dock.poses(0).device(), Dev("agv-1"));
  auto yard = List([](auto* r) { r->set_zone("yard"); });
  ASSERT_EQ(yard.poses_size(), 1);
  EXPECT_EQ(yard.poses(0).device(), Dev("hh-1"));
  auto box = List([](auto* r) {
    r->mutable_bbox()->set_xmin(1);
    r->mutable_bbox()->set_xmax(3);
    r->mutable_bbox()->set_ymin(-1);
    r->mutable_bbox()->set_ymax(1);
  });
  ASSERT_EQ(box.poses_size(), 1);
  EXPECT_EQ(box.poses(0).device(), Dev("agv-2"));
  // Pagination.
  auto p1 = List([](auto* r) { r->set_page_size(2); });
  ASSERT_EQ(p1.poses_size(), 2);
  ASSERT_FALSE(p1.next_page_token().empty());
  auto p2 = List([&](auto* r) {
    r->set_page_size(2);
    r->set_page_token(p1.next_page_token());
  });
  ASSERT_EQ(p2.poses_size(), 1);
  EXPECT_TRUE(p2.next_page_token().empty());
  // Unknown zone.
  grpc::ClientContext c;
  Auth(&c, acme_.read);
  v1::ListPosesRequest r;
  r.set_site(Site());
  r.set_zone("nowhere");
  v1::ListPosesResponse resp;
  EXPECT_EQ(query_->ListPoses(&c, r, &resp).error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(QueryTest, PoseAtPastTimeAndTrajectory) {
  DriveAll();
  grpc::ClientContext c;
  Auth(&c, acme_.read);
  v1::GetPoseAtRequest at;
  at.set_device(Dev("agv-1"));
  SetTime(0.35, at.mutable_time());  // after seq 3 (t = 0.3): x = 1.5
  v1::Pose p;
  ASSERT_TRUE(query_->GetPoseAt(&c, at, &p).ok());
  EXPECT_NEAR(p.x(), 1.5, 1e-9);
  EXPECT_EQ(p.seq(), 3u);
  // VDA 5050 and omlox views of the same estimate (the test integrator's covariance is
  // (0.01 + 0.001 * applied) * I).
  const double range = 2.4477 * std::sqrt(p.covariance(0));
  EXPECT_NEAR(p.vda5050().deviation_range(), range, 1e-9);
  EXPECT_NEAR(p.vda5050().localization_score(), 1.0 / (1.0 + range / 0.1), 1e-9);
  EXPECT_EQ(p.vda5050().map_id(), Site());
  ASSERT_EQ(p.omlox().coordinates_size(), 2);
  EXPECT_EQ(p.omlox().coordinates(0), p.x());
  EXPECT_EQ(p.omlox().provider_type(), "rfid");
  EXPECT_NEAR(p.omlox().accuracy(), std::sqrt(p.covariance(0)), 1e-9);

  grpc::ClientContext c2;
  Auth(&c2, acme_.read);
  SetTime(0.01, at.mutable_time());
  EXPECT_EQ(query_->GetPoseAt(&c2, at, &p).error_code(), grpc::StatusCode::OUT_OF_RANGE);

  grpc::ClientContext c3;
  Auth(&c3, acme_.read);
  v1::GetTrajectoryRequest tr;
  tr.set_device(Dev("agv-1"));
  SetTime(0.2, tr.mutable_start_time());
  SetTime(0.5, tr.mutable_end_time());
  v1::Trajectory traj;
  ASSERT_TRUE(query_->GetTrajectory(&c3, tr, &traj).ok());
  ASSERT_EQ(traj.poses_size(), 4);  // t = 0.2, 0.3, 0.4, 0.5
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(traj.poses(i).x(), 0.5 * (i + 2), 1e-9);
  EXPECT_FALSE(traj.truncated());
  grpc::ClientContext c4;
  Auth(&c4, acme_.read);
  tr.set_max_points(2);
  ASSERT_TRUE(query_->GetTrajectory(&c4, tr, &traj).ok());
  EXPECT_EQ(traj.poses_size(), 2);
  EXPECT_TRUE(traj.truncated());
}

TEST_F(QueryTest, SetPoseAndResetGoThroughTheDevicesQueue) {
  DriveAll();
  grpc::ClientContext c;
  Auth(&c, acme_.admin);
  v1::SetPoseRequest sp;
  sp.set_device(Dev("agv-1"));
  sp.set_x(3);
  sp.set_y(4);
  sp.set_theta(0.5);
  for (int i = 0; i < 9; ++i) sp.add_covariance(i % 4 == 0 ? 0.04 : 0.0);
  v1::Pose p;
  ASSERT_TRUE(admin_->SetPose(&c, sp, &p).ok());
  EXPECT_EQ(p.x(), 3);
  EXPECT_EQ(p.y(), 4);
  EXPECT_NEAR(GetPose(Dev("agv-1")).theta(), 0.5, 1e-12);
  // A bad covariance names the field.
  grpc::ClientContext c2;
  Auth(&c2, acme_.admin);
  sp.clear_covariance();
  for (int i = 0; i < 8; ++i) sp.add_covariance(0);
  grpc::Status st = admin_->SetPose(&c2, sp, &p);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("covariance"), std::string::npos);
  // Reset: back to the origin, history cleared, older times accepted again.
  grpc::ClientContext c3;
  Auth(&c3, acme_.admin);
  v1::ResetDeviceRequest rr;
  rr.set_name(Dev("agv-1"));
  ASSERT_TRUE(admin_->ResetDevice(&c3, rr, &p).ok());
  EXPECT_EQ(p.x(), 0);
  v1::EventBatch b;
  b.set_site(Site());
  *b.add_events() = Odo("agv-1", 11, 0.05, 1.0);
  b.set_flush(true);
  v1::IngestAck ack;
  ASSERT_TRUE(Write(b, &ack).ok());
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 1.0, 1e-9);
}

TEST_F(QueryTest, ReplaceSiteMapIsAtomicAndValidated) {
  // A bad map (zone with two vertices) is refused with the element named; nothing changes.
  grpc::ClientContext c;
  Auth(&c, acme_.admin);
  v1::ReplaceSiteMapRequest req;
  *req.mutable_map() = TestMap(Site() + "/map");
  auto* z = req.mutable_map()->add_zones();
  z->set_id("broken");
  z->add_polygon();
  z->add_polygon();
  v1::SiteMap m;
  grpc::Status st = admin_->ReplaceSiteMap(&c, req, &m);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("broken"), std::string::npos) << st.error_message();
  grpc::ClientContext c2;
  Auth(&c2, acme_.read);
  v1::GetSiteMapRequest g;
  g.set_name(Site() + "/map");
  ASSERT_TRUE(admin_->GetSiteMap(&c2, g, &m).ok());
  EXPECT_EQ(m.revision(), 1);
  EXPECT_EQ(m.zones_size(), 2);
  EXPECT_EQ(m.tag_count(), 121);
  // A good replacement bumps the revision; devices keep their pose.
  DriveAll();
  grpc::ClientContext c3;
  Auth(&c3, acme_.admin);
  req.mutable_map()->mutable_zones()->RemoveLast();
  ASSERT_TRUE(admin_->ReplaceSiteMap(&c3, req, &m).ok());
  EXPECT_EQ(m.revision(), 2);
  EXPECT_TRUE(WaitFor([&] { return std::abs(GetPose(Dev("agv-1")).x() - 5.0) < 1e-9; }));
}

TEST_F(QueryTest, AdminValidationNamesTheField) {
  struct Case {
    const char* name;
    std::function<grpc::Status()> call;
    grpc::StatusCode code;
    const char* contains;
  };
  auto create_device = [&](const std::string& id, std::function<void(v1::Device*)> fill) {
    return [this, id, fill] {
      grpc::ClientContext c;
      Auth(&c, acme_.admin);
      v1::CreateDeviceRequest r;
      r.set_parent(Site());
      r.set_device_id(id);
      r.mutable_device()->set_kind(v1::DEVICE_KIND_VEHICLE);
      fill(r.mutable_device());
      v1::Device d;
      return admin_->CreateDevice(&c, r, &d);
    };
  };
  std::vector<Case> cases = {
      {"no kind", create_device("x1", [](v1::Device* d) { d->set_kind(v1::DEVICE_KIND_UNSPECIFIED); }),
       grpc::StatusCode::INVALID_ARGUMENT, "device.kind"},
      {"bad id", create_device("Bad Id", [](v1::Device*) {}), grpc::StatusCode::INVALID_ARGUMENT, "device_id"},
      {"duplicate", create_device("agv-1", [](v1::Device* d) { d->mutable_filter()->set_kind("test_integrator"); }),
       grpc::StatusCode::ALREADY_EXISTS, "agv-1"},
      {"negative radius", create_device("x2", [](v1::Device* d) { d->mutable_rfid_reader()->set_radius(-1); }),
       grpc::StatusCode::INVALID_ARGUMENT, "rfid_reader.radius"},
      {"alpha size", create_device("x3", [](v1::Device* d) { d->mutable_odometry_noise()->add_alpha(1); }),
       grpc::StatusCode::INVALID_ARGUMENT, "odometry_noise.alpha"},
      {"unknown filter", create_device("x4", [](v1::Device* d) { d->mutable_filter()->set_kind("magic"); }),
       grpc::StatusCode::INVALID_ARGUMENT, "magic"},
      {"malformed parent",
       [this] {
         grpc::ClientContext c;
         Auth(&c, acme_.admin);
         v1::CreateDeviceRequest r;
         r.set_parent("tenants/acme/hall");
         v1::Device d;
         return admin_->CreateDevice(&c, r, &d);
       },
       grpc::StatusCode::INVALID_ARGUMENT, "parent"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    grpc::Status st = c.call();
    EXPECT_EQ(st.error_code(), c.code) << st.error_message();
    EXPECT_NE(st.error_message().find(c.contains), std::string::npos) << st.error_message();
  }
}

TEST_F(QueryTest, RealCoreFiltersRunBehindTheApi) {
  // Default filters: cekf for a vehicle, ekf_wifi for a handheld.
  for (auto [id, kind] : {std::pair{"real-agv", v1::DEVICE_KIND_VEHICLE}, {"real-hh", v1::DEVICE_KIND_HANDHELD}}) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::CreateDeviceRequest r;
    r.set_parent(Site());
    r.set_device_id(id);
    r.mutable_device()->set_kind(kind);
    v1::Device d;
    grpc::Status st = admin_->CreateDevice(&c, r, &d);
    ASSERT_TRUE(st.ok()) << st.error_message();
    EXPECT_EQ(d.effective_filter(), kind == v1::DEVICE_KIND_VEHICLE ? "cekf_mh" : "ekf_wifi");
  }
  v1::EventBatch b;
  b.set_site(Site());
  uint64_t seq = 0;
  for (int i = 1; i <= 100; ++i) {
    *b.add_events() = Odo("real-agv", ++seq, 0.003 * i, 0.0003);
    if (i % 7 == 0) *b.add_events() = Rfid("real-agv", ++seq, 0.003 * i + 0.0001, {});
  }
  for (int i = 1; i <= 20; ++i) {
    v1::Event e;
    e.set_device("real-hh");
    e.set_seq(static_cast<uint64_t>(i));
    SetTime(0.1 * i, e.mutable_time());
    if (i % 10 == 0) {
      for (const char* ap : {"ap1", "ap2", "ap3"}) {
        auto* rd = e.mutable_wifi()->add_readings();
        rd->set_ap_id(ap);
        rd->set_rssi_dbm(-65);
      }
    } else {
      e.mutable_imu()->set_dvx(0.0);
    }
    *b.add_events() = e;
  }
  b.set_flush(true);
  v1::IngestAck ack;
  grpc::Status st = Write(b, &ack);
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(ack.rejected_count(), 0u) << (ack.rejected_size() ? ack.rejected(0).message() : "");
  const v1::Pose agv = GetPose(Dev("real-agv"));
  EXPECT_EQ(agv.filter(), "cekf_mh");
  EXPECT_NE(agv.status(), v1::TRACK_STATUS_UNSPECIFIED);
  const v1::Pose hh = GetPose(Dev("real-hh"));
  EXPECT_EQ(hh.filter(), "ekf_wifi");
  EXPECT_EQ(Stats(Dev("real-hh")).events_applied(), 20u);
}

TEST_F(QueryTest, CalibrateRssiFromSamples) {
  // Samples from RSSI = -45 - 10 * 2.5 log10(d) around ap1 and ap2, at known positions.
  grpc::ClientContext c;
  Auth(&c, acme_.admin);
  v1::CalibrateRssiRequest req;
  req.set_site(Site());
  req.set_apply(true);
  const double ap[2][2] = {{0, 0}, {10, 0}};
  for (int a = 0; a < 2; ++a)
    for (int k = 1; k <= 8; ++k) {
      auto* s = req.add_samples();
      s->set_x(ap[a][0] + 0.7 * k);
      s->set_y(ap[a][1] + 0.3 * k);
      s->set_ap_id(a == 0 ? "ap1" : "ap2");
      const double d = std::hypot(0.7 * k, 0.3 * k);
      s->set_rssi_dbm(-45 - 25 * std::log10(d) + (k % 2 ? 0.5 : -0.5));
    }
  v1::CalibrateRssiResponse resp;
  grpc::Status st = admin_->CalibrateRssi(&c, req, &resp);
  ASSERT_TRUE(st.ok()) << st.error_message();
  ASSERT_EQ(resp.calibrations_size(), 2);
  EXPECT_NEAR(resp.calibrations(0).n(), 2.5, 0.3);
  EXPECT_NEAR(resp.calibrations(0).a_dbm(), -45, 1.5);
  EXPECT_EQ(resp.map().revision(), 2);
}

// The radio map through the Admin API: built from survey samples by CalibrateRssi, stored as
// part of the site map (versioned with it), used by a device on the radio map, and kept: a
// map replacement without it while the device uses it is refused.
TEST_F(QueryTest, RadioMapFromSurveySamplesIsPartOfTheSiteMap) {
  auto create = [&](const std::string& id) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::CreateDeviceRequest r;
    r.set_parent(Site());
    r.set_device_id(id);
    r.mutable_device()->set_kind(v1::DEVICE_KIND_HANDHELD);
    r.mutable_device()->mutable_filter()->set_kind("pf_wifi");
    r.mutable_device()->mutable_filter()->set_particles(200);
    r.mutable_device()->mutable_filter()->set_wifi_radio_map(true);
    v1::Device d;
    return admin_->CreateDevice(&c, r, &d);
  };
  grpc::Status st = create("rm-hh");
  EXPECT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(st.error_message().find("the site map has no radio map"), std::string::npos) << st.error_message();

  // A survey: 4 scans at every point of a 2 m grid over [1, 11]², the 3 APs of TestMap.
  v1::CalibrateRssiRequest req;
  req.set_site(Site());
  const double aps[3][2] = {{0, 0}, {10, 0}, {5, 10}};
  for (int b = 0; b <= 5; ++b)
    for (int a = 0; a <= 5; ++a)
      for (int i = 0; i < 3; ++i)
        for (int k = 0; k < 4; ++k) {
          auto* x = req.add_samples();
          x->set_x(1 + 2.0 * a);
          x->set_y(1 + 2.0 * b);
          x->set_ap_id("ap" + std::to_string(i + 1));
          const double d = std::hypot(1 + 2.0 * a - aps[i][0], 1 + 2.0 * b - aps[i][1]);
          x->set_rssi_dbm(-40 - 30 * std::log10(d) + (k % 2 ? 1.0 : -1.0) + 0.1 * ((a + b) % 3));
        }
  auto calibrate = [&](double pitch, bool apply, v1::CalibrateRssiResponse* resp) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    req.set_radio_map_pitch(pitch);
    req.set_apply(apply);
    return admin_->CalibrateRssi(&c, req, resp);
  };
  v1::CalibrateRssiResponse resp;
  st = calibrate(-1, false, &resp);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("radio_map_pitch"), std::string::npos) << st.error_message();
  st = calibrate(3, false, &resp);  // the survey is on a 2 m grid
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("radio_map.nodes[1]: position (3, 1) is not on the 3 m grid"), std::string::npos)
      << st.error_message();
  st = calibrate(1e-4, false, &resp);  // 100,001² grid nodes: refused before anything is allocated
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(st.error_message().find("exceeds 4000000 values"), std::string::npos) << st.error_message();
  resp.Clear();
  st = calibrate(2, false, &resp);  // validate only: the summary, nothing stored
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(resp.radio_map().node_count(), 36);
  EXPECT_EQ(resp.radio_map().reading_count(), 108);
  EXPECT_EQ(GetSiteMap().revision(), 1);
  EXPECT_FALSE(GetSiteMap().has_radio_map());
  resp.Clear();
  st = calibrate(2, true, &resp);
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(resp.map().revision(), 2);
  const v1::SiteMap stored = GetSiteMap();
  EXPECT_EQ(stored.revision(), 2);
  ASSERT_EQ(stored.radio_map().nodes_size(), 36);
  EXPECT_EQ(stored.radio_map().pitch(), 2.0);
  EXPECT_EQ(stored.radio_map().nodes(7).readings_size(), 3);
  EXPECT_EQ(stored.radio_map().nodes(7).readings(0).count(), 4);
  EXPECT_NE(stored.access_points(0).n(), 3.0);  // A, n, R calibrated in the same revision

  // Now the device runs on it.
  st = create("rm-hh");
  ASSERT_TRUE(st.ok()) << st.error_message();
  v1::EventBatch b;
  b.set_site(Site());
  for (int i = 1; i <= 30; ++i) {
    v1::Event e;
    e.set_device("rm-hh");
    e.set_seq(static_cast<uint64_t>(i));
    SetTime(0.1 * i, e.mutable_time());
    if (i % 10 == 0) {
      for (int k = 0; k < 3; ++k) {
        auto* rd = e.mutable_wifi()->add_readings();
        rd->set_ap_id("ap" + std::to_string(k + 1));
        rd->set_rssi_dbm(-40 - 30 * std::log10(std::max(0.5, std::hypot(6.0 - aps[k][0], 4.0 - aps[k][1]))));
      }
    } else {
      e.mutable_imu()->set_dvx(0.0);
    }
    *b.add_events() = e;
  }
  b.set_flush(true);
  v1::IngestAck ack;
  ASSERT_TRUE(Write(b, &ack).ok());
  EXPECT_EQ(ack.rejected_count(), 0u) << (ack.rejected_size() ? ack.rejected(0).message() : "");
  EXPECT_EQ(Stats(Dev("rm-hh")).events_applied(), 30u);
  const v1::Pose p = GetPose(Dev("rm-hh"));
  EXPECT_EQ(p.filter(), "pf_wifi");
  EXPECT_EQ(p.status(), v1::TRACK_STATUS_TRACKING);
  EXPECT_LT(std::hypot(p.x() - 6.0, p.y() - 4.0), 3.0) << p.x() << ", " << p.y();

  // A replacement without the radio map is refused while the device uses it; the stored map stays.
  {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::ReplaceSiteMapRequest r;
    *r.mutable_map() = TestMap(Site() + "/map");
    v1::SiteMap m;
    st = admin_->ReplaceSiteMap(&c, r, &m);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_NE(st.error_message().find("no radio map"), std::string::npos) << st.error_message();
    EXPECT_EQ(GetSiteMap().revision(), 2);
    EXPECT_EQ(GetSiteMap().radio_map().nodes_size(), 36);
  }
  // The map read back is a valid replacement (the radio map round-trips through the API).
  {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::ReplaceSiteMapRequest r;
    *r.mutable_map() = stored;
    v1::SiteMap m;
    st = admin_->ReplaceSiteMap(&c, r, &m);
    ASSERT_TRUE(st.ok()) << st.error_message();
    EXPECT_EQ(m.revision(), 3);
    EXPECT_EQ(m.radio_map().SerializeAsString(), stored.radio_map().SerializeAsString());
  }
}

// grpc.health.v1.Health/Check and reflection through the generic stub (no generated client).
std::string Bytes(const grpc::ByteBuffer& bb) {
  std::vector<grpc::Slice> slices;
  bb.Dump(&slices);
  std::string s;
  for (const auto& sl : slices) s.append(reinterpret_cast<const char*>(sl.begin()), sl.size());
  return s;
}

TEST_F(QueryTest, HealthServiceAndReflection) {
  grpc::GenericStub stub(channel_);
  grpc::CompletionQueue cq;
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    grpc::ByteBuffer req, resp;
    grpc::Slice empty("");
    req = grpc::ByteBuffer(&empty, 1);
    auto call = stub.PrepareUnaryCall(&ctx, "/grpc.health.v1.Health/Check", req, &cq);
    call->StartCall();
    grpc::Status st;
    call->Finish(&resp, &st, reinterpret_cast<void*>(1));
    void* tag;
    bool ok;
    ASSERT_TRUE(cq.Next(&tag, &ok));
    ASSERT_TRUE(st.ok()) << st.error_message();
    EXPECT_EQ(Bytes(resp), std::string("\x08\x01", 2));  // status: SERVING
  }
  {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    auto call = stub.PrepareCall(&ctx, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
    void* tag;
    bool ok;
    call->StartCall(reinterpret_cast<void*>(1));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    grpc::Slice list_services(std::string("\x3a\x01*", 3));  // list_services: "*"
    grpc::ByteBuffer req(&list_services, 1);
    call->Write(req, reinterpret_cast<void*>(2));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    grpc::ByteBuffer resp;
    call->Read(&resp, reinterpret_cast<void*>(3));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    const std::string body = Bytes(resp);
    for (const char* svc : {"locd.v1.Admin", "locd.v1.Ingest", "locd.v1.Query", "locd.v1.Watch", "grpc.health.v1.Health"})
      EXPECT_NE(body.find(svc), std::string::npos) << svc;
    call->WritesDone(reinterpret_cast<void*>(4));
    ASSERT_TRUE(cq.Next(&tag, &ok));
    grpc::Status st;
    call->Finish(&st, reinterpret_cast<void*>(5));
    ASSERT_TRUE(cq.Next(&tag, &ok));
  }
  cq.Shutdown();
  void* tag;
  bool ok;
  while (cq.Next(&tag, &ok)) {
  }
}

}  // namespace
}  // namespace locd::testing
