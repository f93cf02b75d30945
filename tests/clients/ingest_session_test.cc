// IngestSession against the bare sink (clients/sink), in-process over real gRPC on loopback:
// metadata, seq numbering, acks, flow control, and resend after a reconnect that the server
// drops as duplicates (never applied twice).
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "clients/client/connection.h"
#include "clients/client/convert.h"
#include "clients/client/ingest_session.h"
#include "clients/sink/sink_service.h"

namespace locd::client {
namespace {

constexpr char kSite[] = "tenants/acme/sites/hall-3";

Event Odo(double t) { return Event{t, OdometryIncrement{0.001, 0, 0, 0}}; }

class IngestSessionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto s = sink::SinkServer::Start("127.0.0.1:0");
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    sink_ = std::move(*s);
    ConnectionOptions o;
    o.server = sink_->address();
    o.key = "secret-key-123";
    auto c = Connection::Create(o);
    ASSERT_TRUE(c.ok());
    conn_ = std::move(*c);
  }
  std::unique_ptr<sink::SinkServer> sink_;
  std::unique_ptr<Connection> conn_;
};

TEST_F(IngestSessionTest, SendsBearerKeyAndTenantHeader) {
  IngestOptions o;
  o.site = kSite;
  IngestSession s(conn_.get(), o);
  ASSERT_TRUE(s.Add("agv-1", Odo(0.003)).ok());
  ASSERT_TRUE(s.Close(10).ok());
  EXPECT_EQ(sink_->service().last_authorization(), "Bearer secret-key-123");
  EXPECT_EQ(sink_->service().last_tenant(), "acme");
}

TEST_F(IngestSessionTest, NumbersEventsPerDeviceAndTracksAcks) {
  IngestOptions o;
  o.site = kSite;
  o.max_batch_events = 7;  // several batches
  IngestSession s(conn_.get(), o);
  for (int i = 1; i <= 50; ++i) {
    uint64_t seq = 0;
    ASSERT_TRUE(s.Add("agv-1", Odo(i * 0.003), &seq).ok());
    EXPECT_EQ(seq, static_cast<uint64_t>(i));
    ASSERT_TRUE(s.Add("hh-1", Event{i * 0.1, ImuIncrement{0, 0, 0}}).ok());
  }
  ASSERT_TRUE(s.Drain(10).ok());
  EXPECT_EQ(s.AcceptedSeq("agv-1"), 50u);
  EXPECT_EQ(s.AcceptedSeq("hh-1"), 50u);
  EXPECT_EQ(s.NextSeq("agv-1"), 51u);
  const IngestStats st = s.stats();
  EXPECT_EQ(st.events_sent, 100u);
  EXPECT_EQ(st.events_accepted, 100u);
  EXPECT_EQ(st.duplicates, 0u);
  EXPECT_EQ(st.batches_sent, st.batches_acked);
  EXPECT_EQ(sink_->service().AcceptedSeq(kSite, "agv-1"), 50u);
  ASSERT_TRUE(s.Close(10).ok());
}

// Regression test for the idempotent-producer contract: acks lost with a dropped connection
// make the session resend, and the server drops the resent events instead of applying them
// twice.
TEST_F(IngestSessionTest, ResendAfterReconnectIsNotAppliedTwice) {
  IngestOptions o;
  o.site = kSite;
  o.max_batch_events = 10;
  IngestSession s(conn_.get(), o);
  for (int i = 1; i <= 100; ++i) ASSERT_TRUE(s.Add("agv-1", Odo(i * 0.003)).ok());
  ASSERT_TRUE(s.Drain(10).ok());
  ASSERT_EQ(s.AcceptedSeq("agv-1"), 100u);

  // The next 100 events reach the server, but their acks are lost with the connection.
  s.SetDropAcksForTest(true);
  for (int i = 101; i <= 200; ++i) ASSERT_TRUE(s.Add("agv-1", Odo(i * 0.003)).ok());
  ASSERT_TRUE(s.Flush().ok());
  for (int k = 0; k < 500 && sink_->service().AcceptedSeq(kSite, "agv-1") < 200; ++k)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_EQ(sink_->service().AcceptedSeq(kSite, "agv-1"), 200u);
  s.InjectDisconnectForTest();
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  s.SetDropAcksForTest(false);

  // Drain reconnects and resends the 100 unacknowledged events.
  ASSERT_TRUE(s.Drain(10).ok());
  const IngestStats st = s.stats();
  EXPECT_GE(st.reconnects, 1u);
  EXPECT_EQ(st.events_resent, 100u);
  EXPECT_EQ(st.duplicates, 100u);  // the server dropped every resent event
  EXPECT_EQ(s.AcceptedSeq("agv-1"), 200u);
  const auto c = sink_->service().counters();
  EXPECT_EQ(c.accepted, 200u);  // each event accepted exactly once
  EXPECT_EQ(c.duplicates, 100u);
  EXPECT_GE(c.streams, 2u);

  // The stream keeps working afterwards.
  for (int i = 201; i <= 210; ++i) ASSERT_TRUE(s.Add("agv-1", Odo(i * 0.003)).ok());
  ASSERT_TRUE(s.Close(10).ok());
  EXPECT_EQ(sink_->service().AcceptedSeq(kSite, "agv-1"), 210u);
  EXPECT_EQ(sink_->service().counters().accepted, 210u);
}

TEST_F(IngestSessionTest, ResendSkipsEventsAlreadyAcknowledged) {
  IngestOptions o;
  o.site = kSite;
  IngestSession s(conn_.get(), o);
  for (int i = 1; i <= 20; ++i) ASSERT_TRUE(s.Add("agv-1", Odo(i * 0.003)).ok());
  ASSERT_TRUE(s.Drain(10).ok());
  s.InjectDisconnectForTest();
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  for (int i = 21; i <= 30; ++i) ASSERT_TRUE(s.Add("agv-1", Odo(i * 0.003)).ok());
  ASSERT_TRUE(s.Close(10).ok());
  const IngestStats st = s.stats();
  EXPECT_EQ(st.events_resent, 0u);  // nothing was unacknowledged at the break
  EXPECT_EQ(sink_->service().counters().accepted, 30u);
  EXPECT_EQ(sink_->service().counters().duplicates, 0u);
}

TEST_F(IngestSessionTest, FlowControlBoundsInflightBatches) {
  IngestOptions o;
  o.site = kSite;
  o.max_batch_events = 1;
  o.max_inflight_batches = 2;
  IngestSession s(conn_.get(), o);
  s.SetDropAcksForTest(true);  // no ack ever arrives: the third batch must block
  ASSERT_TRUE(s.Add("agv-1", Odo(0.003)).ok());
  ASSERT_TRUE(s.Add("agv-1", Odo(0.006)).ok());
  std::atomic<bool> third_sent{false};
  std::thread t([&] {
    (void)s.Add("agv-1", Odo(0.009));
    third_sent = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_FALSE(third_sent.load());
  s.SetDropAcksForTest(false);
  s.InjectDisconnectForTest();  // unblocks: reconnect, resend, acks flow again
  t.join();
  EXPECT_TRUE(third_sent.load());
  ASSERT_TRUE(s.Close(10).ok());
  EXPECT_EQ(sink_->service().AcceptedSeq(kSite, "agv-1"), 3u);
  EXPECT_EQ(sink_->service().counters().accepted, 3u);
}

TEST_F(IngestSessionTest, UnreachableServerIsUnavailable) {
  ConnectionOptions co;
  co.server = "127.0.0.1:1";  // nothing listens there
  auto c = Connection::Create(co);
  ASSERT_TRUE(c.ok());
  IngestOptions o;
  o.site = kSite;
  o.max_reconnects = 2;
  o.reconnect_delay_s = 0.01;
  IngestSession s(c->get(), o);
  ASSERT_TRUE(s.Add("agv-1", Odo(0.003)).ok());
  Status st = s.Drain(20);
  EXPECT_EQ(st.code(), StatusCode::kUnavailable) << st.ToString();
}

// A server that goes away does not hold Drain()/Close() for the whole reconnect budget (20
// attempts, ~31 s): they return UNAVAILABLE at their timeout, keep what was not acknowledged
// and what they could not send, and a later Drain() against the server back on its address
// sends all of it.
TEST_F(IngestSessionTest, DrainTimeoutBoundsReconnectsAndKeepsUnacknowledgedEvents) {
  IngestOptions o;
  o.site = kSite;
  o.max_batch_events = 10;
  IngestSession s(conn_.get(), o);
  s.SetDropAcksForTest(true);  // the sink's acks are lost: 30 events stay unacknowledged
  for (int i = 1; i <= 30; ++i) ASSERT_TRUE(s.Add("agv-1", Odo(i * 0.003)).ok());
  ASSERT_TRUE(s.Flush().ok());
  const std::string address = sink_->address();
  // Wait (bounded) until the sink has received them, then take it down.
  for (int i = 0; i < 200 && sink_->service().AcceptedSeq(kSite, "agv-1") < 30; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  sink_.reset();
  s.SetDropAcksForTest(false);
  // Five more, queued while the server is down (fewer than a batch: Drain sends them).
  for (int i = 31; i <= 35; ++i) ASSERT_TRUE(s.Add("agv-1", Odo(i * 0.003)).ok());
  const auto t0 = std::chrono::steady_clock::now();
  Status st = s.Drain(1.0);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(st.code(), StatusCode::kUnavailable) << st.ToString();
  EXPECT_LT(took, 10.0) << "Drain(1) waited for the reconnect budget: " << st.ToString();
  EXPECT_EQ(s.AcceptedSeq("agv-1"), 0u);
  EXPECT_EQ(s.pending(), 5u) << "the events Drain could not send are queued again";
  // The server comes back on the same address (a restarted daemon): the events are resent.
  auto back = sink::SinkServer::Start(address);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  sink_ = std::move(*back);
  ASSERT_TRUE(s.Drain(20).ok());
  EXPECT_EQ(s.AcceptedSeq("agv-1"), 35u);
  EXPECT_EQ(sink_->service().AcceptedSeq(kSite, "agv-1"), 35u);
  EXPECT_GE(s.stats().events_resent, 30u);
  ASSERT_TRUE(s.Close(10).ok());
}

}  // namespace
}  // namespace locd::client
