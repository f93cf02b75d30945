// Ingest over real gRPC: dedupe by seq, acks, reorder window, the bad-request table.
#include <cmath>
#include <limits>

#include "proto/convert/convert.h"
#include "tests/server/test_server.h"

namespace locd::testing {
namespace {

class IngestTest : public ServerTest {};

v1::EventBatch Batch(const std::string& site, std::initializer_list<v1::Event> events, bool flush = false) {
  v1::EventBatch b;
  b.set_site(site);
  for (const auto& e : events) *b.add_events() = e;
  b.set_flush(flush);
  return b;
}

// Odometry 1..n for `device`, 10 ms apart, dx = 0.1 each.
v1::EventBatch Straight(const std::string& site, const std::string& device, uint64_t first, uint64_t last,
                        bool flush = true) {
  v1::EventBatch b;
  b.set_site(site);
  for (uint64_t s = first; s <= last; ++s) *b.add_events() = Odo(device, s, 0.01 * static_cast<double>(s), 0.1);
  b.set_flush(flush);
  return b;
}

TEST_F(IngestTest, ResentBatchIsNotAppliedTwiceAndAcksReportSeq) {
  v1::IngestAck ack;
  ASSERT_TRUE(Write(Straight(Site(), "agv-1", 1, 10), &ack).ok());
  ASSERT_EQ(ack.devices_size(), 1);
  EXPECT_EQ(ack.devices(0).device(), "agv-1");
  EXPECT_EQ(ack.devices(0).accepted_seq(), 10u);
  EXPECT_EQ(ack.devices(0).applied_seq(), 10u);
  EXPECT_EQ(ack.accepted(), 10u);
  EXPECT_EQ(ack.duplicates(), 0u);
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 1.0, 1e-9);

  // The same batch again: all duplicates, pose unchanged.
  ASSERT_TRUE(Write(Straight(Site(), "agv-1", 1, 10), &ack).ok());
  EXPECT_EQ(ack.accepted(), 0u);
  EXPECT_EQ(ack.duplicates(), 10u);
  EXPECT_EQ(ack.devices(0).accepted_seq(), 10u);
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 1.0, 1e-9);

  // Overlapping resend 6..15: only 11..15 are new.
  ASSERT_TRUE(Write(Straight(Site(), "agv-1", 6, 15), &ack).ok());
  EXPECT_EQ(ack.accepted(), 5u);
  EXPECT_EQ(ack.duplicates(), 5u);
  EXPECT_EQ(ack.devices(0).accepted_seq(), 15u);
  EXPECT_EQ(ack.devices(0).applied_seq(), 15u);
  const v1::Pose p = GetPose(Dev("agv-1"));
  EXPECT_NEAR(p.x(), 1.5, 1e-9);
  EXPECT_EQ(p.seq(), 15u);
  const v1::DeviceStats s = Stats(Dev("agv-1"));
  EXPECT_EQ(s.events_applied(), 15u);
  EXPECT_EQ(s.duplicates_dropped(), 15u);
}

TEST_F(IngestTest, StreamAcksEveryBatchInOrderAndResendIsDropped) {
  grpc::ClientContext c;
  Auth(&c, acme_.ingest);
  auto stream = ingest_->StreamEvents(&c);
  // 20 batches of 5 events for two devices multiplexed in each batch.
  for (uint64_t b = 0; b < 20; ++b) {
    v1::EventBatch batch;
    batch.set_site(Site());
    batch.set_batch_id(b + 100);
    for (uint64_t k = 1; k <= 5; ++k) {
      const uint64_t seq = b * 5 + k;
      *batch.add_events() = Odo("agv-1", seq, 0.01 * static_cast<double>(seq), 0.1);
      *batch.add_events() = Odo("agv-2", seq, 0.01 * static_cast<double>(seq), 0.2);
    }
    ASSERT_TRUE(stream->Write(batch));
  }
  // Resend the last two batches (a reconnecting gateway would) with flush.
  for (uint64_t b = 18; b < 20; ++b) {
    v1::EventBatch batch;
    batch.set_site(Site());
    batch.set_batch_id(b + 1000);
    batch.set_flush(b == 19);
    for (uint64_t k = 1; k <= 5; ++k) {
      const uint64_t seq = b * 5 + k;
      *batch.add_events() = Odo("agv-1", seq, 0.01 * static_cast<double>(seq), 0.1);
      *batch.add_events() = Odo("agv-2", seq, 0.01 * static_cast<double>(seq), 0.2);
    }
    ASSERT_TRUE(stream->Write(batch));
  }
  stream->WritesDone();
  std::vector<v1::IngestAck> acks;
  v1::IngestAck ack;
  while (stream->Read(&ack)) acks.push_back(ack);
  grpc::Status st = stream->Finish();
  ASSERT_TRUE(st.ok()) << st.error_message();
  ASSERT_EQ(acks.size(), 22u);
  for (uint64_t b = 0; b < 20; ++b) {
    EXPECT_EQ(acks[b].batch_id(), b + 100);
    EXPECT_EQ(acks[b].error_code(), 0);
    EXPECT_EQ(acks[b].accepted(), 10u);
    ASSERT_EQ(acks[b].devices_size(), 2);
    EXPECT_EQ(acks[b].devices(0).device(), "agv-1");
    EXPECT_EQ(acks[b].devices(0).accepted_seq(), (b + 1) * 5);
    EXPECT_LE(acks[b].devices(0).applied_seq(), acks[b].devices(0).accepted_seq());
  }
  EXPECT_EQ(acks[20].duplicates(), 10u);
  EXPECT_EQ(acks[21].duplicates(), 10u);
  EXPECT_EQ(acks[21].devices(0).applied_seq(), 100u);
  EXPECT_EQ(acks[21].devices(1).applied_seq(), 100u);
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 10.0, 1e-9);
  EXPECT_NEAR(GetPose(Dev("agv-2")).x(), 20.0, 1e-9);
}

TEST_F(IngestTest, OutOfOrderWithinWindowIsAppliedInTimeOrder) {
  // A turn by pi/2 at t = 0.02 then a step of 1 m at t = 0.03 ends at (0, 1); applied in
  // arrival order (step first) it would end at (1, 0).
  v1::IngestAck ack;
  ASSERT_TRUE(Write(Batch(Site(), {Odo("agv-1", 1, 0.01, 0.0), Odo("agv-1", 2, 0.03, 1.0),
                                   Odo("agv-1", 3, 0.02, 0.0, M_PI / 2)}, true),
                    &ack)
                  .ok());
  EXPECT_EQ(ack.accepted(), 3u);
  EXPECT_EQ(ack.rejected_count(), 0u);
  const v1::Pose p = GetPose(Dev("agv-1"));
  EXPECT_NEAR(p.x(), 0.0, 1e-9);
  EXPECT_NEAR(p.y(), 1.0, 1e-9);
}

TEST_F(IngestTest, BufferedEventsAreAppliedAfterIdleFlush) {
  v1::IngestAck ack;
  ASSERT_TRUE(Write(Straight(Site(), "agv-1", 1, 10, /*flush=*/false), &ack).ok());
  // 50 ms window over 10 ms steps: the newest events are still buffered.
  EXPECT_EQ(ack.devices(0).accepted_seq(), 10u);
  EXPECT_LT(ack.devices(0).applied_seq(), 10u);
  EXPECT_GT(ack.devices(0).buffered(), 0u);
  EXPECT_TRUE(WaitFor([&] { return GetPose(Dev("agv-1")).seq() == 10u; }));
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 1.0, 1e-9);
}

// --- the bad-request table ---------------------------------------------------------------

struct BadCase {
  std::string name;
  std::function<v1::EventBatch()> batch;
  grpc::StatusCode code;
  std::vector<std::string> message_contains;
};

TEST_F(IngestTest, BadRequestsGetClearStatusesAndLeavePoseUnchanged) {
  // A known state: agv-1 at x = 1.0 after seq 1..10 (t up to 0.1 s).
  v1::IngestAck ack;
  ASSERT_TRUE(Write(Straight(Site(), "agv-1", 1, 10), &ack).ok());
  const v1::Pose before = GetPose(Dev("agv-1"));
  ASSERT_NEAR(before.x(), 1.0, 1e-9);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();

  std::vector<BadCase> cases = {
      {"NaN odometry", [&] { return Batch(Site(), {Odo("agv-1", 11, 0.11, nan)}); },
       grpc::StatusCode::INVALID_ARGUMENT, {"odometry.dx", "agv-1", "seq 11", "not finite"}},
      {"Inf heading", [&] { return Batch(Site(), {Odo("agv-1", 11, 0.11, 0.1, inf)}); },
       grpc::StatusCode::INVALID_ARGUMENT, {"odometry.dtheta", "agv-1"}},
      {"NaN after a good event (all or nothing)",
       [&] { return Batch(Site(), {Odo("agv-1", 11, 0.11, 0.1), Odo("agv-1", 12, 0.12, nan)}); },
       grpc::StatusCode::INVALID_ARGUMENT, {"events[1]", "odometry.dx"}},
      {"unknown tag", [&] { return Batch(Site(), {Rfid("agv-1", 11, 0.11, {"T1-1", "T99-99"})}); },
       grpc::StatusCode::NOT_FOUND, {"rfid.tag_ids[1]", "T99-99", "agv-1"}},
      // An unknown access point is no longer a bad request: Resolve() drops and counts it.
      {"time backwards beyond the window", [&] { return Batch(Site(), {Odo("agv-1", 11, 0.01, 0.1)}); },
       grpc::StatusCode::FAILED_PRECONDITION, {"agv-1", "seq 11", "reorder window"}},
      {"time backwards within the batch",
       [&] { return Batch(Site(), {Odo("agv-1", 11, 0.5, 0.1), Odo("agv-1", 12, 0.2, 0.1)}); },
       grpc::StatusCode::FAILED_PRECONDITION, {"events[1]", "seq 12", "reorder window"}},
      {"unknown device", [&] { return Batch(Site(), {Odo("ghost", 1, 0.2, 0.1)}); },
       grpc::StatusCode::NOT_FOUND, {"events[0].device", "ghost"}},
      {"missing device", [&] { return Batch(Site(), {Odo("", 1, 0.2, 0.1)}); },
       grpc::StatusCode::INVALID_ARGUMENT, {"events[0].device", "required"}},
      {"seq zero", [&] { return Batch(Site(), {Odo("agv-1", 0, 0.2, 0.1)}); },
       grpc::StatusCode::INVALID_ARGUMENT, {"seq", "must be >= 1"}},
      {"no payload",
       [&] {
         v1::Event e;
         e.set_device("agv-1");
         e.set_seq(11);
         SetTime(0.2, e.mutable_time());
         return Batch(Site(), {e});
       },
       grpc::StatusCode::INVALID_ARGUMENT, {"payload", "required"}},
      {"no time",
       [&] {
         v1::Event e = Odo("agv-1", 11, 0.2, 0.1);
         e.clear_time();
         return Batch(Site(), {e});
       },
       grpc::StatusCode::INVALID_ARGUMENT, {"time", "required"}},
      {"bad nanos",
       [&] {
         v1::Event e = Odo("agv-1", 11, 0.2, 0.1);
         e.mutable_time()->set_nanos(-5);
         return Batch(Site(), {e});
       },
       grpc::StatusCode::INVALID_ARGUMENT, {"time", "nanos"}},
      {"oversize batch", [&] { return Straight(Site(), "agv-1", 11, 1011); },
       grpc::StatusCode::RESOURCE_EXHAUSTED, {"1001 events", "limit of 1000"}},
      {"malformed site name", [&] { return Batch("tenants/acme/site/hall", {Odo("agv-1", 11, 0.2, 0.1)}); },
       grpc::StatusCode::INVALID_ARGUMENT, {"site", "tenants/{tenant}/sites/{site}"}},
      {"bad id characters", [&] { return Batch("tenants/ACME/sites/hall", {Odo("agv-1", 11, 0.2, 0.1)}); },
       grpc::StatusCode::INVALID_ARGUMENT, {"site", "ACME"}},
      {"empty site", [&] { return Batch("", {Odo("agv-1", 11, 0.2, 0.1)}); },
       grpc::StatusCode::INVALID_ARGUMENT, {"site", "required"}},
      {"unknown site", [&] { return Batch("tenants/acme/sites/nowhere", {Odo("agv-1", 11, 0.2, 0.1)}); },
       grpc::StatusCode::NOT_FOUND, {"nowhere"}},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    v1::IngestAck a;
    grpc::Status st = Write(c.batch(), &a);
    EXPECT_EQ(st.error_code(), c.code) << st.error_message();
    for (const auto& m : c.message_contains)
      EXPECT_NE(st.error_message().find(m), std::string::npos) << "'" << m << "' not in: " << st.error_message();
    const v1::Pose after = GetPose(Dev("agv-1"));
    EXPECT_EQ(after.x(), before.x());
    EXPECT_EQ(after.y(), before.y());
    EXPECT_EQ(after.theta(), before.theta());
    EXPECT_EQ(after.seq(), before.seq());
  }
  // The refused events did not consume sequence numbers: seq 11 is still accepted.
  ASSERT_TRUE(Write(Batch(Site(), {Odo("agv-1", 11, 0.11, 0.1)}, true), &ack).ok());
  EXPECT_EQ(ack.accepted(), 1u);
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 1.1, 1e-9);
  EXPECT_GE(Stats(Dev("agv-1")).rejected_late(), 2u);
}

TEST_F(IngestTest, StreamReportsBadBatchInItsAckAndStaysOpen) {
  grpc::ClientContext c;
  Auth(&c, acme_.ingest);
  auto stream = ingest_->StreamEvents(&c);
  v1::EventBatch bad = Batch(Site(), {Odo("agv-1", 1, 0.01, std::nan(""))});
  bad.set_batch_id(1);
  v1::EventBatch big = Straight(Site(), "agv-1", 1, 1001);
  big.set_batch_id(2);
  v1::EventBatch good = Straight(Site(), "agv-1", 1, 3);
  good.set_batch_id(3);
  ASSERT_TRUE(stream->Write(bad));
  ASSERT_TRUE(stream->Write(big));
  ASSERT_TRUE(stream->Write(good));
  stream->WritesDone();
  std::vector<v1::IngestAck> acks;
  v1::IngestAck a;
  while (stream->Read(&a)) acks.push_back(a);
  ASSERT_TRUE(stream->Finish().ok());
  ASSERT_EQ(acks.size(), 3u);
  EXPECT_EQ(acks[0].error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(acks[0].error_message().find("odometry.dx"), std::string::npos);
  EXPECT_EQ(acks[1].error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_EQ(acks[2].error_code(), 0);
  EXPECT_EQ(acks[2].devices(0).applied_seq(), 3u);
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 0.3, 1e-9);
}

TEST_F(IngestTest, FilterRejectionsAreReportedPerEvent) {
  // Two odometry samples at the same time: the second is a zero time step, refused by the
  // estimator (validation cannot know); reported in the ack, counted, pose unchanged by it.
  v1::IngestAck ack;
  ASSERT_TRUE(Write(Batch(Site(), {Odo("agv-1", 1, 0.01, 0.1), Odo("agv-1", 2, 0.01, 0.1)}, true), &ack).ok());
  EXPECT_EQ(ack.accepted(), 2u);
  EXPECT_EQ(ack.rejected_count(), 1u);
  ASSERT_EQ(ack.rejected_size(), 1);
  EXPECT_EQ(ack.rejected(0).seq(), 2u);
  EXPECT_EQ(ack.rejected(0).code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 0.1, 1e-9);
  EXPECT_EQ(Stats(Dev("agv-1")).rejected_by_filter(), 1u);
}

// The clients convert events with the same checked convert::EventFromProto as the server: what
// the server refuses, the client library refuses with the same message (the server prefixes
// the event's position and device).
TEST_F(IngestTest, ClientAndServerRejectWithOneMessage) {
  v1::IngestAck ack;
  ASSERT_TRUE(Write(Straight(Site(), "agv-1", 1, 10), &ack).ok());
  std::vector<v1::Event> bad = {Odo("agv-1", 11, 0.2, std::numeric_limits<double>::quiet_NaN())};
  bad.push_back(Odo("agv-1", 11, 0.2, 0.1));
  bad.back().mutable_time()->set_seconds(-1);  // negative time
  bad.push_back(Odo("agv-1", 11, 0.2, 0.1));
  bad.back().mutable_time()->set_nanos(1'000'000'000);  // nanos out of range
  for (const v1::Event& e : bad) {
    int64_t t_ns = 0;
    auto client_side = convert::EventFromProto(e, &t_ns);
    ASSERT_FALSE(client_side.ok());
    const std::string want = ": " + std::string(client_side.status().message());
    const grpc::Status s = Write(Batch(Site(), {e}), &ack);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << want;
    const std::string& got = s.error_message();
    EXPECT_TRUE(got.size() > want.size() && got.compare(got.size() - want.size(), want.size(), want) == 0)
        << got << " does not end in " << want;
    EXPECT_NE(got.find("agv-1"), std::string::npos) << got;
  }
  EXPECT_NEAR(GetPose(Dev("agv-1")).x(), 1.0, 1e-9);
}

}  // namespace
}  // namespace locd::testing
