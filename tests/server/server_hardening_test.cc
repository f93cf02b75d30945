// Hardening (issue 7): each test is one attack found against an earlier main, named after it,
// run against a real LocdServer over gRPC. Each asserts the clear refusal (code + a message
// naming what was wrong) and that the daemon keeps serving every other device and tenant.
#include <grpcpp/generic/generic_stub.h>

#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <future>
#include <cmath>
#include <fstream>
#include <limits>
#include <thread>
#include <sstream>
#include <mutex>

#include "server/config.h"
#include "server/watch_hub.h"
#include "tests/server/test_server.h"
// After Eigen (test_server.h): httplib brings <resolv.h>, whose `_res` macro breaks Eigen.
#include <httplib.h>

namespace locd::testing {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

class HardeningTest : public ServerTest {
 protected:
  void Configure(server::ServerOptions* o) override {
    o->engine.workers = 1;  // every device on one worker: a wedge would hit them all
    o->engine.pipeline.max_buffered = 64;
    o->max_batch_events = 5000;
  }

  // Creates device `id` in acme's hall with filter `kind` (and `particles` if > 0).
  grpc::Status CreateDevice(const std::string& id, const std::string& kind, int particles = 0,
                            const std::function<void(v1::Device*)>& tweak = {}) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::CreateDeviceRequest cd;
    cd.set_parent(Site());
    cd.set_device_id(id);
    cd.mutable_device()->set_kind(v1::DEVICE_KIND_VEHICLE);
    cd.mutable_device()->mutable_filter()->set_kind(kind);
    if (particles > 0) cd.mutable_device()->mutable_filter()->set_particles(particles);
    if (tweak) tweak(cd.mutable_device());
    v1::Device d;
    return admin_->CreateDevice(&c, cd, &d);
  }

  grpc::Status SetPose(const std::string& device, double var, std::optional<double> t = std::nullopt) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::SetPoseRequest r;
    r.set_device(Dev(device));
    r.set_x(5);
    r.set_y(5);
    for (int i = 0; i < 9; ++i) r.add_covariance(i % 4 == 0 ? var : 0.0);
    if (t) SetTime(*t, r.mutable_time());
    v1::Pose p;
    return admin_->SetPose(&c, r, &p);
  }

  grpc::Status Reset(const std::string& device, const std::function<void(v1::ResetDeviceRequest*)>& fill = {}) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::ResetDeviceRequest r;
    r.set_name(Dev(device));
    if (fill) fill(&r);
    v1::Pose p;
    return admin_->ResetDevice(&c, r, &p);
  }

  // One odometry batch for agv-2 (another device on the same single worker) must be applied
  // within a few seconds: the worker is not wedged.
  void ExpectOthersServed(uint64_t seq, double t) {
    v1::EventBatch b;
    b.set_site(Site());
    *b.add_events() = Odo("agv-2", seq, t, 0.1);
    b.set_flush(true);
    v1::IngestAck ack;
    grpc::ClientContext c;
    Auth(&c, acme_.ingest);
    c.set_deadline(std::chrono::system_clock::now() + seconds(10));
    grpc::Status st = ingest_->WriteEvents(&c, b, &ack);
    ASSERT_TRUE(st.ok()) << st.error_message();
    EXPECT_EQ(ack.accepted(), 1u);
    EXPECT_EQ(Stats(Dev("agv-2")).applied_seq(), seq);
  }

  static double Now() {
    return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  }
};

// ---- 1. a worker cannot be wedged ------------------------------------------------------------

TEST_F(HardeningTest, ParticleFilterWithHugePriorAndEmptyScanDoesNotWedgeTheWorker) {
  // The attack: PF + SetPose with covariance 1e12 + one empty RFID scan spun the worker.
  ASSERT_TRUE(CreateDevice("pf-1", "pf", 1000).ok());
  grpc::Status st = SetPose("pf-1", 1e12);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("covariance[0]"), std::string::npos) << st.error_message();
  // The largest prior allowed (1 km standard deviation) and empty scans: bounded work.
  ASSERT_TRUE(SetPose("pf-1", 1e6).ok());
  v1::EventBatch b;
  b.set_site(Site());
  for (int i = 1; i <= 20; ++i) *b.add_events() = Rfid("pf-1", i, 0.05 * i, {});
  b.set_flush(true);
  v1::IngestAck ack;
  grpc::ClientContext c;
  Auth(&c, acme_.ingest);
  // A wedged worker never answers: the deadline turns that into DEADLINE_EXCEEDED (no timing
  // assertion; speed is measured by benchmarks).
  c.set_deadline(std::chrono::system_clock::now() + seconds(20));
  grpc::Status st2 = ingest_->WriteEvents(&c, b, &ack);
  ASSERT_TRUE(st2.ok()) << st2.error_message();
  ExpectOthersServed(1, 1.0);
}

TEST_F(HardeningTest, HugeReaderRadiusAndParticleCountAreRefused) {
  grpc::Status st = CreateDevice("pf-2", "pf", 1000, [](v1::Device* d) { d->mutable_rfid_reader()->set_radius(1e5); });
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("rfid_reader.radius: must be <= 10"), std::string::npos) << st.error_message();
  st = CreateDevice("pf-3", "pf", 1'000'000);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("filter.particles"), std::string::npos) << st.error_message();
  st = CreateDevice("c-1", "cekf", 0, [](v1::Device* d) {
    d->mutable_rfid_reader()->set_shape(static_cast<v1::DetectionShape>(99));
  });
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("rfid_reader.shape: unknown value 99"), std::string::npos) << st.error_message();
}

TEST_F(HardeningTest, RunawayFilterUpdateIsAbortedAndTheDeviceQuarantined) {
  ASSERT_TRUE(CreateDevice("bad-1", "test_runaway").ok());
  v1::EventBatch b;
  b.set_site(Site());
  *b.add_events() = Odo("bad-1", 1, 0.1, 0.1);
  *b.add_events() = Rfid("bad-1", 2, 0.2, {"T0-0"});
  *b.add_events() = Odo("bad-1", 3, 0.3, 0.1);
  b.set_flush(true);
  v1::IngestAck ack;
  ASSERT_TRUE(Write(b, &ack).ok());
  EXPECT_EQ(ack.rejected_count(), 2u);  // the runaway update, then the event after it
  ASSERT_GE(ack.rejected_size(), 1);
  EXPECT_EQ(ack.rejected(0).code(), static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED));
  EXPECT_NE(ack.rejected(0).message().find("work"), std::string::npos) << ack.rejected(0).message();
  ExpectOthersServed(1, 1.0);
  // Quarantined: shown in the pose, later batches refused at the edge with the reason.
  v1::Pose p = GetPose(Dev("bad-1"));
  EXPECT_EQ(p.status(), v1::TRACK_STATUS_DIVERGED);
  EXPECT_NE(p.reason().find("quarantined"), std::string::npos) << p.reason();
  v1::EventBatch b2;
  b2.set_site(Site());
  *b2.add_events() = Odo("bad-1", 4, 0.4, 0.1);
  grpc::Status st = Write(b2, &ack);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(st.error_message().find("quarantined"), std::string::npos) << st.error_message();
  // ResetDevice releases it.
  ASSERT_TRUE(Reset("bad-1").ok());
  ASSERT_TRUE(Write(b2, &ack).ok());
  EXPECT_EQ(ack.accepted(), 1u);
}

// ---- 2. one event cannot poison a device -----------------------------------------------------

TEST_F(HardeningTest, EventDatedFarInTheFutureIsRefused) {
  v1::EventBatch b;
  b.set_site(Site());
  *b.add_events() = Odo("agv-1", 1, 7258118400.0 /* 2200-01-01 */, 0.1);
  v1::IngestAck ack;
  grpc::Status st = Write(b, &ack);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("--max-clock-skew"), std::string::npos) << st.error_message();
  EXPECT_NE(st.error_message().find("2200-01-01T00:00:00.000Z"), std::string::npos) << st.error_message();
  // Nothing was consumed: the same seq with a sane time is applied.
  b.mutable_events(0)->CopyFrom(Odo("agv-1", 1, Now(), 0.1));
  b.set_flush(true);
  ASSERT_TRUE(Write(b, &ack).ok());
  EXPECT_EQ(ack.accepted(), 1u);
  // SetPose dated 2200 is refused the same way.
  st = SetPose("agv-1", 0.01, 7258118400.0);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("--max-clock-skew"), std::string::npos) << st.error_message();
}

TEST_F(HardeningTest, DeviceWhoseClockJumpedIsRecoveredKeepingItsPose) {
  // A clock 4 minutes ahead (inside the skew): later events with the right time are late.
  const double now = Now();
  v1::EventBatch b;
  b.set_site(Site());
  for (int i = 1; i <= 5; ++i) *b.add_events() = Odo("agv-1", i, now + 240 + 0.1 * i, 0.2);
  b.set_flush(true);
  v1::IngestAck ack;
  ASSERT_TRUE(Write(b, &ack).ok());
  const v1::Pose before = GetPose(Dev("agv-1"));
  EXPECT_NEAR(before.x(), 1.0, 1e-9);
  v1::EventBatch late;
  late.set_site(Site());
  *late.add_events() = Odo("agv-1", 6, now + 1, 0.2);
  EXPECT_EQ(Write(late, &ack).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  // ResetDevice keep_pose at the right time: the pose stays, events from now on are applied.
  ASSERT_TRUE(Reset("agv-1", [&](v1::ResetDeviceRequest* r) {
                r->set_keep_pose(true);
                SetTime(now, r->mutable_pose_time());
              }).ok());
  const v1::Pose kept = GetPose(Dev("agv-1"));
  EXPECT_EQ(kept.status(), v1::TRACK_STATUS_TRACKING);
  EXPECT_NEAR(kept.x(), 1.0, 1e-9);
  late.mutable_events(0)->set_seq(7);
  late.set_flush(true);
  ASSERT_TRUE(Write(late, &ack).ok());
  EXPECT_EQ(ack.accepted(), 1u);
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 1.2, 1e-9);
}

TEST_F(HardeningTest, SeqJumpToTheMaximumIsRefusedAndResetDeviceResetsTheSequence) {
  v1::EventBatch b;
  b.set_site(Site());
  *b.add_events() = Odo("agv-1", std::numeric_limits<uint64_t>::max(), 0.1, 0.1);
  v1::IngestAck ack;
  grpc::Status st = Write(b, &ack);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("--max-seq-gap"), std::string::npos) << st.error_message();
  // Normal numbering continues to work.
  for (uint64_t s = 1; s <= 3; ++s) {
    v1::EventBatch ok;
    ok.set_site(Site());
    *ok.add_events() = Odo("agv-1", s, 0.1 * static_cast<double>(s), 0.1);
    ok.set_flush(true);
    ASSERT_TRUE(Write(ok, &ack).ok());
    EXPECT_EQ(ack.accepted(), 1u);
  }
  // A device restart: seq 1 again is a duplicate (visible in the ack) until ResetDevice
  // reset_sequence starts a new sequence epoch.
  v1::EventBatch again;
  again.set_site(Site());
  *again.add_events() = Odo("agv-1", 1, 1.0, 0.1);
  again.set_flush(true);
  ASSERT_TRUE(Write(again, &ack).ok());
  EXPECT_EQ(ack.accepted(), 0u);
  EXPECT_EQ(ack.duplicates(), 1u);
  ASSERT_TRUE(Reset("agv-1", [](v1::ResetDeviceRequest* r) { r->set_reset_sequence(true); }).ok());
  ASSERT_TRUE(Write(again, &ack).ok());
  EXPECT_EQ(ack.accepted(), 1u);
  EXPECT_EQ(ack.devices(0).accepted_seq(), 1u);
}

// ---- 3. bounded memory and linear work from an ingest key --------------------------------------

TEST_F(HardeningTest, EventsOfOneTimestampDoNotGrowTheReorderBuffer) {
  // Same timestamp forever: the watermark never passes them. The buffer stays at its cap.
  for (int round = 0; round < 4; ++round) {
    v1::EventBatch b;
    b.set_site(Site());
    for (int i = 1; i <= 1000; ++i) *b.add_events() = Rfid("agv-1", static_cast<uint64_t>(round * 1000 + i), 5.0, {"T0-0"});
    v1::IngestAck ack;
    ASSERT_TRUE(Write(b, &ack).ok());
    EXPECT_EQ(ack.accepted(), 1000u);
    ASSERT_EQ(ack.devices_size(), 1);
    EXPECT_LE(ack.devices(0).buffered(), 64u);
  }
  const v1::DeviceStats s = Stats(Dev("agv-1"));
  EXPECT_LE(s.buffered(), 64u);
  EXPECT_GT(s.buffer_overflows(), 0u);
  EXPECT_EQ(s.events_applied() + s.buffered(), 4000u);
}

TEST_F(HardeningTest, HugeRfidScanIsRefusedQuickly) {
  v1::EventBatch b;
  b.set_site(Site());
  std::vector<std::string> tags;
  for (int i = 0; i < 160000; ++i) tags.push_back("T" + std::to_string(i % 11) + "-" + std::to_string(i % 7));
  *b.add_events() = Rfid("agv-1", 1, 0.1, tags);
  v1::IngestAck ack;
  grpc::Status st = Write(b, &ack);  // Write's 30 s deadline: the quadratic check took 8 s per 160k tags
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("rfid.tag_ids: 160000 tags, at most 1024"), std::string::npos)
      << st.error_message();
  // Duplicates within an allowed scan are still found (now linear).
  v1::EventBatch d;
  d.set_site(Site());
  *d.add_events() = Rfid("agv-1", 1, 0.1, {"T0-0", "T0-1", "T0-0"});
  st = Write(d, &ack);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("rfid.tag_ids[2]: duplicate tag id 'T0-0'"), std::string::npos)
      << st.error_message();
}

// ---- 5. safe defaults and clear answers ------------------------------------------------------

TEST_F(HardeningTest, MapWithHugeCoordinatesOrBadZonesIsRefused) {
  auto replace = [&](const std::function<void(v1::SiteMap*)>& tweak) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::ReplaceSiteMapRequest r;
    *r.mutable_map() = TestMap(Site() + "/map");
    tweak(r.mutable_map());
    v1::SiteMap out;
    return admin_->ReplaceSiteMap(&c, r, &out);
  };
  grpc::Status st = replace([](v1::SiteMap* m) { m->mutable_tag_grids(0)->set_origin_x(1e300); });
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("tag_grids[0]"), std::string::npos) << st.error_message();
  st = replace([](v1::SiteMap* m) {  // a bow tie
    auto* z = m->mutable_zones(0);
    z->mutable_polygon(2)->set_x(4);
    z->mutable_polygon(2)->set_y(1);
    z->mutable_polygon(3)->set_x(6);
    z->mutable_polygon(3)->set_y(1);
  });
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("self-intersecting"), std::string::npos) << st.error_message();
  st = replace([](v1::SiteMap* m) {  // three points on one line
    auto* z = m->mutable_zones(0);
    z->clear_polygon();
    for (double x : {4.0, 5.0, 6.0}) {
      auto* v = z->add_polygon();
      v->set_x(x);
      v->set_y(0);
    }
  });
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("no area"), std::string::npos) << st.error_message();
  st = replace([](v1::SiteMap* m) {  // two grids of 5.5 M: over the tenant's 2 M tags (and the map's 10 M)
    for (int k = 0; k < 2; ++k) {
      auto* g = m->add_tag_grids();
      g->set_id_prefix("G" + std::to_string(k) + "-");
      g->set_pitch(0.1);
      g->set_rows(2345);
      g->set_cols(2345);
    }
  });
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(st.error_message().find("quota max_map_tags (2000000) exceeded: the map has 10998171 tags"),
            std::string::npos)
      << st.error_message();
  ExpectOthersServed(1, 1.0);
}

TEST_F(HardeningTest, EchoedInputIsTruncatedAndEscaped) {
  v1::EventBatch b;
  b.set_site(Site());
  *b.add_events() = Odo(std::string(100000, 'x') + "\n", 1, 0.1, 0.1);
  v1::IngestAck ack;
  grpc::Status st = Write(b, &ack);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_LT(st.error_message().size(), 1000u) << st.error_message().size();
  EXPECT_EQ(st.error_message().find('\n'), std::string::npos);
  v1::EventBatch n;
  n.set_site(Site());
  *n.add_events() = Odo("agv-1", 1, 0.1, 1e300);
  st = Write(n, &ack);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("odometry.dx: |value| 1e+300 exceeds 10"), std::string::npos)
      << st.error_message();
}

TEST_F(HardeningTest, WatchRateOutsideItsRangeIsRefused) {
  for (double hz : {1e-9, 1e-12, 1e9, -1.0}) {
    grpc::ClientContext c;
    Auth(&c, acme_.read);
    v1::WatchRequest r;
    r.set_site(Site());
    r.set_max_rate_hz(hz);
    auto reader = watch_->Watch(&c, r);
    v1::WatchResponse resp;
    EXPECT_FALSE(reader->Read(&resp));
    grpc::Status st = reader->Finish();
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << hz;
    EXPECT_NE(st.error_message().find("max_rate_hz"), std::string::npos) << st.error_message();
  }
}

// Undecodable bytes used to end the stream with an empty status; the raw method parses them.
TEST_F(HardeningTest, UndecodableWatchRequestIsInvalidArgument) {
  const std::string garbage = "\x0a\xff\xff\xff\xff\x0f";  // field 1 with an impossible length
  grpc::ByteBuffer out;
  grpc::Status st = RawCall("/locd.v1.Watch/Watch", garbage, [&](grpc::ClientContext* c) { Auth(c, acme_.read); }, &out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("locd.v1.WatchRequest"), std::string::npos) << st.error_message();
  EXPECT_EQ(server_->hub().subscriber_count(), 0u);
}

// Unary methods used to answer undecodable bytes with an empty UNIMPLEMENTED.
TEST_F(HardeningTest, UndecodableUnaryRequestsAreInvalidArgumentNamingTheMessage) {
  const std::string garbage = "\x0a\xff\xff\xff\xff\x0f";
  const struct {
    const char* method;
    const char* type;
  } cases[] = {{"/locd.v1.Admin/CreateTenant", "locd.v1.CreateTenantRequest"},
               {"/locd.v1.Admin/SetPose", "locd.v1.SetPoseRequest"},
               {"/locd.v1.Query/GetPose", "locd.v1.GetPoseRequest"},
               {"/locd.v1.Ingest/WriteEvents", "locd.v1.EventBatch"}};
  for (const auto& k : cases) {
    grpc::ByteBuffer out;
    grpc::Status st = RawCall(k.method, garbage, [&](grpc::ClientContext* c) { Auth(c, kGlobalKey); }, &out);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << k.method;
    EXPECT_NE(st.error_message().find(k.type), std::string::npos) << st.error_message();
  }
  EXPECT_EQ(GetPose(Dev("agv-1")).device(), Dev("agv-1"));  // still serving
}

// StreamEvents used to close with OK and silently drop the rest of the stream.
TEST_F(HardeningTest, UndecodableMessageInAnIngestStreamEndsItWithInvalidArgument) {
  grpc::GenericStub stub(channel_);
  grpc::ClientContext ctx;
  Auth(&ctx, acme_.ingest);
  grpc::CompletionQueue cq;
  auto call = stub.PrepareCall(&ctx, "/locd.v1.Ingest/StreamEvents", &cq);
  void* tag;
  bool ok;
  auto next = [&] { EXPECT_TRUE(cq.Next(&tag, &ok)); };
  call->StartCall(reinterpret_cast<void*>(1));
  next();
  v1::EventBatch b;
  b.set_site(Site());
  b.set_flush(true);
  *b.add_events() = testing::Odo("agv-1", 1, 0.1, 0.2);
  grpc::Slice good(b.SerializeAsString()), bad(std::string("\x0a\xff\xff\xff\xff\x0f"));
  grpc::ByteBuffer m1(&good, 1), m2(&bad, 1), in;
  call->Write(m1, reinterpret_cast<void*>(2));
  next();
  call->Write(m2, reinterpret_cast<void*>(3));
  next();
  call->Read(&in, reinterpret_cast<void*>(4));
  next();
  ASSERT_TRUE(ok);  // the ack of the first batch
  std::vector<grpc::Slice> slices;
  ASSERT_TRUE(in.Dump(&slices).ok());
  std::string bytes;
  for (const auto& sl : slices) bytes.append(reinterpret_cast<const char*>(sl.begin()), sl.size());
  v1::IngestAck ack;
  ASSERT_TRUE(ack.ParseFromString(bytes));
  EXPECT_EQ(ack.error_code(), 0) << ack.error_message();
  call->Read(&in, reinterpret_cast<void*>(5));
  next();
  EXPECT_FALSE(ok);  // nothing more
  grpc::Status st;
  call->Finish(&st, reinterpret_cast<void*>(6));
  next();
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("message 2 of the stream"), std::string::npos) << st.error_message();
  EXPECT_NE(st.error_message().find("locd.v1.EventBatch"), std::string::npos) << st.error_message();
  EXPECT_EQ(GetPose(Dev("agv-1")).seq(), 1u);  // the first batch was applied
}

// ---- 4. quotas and fairness -------------------------------------------------------------------

// The watch delivery budget is a quota like the others: default shown, settable, and a stream
// of the tenant still gets the latest pose under a tiny budget.
TEST_F(HardeningTest, WatchDeliveryBudgetIsAQuotaAndTheLatestPoseStillArrives) {
  grpc::ClientContext q;
  Auth(&q, kGlobalKey);
  v1::SetTenantQuotaRequest r;
  r.set_name("tenants/acme");
  r.mutable_quota()->set_max_watch_updates_per_s(2);
  v1::Tenant t;
  ASSERT_TRUE(admin_->SetTenantQuota(&q, r, &t).ok());
  EXPECT_EQ(t.quota().max_watch_updates_per_s(), 2);
  EXPECT_EQ(t.quota().max_watchers(), 100);  // the others keep their defaults
  grpc::ClientContext c;
  Auth(&c, acme_.read);
  c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  v1::WatchRequest w;
  w.set_site(Site());
  w.add_devices("agv-1");
  auto reader = watch_->Watch(&c, w);
  ASSERT_TRUE(WaitFor([&] { return server_->hub().subscriber_count() == 1; }));
  // 50 flushed batches of agv-1: the budget lets about 2 poses a second through; the stream
  // still ends on the last one, flagged as conflated.
  for (int i = 1; i <= 50; ++i) {
    v1::EventBatch b;
    b.set_site(Site());
    b.set_flush(true);
    *b.add_events() = testing::Odo("agv-1", i, 0.01 * i, 0.01);
    v1::IngestAck ack;
    ASSERT_TRUE(Write(b, &ack).ok());
  }
  v1::WatchResponse resp;
  int poses = 0;
  bool conflated = false;
  while (reader->Read(&resp)) {
    ++poses;
    conflated = conflated || resp.conflated();
    if (resp.pose().seq() == 50) break;
  }
  EXPECT_EQ(resp.pose().seq(), 50u);
  EXPECT_LT(poses, 50);
  EXPECT_TRUE(conflated);
  c.TryCancel();
  (void)reader->Finish();
}

TEST_F(HardeningTest, TenantQuotasAreEnforcedNamedAndSettableByTheGlobalAdmin) {
  auto set_quota = [&](const std::function<void(v1::TenantQuota*)>& f, const std::string& key = kGlobalKey) {
    grpc::ClientContext c;
    Auth(&c, key);
    v1::SetTenantQuotaRequest r;
    r.set_name("tenants/acme");
    f(r.mutable_quota());
    v1::Tenant t;
    grpc::Status st = admin_->SetTenantQuota(&c, r, &t);
    return std::make_pair(st, t);
  };
  // Only the global admin may change quotas.
  EXPECT_EQ(set_quota([](v1::TenantQuota* q) { q->set_max_devices(3); }, acme_.admin).first.error_code(),
            grpc::StatusCode::PERMISSION_DENIED);
  auto [st, t] = set_quota([](v1::TenantQuota* q) { q->set_max_devices(4); });
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(t.quota().max_devices(), 4);
  EXPECT_EQ(t.quota().max_sites(), 100);  // the others keep their defaults
  EXPECT_EQ(set_quota([](v1::TenantQuota* q) { q->set_max_sites(-1); }).first.error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  // acme has 3 devices: one more fits, the fifth does not.
  ASSERT_TRUE(CreateDevice("d-4", "test_integrator").ok());
  grpc::Status st5 = CreateDevice("d-5", "test_integrator");
  EXPECT_EQ(st5.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(st5.error_message().find("tenant 'acme': quota max_devices (4) exceeded"), std::string::npos)
      << st5.error_message();
  // Particles and map size are checked before anything is built.
  ASSERT_TRUE(set_quota([](v1::TenantQuota* q) {
                q->set_max_devices(100);
                q->set_max_particles(500);
                q->set_max_map_tags(100);
              }).first.ok());
  grpc::Status pf = CreateDevice("pf-9", "pf", 1000);
  EXPECT_EQ(pf.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(pf.error_message().find("max_particles (500)"), std::string::npos) << pf.error_message();
  // The Wi-Fi particle filter pays the same quota (its cost grows with the particles too).
  grpc::Status pfw = CreateDevice("pfw-9", "pf_wifi", 1000);
  EXPECT_EQ(pfw.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << pfw.error_message();
  EXPECT_NE(pfw.error_message().find("max_particles (500)"), std::string::npos) << pfw.error_message();
  grpc::ClientContext c;
  Auth(&c, acme_.admin);
  v1::ReplaceSiteMapRequest r;
  *r.mutable_map() = TestMap(Site() + "/map");  // 121 tags
  v1::SiteMap out;
  grpc::Status map = admin_->ReplaceSiteMap(&c, r, &out);
  EXPECT_EQ(map.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(map.error_message().find("max_map_tags (100)"), std::string::npos) << map.error_message();
  // Ingest rate: 50 events per second, a batch of 60 is refused; another tenant is not affected.
  TenantKeys other;
  ProvisionTenant("other", &other);
  ASSERT_TRUE(set_quota([](v1::TenantQuota* q) { q->set_max_ingest_events_per_s(50); }).first.ok());
  v1::EventBatch b;
  b.set_site(Site());
  for (int i = 1; i <= 60; ++i) *b.add_events() = Odo("agv-1", i, 0.01 * i, 0.01);
  v1::IngestAck ack;
  grpc::Status rate = Write(b, &ack);
  EXPECT_EQ(rate.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(rate.error_message().find("max_ingest_events_per_s (50)"), std::string::npos) << rate.error_message();
  v1::EventBatch ob = b;
  ob.set_site(Site("other"));
  EXPECT_TRUE(Write(ob, &ack, other.ingest).ok());
  // Quotas survive in the catalog: GetTenant shows them.
  grpc::ClientContext g;
  Auth(&g, kGlobalKey);
  v1::GetTenantRequest gr;
  gr.set_name("tenants/acme");
  v1::Tenant got;
  ASSERT_TRUE(admin_->GetTenant(&g, gr, &got).ok());
  EXPECT_EQ(got.quota().max_ingest_events_per_s(), 50);
}

// A radio map's survey readings are a tenant's quota (max_radio_map_readings), checked before
// the map is built, for ReplaceSiteMap and for CalibrateRssi's apply alike; the refused map
// leaves the site's map as it was.
TEST_F(HardeningTest, RadioMapReadingsAreATenantQuota) {
  auto set_quota = [&](int64_t readings) {
    grpc::ClientContext c;
    Auth(&c, kGlobalKey);
    v1::SetTenantQuotaRequest r;
    r.set_name("tenants/acme");
    r.mutable_quota()->set_max_radio_map_readings(readings);
    v1::Tenant t;
    grpc::Status st = admin_->SetTenantQuota(&c, r, &t);
    EXPECT_TRUE(st.ok()) << st.error_message();
    EXPECT_EQ(t.quota().max_radio_map_readings(), readings);
  };
  // 2 x 3 nodes at pitch 2 m, each with the 3 APs: 18 readings.
  v1::SiteMap m = TestMap(Site() + "/map");
  m.mutable_radio_map()->set_pitch(2.0);
  for (int a = 0; a < 2; ++a)
    for (int b = 0; b < 3; ++b) {
      auto* n = m.mutable_radio_map()->add_nodes();
      n->set_x(2.0 + 2.0 * a);
      n->set_y(2.0 * b);
      for (int i = 1; i <= 3; ++i) {
        auto* rd = n->add_readings();
        rd->set_ap_id("ap" + std::to_string(i));
        rd->set_mean_dbm(-50 - 3 * a - b - i);
        rd->set_variance_db2(4);
        rd->set_count(5);
      }
    }
  auto replace = [&](v1::SiteMap* out) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::ReplaceSiteMapRequest r;
    *r.mutable_map() = m;
    return admin_->ReplaceSiteMap(&c, r, out);
  };
  auto revision = [&] {
    const v1::SiteMap out = GetSiteMap();
    return std::make_pair(out.revision(), out.has_radio_map());
  };
  const auto before = revision();
  set_quota(17);
  v1::SiteMap out;
  grpc::Status st = replace(&out);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << st.error_message();
  EXPECT_NE(st.error_message().find("tenant 'acme': quota max_radio_map_readings (17) exceeded: the radio map has 18 readings"),
            std::string::npos)
      << st.error_message();
  EXPECT_EQ(revision(), before);
  // CalibrateRssi building a radio map from survey samples pays the same quota.
  {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::CalibrateRssiRequest req;
    req.set_site(Site());
    req.set_apply(true);
    req.set_radio_map_pitch(2.0);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        for (int i = 0; i < 3; ++i) {
          auto* s = req.add_samples();
          s->set_x(1.0 + 2.0 * a);
          s->set_y(1.0 + 2.0 * b);
          s->set_ap_id("ap" + std::to_string(i + 1));
          s->set_rssi_dbm(-45 - 2.0 * a - 3.0 * b - i);
        }
    v1::CalibrateRssiResponse resp;
    grpc::Status cal = admin_->CalibrateRssi(&c, req, &resp);  // 9 nodes x 3 APs = 27 readings
    EXPECT_EQ(cal.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << cal.error_message();
    EXPECT_NE(cal.error_message().find("max_radio_map_readings (17)"), std::string::npos) << cal.error_message();
  }
  EXPECT_EQ(revision(), before);
  set_quota(18);
  st = replace(&out);
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(out.radio_map().nodes_size(), 6);
  EXPECT_EQ(revision(), std::make_pair(before.first + 1, true));
}

// A count-then-commit quota checked under a per-site lock let creations in two sites of one
// tenant both pass. A tenant's own admin calls run one at a time (FairExecutor), but the global
// admin's run beside them: half the creating threads use the global key. Now the tenant's
// admission lock spans the check and the commit.
// A tenant's reads take at most max_query_cpu_ms_per_s of CPU: beyond it its Query calls are
// refused naming the quota, until the budget has refilled; another tenant and the global admin
// read on (a flood of one tenant's costly reads cannot take the daemon's CPU from the others).
TEST_F(HardeningTest, QueryCpuQuotaRefusesOneTenantsReadsAndNotTheOthers) {
  {
    grpc::ClientContext c;
    Auth(&c, kGlobalKey);
    v1::SetTenantQuotaRequest r;
    r.set_name("tenants/acme");
    r.mutable_quota()->set_max_query_cpu_ms_per_s(1);  // 1 ms of CPU per second
    v1::Tenant t;
    ASSERT_TRUE(admin_->SetTenantQuota(&c, r, &t).ok());
    EXPECT_EQ(t.quota().max_query_cpu_ms_per_s(), 1);
    EXPECT_EQ(t.quota().max_devices(), 10'000);
  }
  TenantKeys beta;
  ProvisionTenant("beta", &beta);
  auto list = [&](const std::string& tenant, const std::string& key) {
    grpc::ClientContext c;
    Auth(&c, key);
    v1::ListPosesRequest r;
    r.set_site(Site(tenant));
    v1::ListPosesResponse resp;
    return query_->ListPoses(&c, r, &resp);
  };
  grpc::Status refused;
  for (int i = 0; i < 100'000 && refused.ok(); ++i) refused = list("acme", acme_.read);
  ASSERT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << refused.error_message();
  EXPECT_NE(refused.error_message().find("tenant 'acme': quota max_query_cpu_ms_per_s (1) exceeded"),
            std::string::npos)
      << refused.error_message();
  EXPECT_NE(refused.error_message().find("retry in"), std::string::npos) << refused.error_message();
  // While acme is refused, beta and the global admin are served.
  for (int i = 0; i < 20; ++i) {
    EXPECT_TRUE(list("beta", beta.read).ok());
    EXPECT_TRUE(list("acme", kGlobalKey).ok());
  }
  // The budget refills: acme reads again.
  EXPECT_TRUE(WaitFor([&] { return list("acme", acme_.read).ok(); }, std::chrono::seconds(10)));
}

TEST_F(HardeningTest, ConcurrentCreatesInSeveralSitesCannotExceedTheDeviceQuota) {
  constexpr int kSites = 4, kPerSite = 12, kMax = 20;
  for (int s = 1; s < kSites; ++s) {
    grpc::ClientContext c;
    Auth(&c, acme_.admin);
    v1::CreateSiteRequest cs;
    cs.set_parent("tenants/acme");
    cs.set_site_id("s" + std::to_string(s));
    *cs.mutable_map() = TestMap("tenants/acme/sites/s" + std::to_string(s) + "/map");
    v1::Site site;
    ASSERT_TRUE(admin_->CreateSite(&c, cs, &site).ok());
  }
  {
    grpc::ClientContext c;
    Auth(&c, kGlobalKey);
    v1::SetTenantQuotaRequest r;
    r.set_name("tenants/acme");
    r.mutable_quota()->set_max_devices(kMax);
    v1::Tenant t;
    ASSERT_TRUE(admin_->SetTenantQuota(&c, r, &t).ok());
  }
  std::atomic<int> created{0}, refused{0}, other{0};
  std::vector<std::thread> threads;
  for (int s = 0; s < kSites; ++s)
    threads.emplace_back([&, s] {
      const std::string parent = s == 0 ? Site() : "tenants/acme/sites/s" + std::to_string(s);
      for (int i = 0; i < kPerSite; ++i) {
        grpc::ClientContext c;
        Auth(&c, s % 2 ? kGlobalKey : acme_.admin);
        v1::CreateDeviceRequest cd;
        cd.set_parent(parent);
        cd.set_device_id("race-" + std::to_string(i));
        cd.mutable_device()->set_kind(v1::DEVICE_KIND_VEHICLE);
        cd.mutable_device()->mutable_filter()->set_kind("cekf");
        v1::Device d;
        grpc::Status st = admin_->CreateDevice(&c, cd, &d);
        (st.ok() ? created : st.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED ? refused : other)++;
      }
    });
  for (auto& t : threads) t.join();
  // acme had 3 devices: exactly kMax - 3 more fit, whatever the interleaving.
  EXPECT_EQ(other.load(), 0);
  EXPECT_EQ(created.load(), kMax - 3);
  EXPECT_EQ(refused.load(), kSites * kPerSite - (kMax - 3));
  int64_t listed = 0;
  for (int s = 0; s < kSites; ++s) {
    grpc::ClientContext c;
    Auth(&c, acme_.read);
    v1::ListDevicesRequest r;
    r.set_parent(s == 0 ? Site() : "tenants/acme/sites/s" + std::to_string(s));
    r.set_page_size(1000);
    v1::ListDevicesResponse resp;
    ASSERT_TRUE(admin_->ListDevices(&c, r, &resp).ok());
    listed += resp.devices_size();
  }
  EXPECT_EQ(listed, kMax);
}

TEST_F(HardeningTest, WatchersAreCountedPerTenant) {
  grpc::ClientContext q;
  Auth(&q, kGlobalKey);
  v1::SetTenantQuotaRequest r;
  r.set_name("tenants/acme");
  r.mutable_quota()->set_max_watchers(1);
  v1::Tenant t;
  ASSERT_TRUE(admin_->SetTenantQuota(&q, r, &t).ok());
  grpc::ClientContext c1;
  Auth(&c1, acme_.read);
  v1::WatchRequest w;
  w.set_site(Site());
  w.set_send_initial(true);
  auto first = watch_->Watch(&c1, w);
  v1::WatchResponse resp;
  ASSERT_TRUE(first->Read(&resp));  // the first stream is open
  grpc::ClientContext c2;
  Auth(&c2, acme_.read);
  auto second = watch_->Watch(&c2, w);
  EXPECT_FALSE(second->Read(&resp));
  grpc::Status st = second->Finish();
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(st.error_message().find("max_watchers (1)"), std::string::npos) << st.error_message();
  c1.TryCancel();
  (void)first->Finish();
  // The slot is free again once the first stream ended.
  EXPECT_TRUE(WaitFor([&] {
    grpc::ClientContext c3;
    Auth(&c3, acme_.read);
    auto third = watch_->Watch(&c3, w);
    v1::WatchResponse x;
    const bool ok = third->Read(&x);
    c3.TryCancel();
    (void)third->Finish();
    return ok;
  }));
}

class InsecureDevTest : public ServerTest {
 protected:
  void Configure(server::ServerOptions* o) override { o->insecure_dev = true; }
};

TEST_F(InsecureDevTest, EmptyAuthorizationValueIsABadKeyNotTheGlobalAdmin) {
  grpc::ClientContext c;
  c.AddMetadata("authorization", "");
  v1::ListTenantsRequest r;
  v1::ListTenantsResponse resp;
  grpc::Status st = admin_->ListTenants(&c, r, &resp);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_NE(st.error_message().find("empty"), std::string::npos) << st.error_message();
  grpc::ClientContext none;  // no header at all: the documented insecure-dev global admin
  EXPECT_TRUE(admin_->ListTenants(&none, r, &resp).ok());
}

int Parse(std::vector<std::string> args, std::string* message) {
  std::vector<char*> argv;
  static std::string prog = "locd";
  argv.push_back(prog.data());
  for (auto& a : args) argv.push_back(a.data());
  server::LocdConfig cfg;
  return server::ParseConfig(static_cast<int>(argv.size()), argv.data(), {}, &cfg, message);
}

TEST(HardeningConfigTest, InsecureDevAndPlaintextOnlyOnLoopbackUnlessAllowed) {
  std::string m;
  EXPECT_EQ(Parse({"--insecure-dev", "--listen", "0.0.0.0:50051"}, &m), 2);
  EXPECT_NE(m.find("--insecure-dev"), std::string::npos) << m;
  EXPECT_EQ(Parse({"--insecure-dev", "--listen", "[::]:50051"}, &m), 2);
  EXPECT_EQ(Parse({"--insecure-dev", "--listen", "[::1]:50051"}, &m), -1) << m;
  EXPECT_EQ(Parse({"--insecure-dev"}, &m), -1) << m;  // the default listen is loopback
  EXPECT_EQ(Parse({"--admin-key", "0123456789abcdef0123", "--listen", "0.0.0.0:50051"}, &m), 2);
  EXPECT_NE(m.find("--allow-plaintext"), std::string::npos) << m;
  EXPECT_EQ(Parse({"--admin-key", "0123456789abcdef0123", "--listen", "0.0.0.0:50051", "--allow-plaintext"}, &m), -1)
      << m;
}

TEST(HardeningConfigTest, StallExitComesAfterTheStallBudgetOrIsOff) {
  std::string m;
  EXPECT_EQ(Parse({"--insecure-dev", "--stall-budget-ms", "5000", "--stall-exit-ms", "4000"}, &m), 2);
  EXPECT_NE(m.find("--stall-exit-ms (4000) must be 0 or more than --stall-budget-ms (5000)"), std::string::npos) << m;
  EXPECT_EQ(Parse({"--insecure-dev", "--stall-exit-ms", "0"}, &m), -1) << m;
  EXPECT_EQ(Parse({"--insecure-dev", "--stall-budget-ms", "300", "--stall-exit-ms", "1000"}, &m), -1) << m;
  server::LocdConfig cfg;
  const char* argv[] = {"locd", "--insecure-dev"};
  ASSERT_EQ(server::ParseConfig(2, argv, {}, &cfg, &m), -1) << m;
  EXPECT_EQ(cfg.server.engine.stall_exit, std::chrono::milliseconds(60000));  // the documented default
  // A long stall budget alone is no configuration error: the default exit follows it (twice the budget).
  const char* long_budget[] = {"locd", "--insecure-dev", "--stall-budget-ms", "90000"};
  ASSERT_EQ(server::ParseConfig(4, long_budget, {}, &cfg, &m), -1) << m;
  EXPECT_EQ(cfg.server.engine.stall_exit, std::chrono::milliseconds(180000));
  const char* longest[] = {"locd", "--insecure-dev", "--stall-budget-ms", "600000"};
  ASSERT_EQ(server::ParseConfig(4, longest, {}, &cfg, &m), -1) << m;
  EXPECT_EQ(cfg.server.engine.stall_exit, std::chrono::milliseconds(1200000));
  // ... but a value given explicitly is checked as given.
  EXPECT_EQ(Parse({"--insecure-dev", "--stall-budget-ms", "90000", "--stall-exit-ms", "60000"}, &m), 2);
}

TEST(HardeningConfigTest, PemFilesMustBeReadableAndPem) {
  std::string m;
  EXPECT_EQ(Parse({"--insecure-dev", "--webhook-ca-file", "/nonexistent/ca.pem"}, &m), 2);
  EXPECT_NE(m.find("--webhook-ca-file: cannot open '/nonexistent/ca.pem'"), std::string::npos) << m;
  const std::string not_pem = ::testing::TempDir() + "/locd_not_a_ca.pem";
  { std::ofstream(not_pem) << "hello\n"; }
  EXPECT_EQ(Parse({"--insecure-dev", "--webhook-ca-file", not_pem}, &m), 2);
  EXPECT_NE(m.find("--webhook-ca-file '" + not_pem + "': no PEM certificate"), std::string::npos) << m;
  // One PEM check for every PEM flag (config.cc ReadPem; --tls-client-ca had none before).
  EXPECT_EQ(Parse({"--insecure-dev", "--tls-cert", not_pem, "--tls-key", not_pem}, &m), 2);
  EXPECT_NE(m.find("--tls-cert '" + not_pem + "': no PEM certificate"), std::string::npos) << m;
  std::remove(not_pem.c_str());
}

// ---- a worker stuck outside the work budget: marked, and skipped by the next start ----------

class StuckEventTest : public HardeningTest {
 protected:
  void Configure(server::ServerOptions* o) override {
    HardeningTest::Configure(o);
    std::filesystem::remove_all(dir_);
    o->data_dir = dir_;
    o->engine.stall_budget = std::chrono::milliseconds(300);
    o->engine.snapshot_interval = std::chrono::milliseconds(0);
  }
  std::string FilterFor(const std::string&) override { return "test_slow"; }  // snapshots supported
  void TearDown() override {
    HardeningTest::TearDown();
    std::filesystem::remove_all(dir_);
    std::filesystem::remove_all(copy_parent_);
  }
  server::ServerOptions On(const std::string& dir) const {
    server::ServerOptions o = options_;
    o.data_dir = dir;
    return o;
  }
  static std::string Temp(const std::string& name) {
    return (std::filesystem::temp_directory_path() / ("locd_" + std::to_string(getpid()) + "_" + name)).string();
  }
  // Sends `events` of acme's hall as one flushed batch, on another thread.
  std::future<grpc::Status> SendAsync(std::vector<v1::Event> events) {
    v1::EventBatch b;
    b.set_site(Site());
    for (auto& e : events) *b.add_events() = std::move(e);
    b.set_flush(true);
    return std::async(std::launch::async, [this, b] {
      v1::IngestAck ack;
      return Write(b, &ack);
    });
  }
  // A fresh path for a Backup that stands for a crash image.
  std::string CrashCopyPath(const std::string& name) {
    std::filesystem::remove_all(copy_parent_);
    std::filesystem::create_directories(copy_parent_);
    return copy_parent_ + "/" + name;
  }
  const std::string dir_ = Temp("stuck_event.data");
  const std::string copy_parent_ = Temp("stuck_event.backup");
};

TEST_F(StuckEventTest, AnEventThatStalledAWorkerIsSkippedAtTheNextStartAndItsDeviceQuarantined) {
  const std::string copy = CrashCopyPath("crash");
  // One batch: agv-2, then agv-1's poison (3 s in a loop the work budget does not see), agv-2.
  auto sent = SendAsync({Odo("agv-2", 1, 0.1, 0.1), Odo("agv-1", 1, 0.1, SlowEstimator::kPoisonDx),
                         Odo("agv-2", 2, 0.2, 0.1)});
  // The watchdog reports the stall and marks the event; a crash now (the Backup copy of this
  // moment is what kill -9 would leave: the logged batch and the mark) ...
  ASSERT_TRUE(WaitFor([&] { return server_->engine().stalls_total() >= 1; }, seconds(10)));
  ASSERT_TRUE(server_->Backup(copy).ok());
  ASSERT_TRUE(sent.get().ok());  // the task returned after 3 s: the live daemon applied everything
  EXPECT_EQ(GetPose(Dev("agv-1")).x(), SlowEstimator::kPoisonDx);

  // ... restarts without stalling again: agv-1's part of the record skipped, agv-1 quarantined
  // naming the record, agv-2's events (before and after it in the batch) applied.
  const auto t0 = std::chrono::steady_clock::now();
  StartServer(On(copy));
  const double start_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(start_s, 2.5) << "recovery ran the stalling event again";
  EXPECT_EQ(server_->recovery().stuck_skipped, 1u);
  ASSERT_TRUE(WaitFor([&] { return Stats(Dev("agv-2")).applied_seq() == 2; }));
  v1::Pose p = GetPose(Dev("agv-1"));
  EXPECT_EQ(p.status(), v1::TRACK_STATUS_DIVERGED);
  EXPECT_NE(p.reason().find("quarantined"), std::string::npos) << p.reason();
  EXPECT_NE(p.reason().find("log record"), std::string::npos) << p.reason();
  EXPECT_EQ(p.x(), 0.0);
  v1::EventBatch next;
  next.set_site(Site());
  *next.add_events() = Odo("agv-1", 2, 0.3, 0.1);
  v1::IngestAck ack;
  grpc::Status st = Write(next, &ack);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << st.error_message();
  ASSERT_TRUE(Reset("agv-1").ok());  // releases it
  st = Write(next, &ack);
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(ack.accepted(), 1u);

  // The live data dir: the task had returned, so its mark was removed and a restart replays the
  // event like any other (no skip, no quarantine).
  StartServer(On(dir_));
  EXPECT_EQ(server_->recovery().stuck_skipped, 0u);
  EXPECT_EQ(GetPose(Dev("agv-1")).x(), SlowEstimator::kPoisonDx);
  EXPECT_EQ(GetPose(Dev("agv-1")).status(), v1::TRACK_STATUS_TRACKING);
}

TEST_F(StuckEventTest, TheMarkMovesWithATaskThatStallsOnASecondDevice) {
  const std::string copy = CrashCopyPath("second");
  // One record, one worker: agv-1's poison (3 s), then agv-2's (3 s) in the same task.
  auto sent = SendAsync({Odo("agv-1", 1, 0.1, SlowEstimator::kPoisonDx), Odo("agv-2", 1, 0.1, SlowEstimator::kPoisonDx)});
  // Into agv-2's stall (agv-1's update has returned): the crash image of that moment.
  std::this_thread::sleep_for(milliseconds(SlowEstimator::kSlowMs + 800));
  ASSERT_EQ(server_->engine().stalled_shards(), 1);
  ASSERT_TRUE(server_->Backup(copy).ok());
  ASSERT_TRUE(sent.get().ok());
  // The restart skips agv-2's part only: agv-1's event, which had been applied, replays.
  StartServer(On(copy));
  EXPECT_EQ(server_->recovery().stuck_skipped, 1u);
  EXPECT_EQ(GetPose(Dev("agv-1")).x(), SlowEstimator::kPoisonDx);
  EXPECT_EQ(GetPose(Dev("agv-1")).status(), v1::TRACK_STATUS_TRACKING);
  EXPECT_NE(GetPose(Dev("agv-2")).reason().find("quarantined"), std::string::npos) << GetPose(Dev("agv-2")).reason();
}

// --stall-exit-ms: a worker stuck that long ends the process (here: the hook that replaces
// std::_Exit records it) once the event is marked; the restart serves the worker's other devices.
class StuckExitTest : public StuckEventTest {
 protected:
  void Configure(server::ServerOptions* o) override {
    StuckEventTest::Configure(o);
    o->engine.stall_exit = milliseconds(1000);
    o->http_listen = "127.0.0.1:0";
    o->on_stall_exit = [this](const std::string& why) {
      std::lock_guard<std::mutex> l(exit_mu_);
      exits_.push_back(why);
      exit_at_ = std::chrono::steady_clock::now();
    };
  }
  size_t Exits() {
    std::lock_guard<std::mutex> l(exit_mu_);
    return exits_.size();
  }
  // The value of the /metrics sample `name` whose labels contain `labels` (NaN if absent).
  double Metric(const std::string& name, const std::string& labels = "") {
    httplib::Client cli("127.0.0.1", server_->http_port());
    cli.set_read_timeout(10, 0);
    auto r = cli.Get("/metrics");
    if (!r || r->status != 200) return std::nan("");
    std::istringstream in(r->body);
    for (std::string line; std::getline(in, line);) {
      if (line.rfind(name + " ", 0) != 0 && line.rfind(name + "{", 0) != 0) continue;
      if (!labels.empty() && line.find(labels) == std::string::npos) continue;
      return std::stod(line.substr(line.rfind(' ') + 1));
    }
    return std::nan("");
  }
  std::mutex exit_mu_;
  std::vector<std::string> exits_;
  std::chrono::steady_clock::time_point exit_at_;
};

TEST_F(StuckExitTest, AWorkerStuckBeyondTheExitBudgetEndsTheProcessAndTheRestartServesItsOtherDevices) {
  const std::string copy = CrashCopyPath("exit");
  EXPECT_EQ(Metric("locd_workers_stalled"), 0.0);
  EXPECT_EQ(Metric("locd_worker_stalls_total"), 0.0);
  // agv-1's poison holds the only worker 3 s; agv-2's event, logged behind it, waits.
  const auto t0 = std::chrono::steady_clock::now();
  auto poison = SendAsync({Odo("agv-1", 1, 0.1, SlowEstimator::kPoisonDx)});
  ASSERT_TRUE(WaitFor([&] { return server_->engine().stalls_total() >= 1; }, seconds(10)));
  auto waiting = SendAsync({Odo("agv-2", 1, 0.1, 0.1)});
  // Stalled: reported in /metrics at once; the process is ended at the exit budget, not before
  // and only once, before the task returns.
  EXPECT_EQ(Metric("locd_workers_stalled"), 1.0);
  EXPECT_EQ(Metric("locd_worker_stalls_total"), 1.0);
  ASSERT_TRUE(WaitFor([&] { return Exits() >= 1; }, seconds(10)));
  {
    std::lock_guard<std::mutex> l(exit_mu_);
    const double exit_s = std::chrono::duration<double>(exit_at_ - t0).count();
    EXPECT_GE(exit_s, 1.0);
    EXPECT_LT(exit_s, 2.9) << "the hook ran after the poison returned";
    EXPECT_NE(exits_[0].find("device '" + Dev("agv-1") + "'"), std::string::npos) << exits_[0];
    EXPECT_NE(exits_[0].find("log record"), std::string::npos) << exits_[0];
  }
  // What std::_Exit leaves: every logged record (agv-2's event too) and the mark.
  ASSERT_TRUE(server_->Backup(copy).ok());
  ASSERT_TRUE(poison.get().ok());
  ASSERT_TRUE(waiting.get().ok());
  EXPECT_EQ(Exits(), 1u);

  // The supervisor's restart: agv-1 quarantined, agv-2 (same worker) served, nothing stalls.
  StartServer(On(copy));
  EXPECT_EQ(server_->recovery().stuck_skipped, 1u);
  ASSERT_TRUE(WaitFor([&] { return Stats(Dev("agv-2")).applied_seq() == 1; }));
  EXPECT_EQ(GetPose(Dev("agv-2")).x(), 0.1);
  EXPECT_NE(GetPose(Dev("agv-1")).reason().find("quarantined"), std::string::npos);
  EXPECT_EQ(Metric("locd_devices_quarantined", "tenant=\"acme\""), 1.0);
  EXPECT_EQ(Metric("locd_workers_stalled"), 0.0);
  EXPECT_EQ(Exits(), 1u);
}

// The same without the hook: the real std::_Exit(70), in a child process (a gtest death test,
// "threadsafe": the child re-runs this test on a data dir the parent names), and the parent's
// restart on what the child left.
class StuckExitDeathTest : public StuckEventTest {
 protected:
  void Configure(server::ServerOptions* o) override {
    StuckEventTest::Configure(o);
    o->engine.stall_exit = milliseconds(1000);
    if (const char* d = std::getenv(kDirEnv)) {  // the child: the parent's directory
      o->data_dir = d;
      std::filesystem::remove_all(d);
    }
  }
  static constexpr const char* kDirEnv = "LOCD_TEST_STALL_EXIT_DIR";
};

TEST_F(StuckExitDeathTest, TheDaemonExitsWithCode70AndItsRestartQuarantinesTheStuckDevice) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const std::string dir = Temp("stall_exit_child.data");
  if (std::getenv(kDirEnv) == nullptr) std::filesystem::remove_all(dir);
  ::setenv(kDirEnv, dir.c_str(), 1);
  EXPECT_EXIT(
      {
        auto a = SendAsync({Odo("agv-1", 1, 0.1, SlowEstimator::kPoisonDx)});
        std::this_thread::sleep_for(milliseconds(400));  // the poison first (one worker)
        auto b = SendAsync({Odo("agv-2", 1, 0.1, 0.1)});
        std::this_thread::sleep_for(seconds(20));  // the watchdog ends the process long before
        std::_Exit(0);
      },
      ::testing::ExitedWithCode(server::kExitStalled), "");
  ::unsetenv(kDirEnv);
  // The supervisor's restart (keys are the child's: read with the global admin).
  StartServer(On(dir));
  EXPECT_EQ(server_->recovery().stuck_skipped, 1u);
  ASSERT_TRUE(WaitFor([&] { return Stats(Dev("agv-2"), kGlobalKey).applied_seq() == 1; }));
  const v1::Pose p = GetPose(Dev("agv-1"), kGlobalKey);
  EXPECT_EQ(p.status(), v1::TRACK_STATUS_DIVERGED);
  EXPECT_NE(p.reason().find("quarantined"), std::string::npos) << p.reason();
  server_->Shutdown();
  server_.reset();
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace locd::testing
