// End-to-end determinism: the real `locd` on a free loopback port, a site and device
// provisioned from a scenario, a log recorded with core/sim (what `locsim record` writes)
// streamed in over real gRPC — through the client library and through `locctl replay` — and
// the poses the daemon reports (final pose, trajectory, pose-at) compared with the offline
// replay of the same log by the same core code (`locsim replay`'s RunFilter) to 1e-9.
#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <cmath>
#include <iostream>
#include <map>
#include <random>
#include <thread>

#include "clients/client/convert.h"
#include "clients/client/ingest_session.h"
#include "core/calib/fingerprint.h"
#include "core/filters/factory.h"
#include "core/sim/evaluator.h"
#include "core/sim/event_log.h"
#include "core/sim/scenario.h"
#include "core/sim/simulation.h"
#include "tests/clients/locd_harness.h"

namespace locd {
namespace {

namespace v1 = locd::v1;
using client::Connection;

constexpr double kTol = 1e-9;

struct Offline {
  std::map<uint64_t, Estimate> by_seq;  // estimate after the event with this seq
  std::map<uint64_t, int64_t> t_ns;     // the event's time
  uint64_t last_seq = 0;
};

struct Case {
  std::string scenario;  // file under tests/scenarios/
  std::string filter;    // filter spec
  uint64_t seed;
  double max_sim_seconds;  // truncate long scenarios (keeps the test short)
};

std::string PrintCase(const ::testing::TestParamInfo<Case>& i) {
  std::string s = i.param.scenario.substr(0, i.param.scenario.find('.')) + "_" + i.param.filter;
  for (char& c : s)
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  return s;
}

// The case's scenario; for a filter on the radio map, its map gets the radio map of the case's
// survey (as CalibrateRssi radio_map_pitch would build it), so that the daemon receives it in
// the site map (and must keep it across a restart).
StatusOr<sim::Scenario> LoadCase(const Case& c) {
  LOCD_ASSIGN_OR_RETURN(sim::Scenario sc, sim::LoadScenarioFile(std::string(LOCD_SOURCE_DIR) + "/tests/scenarios/" + c.scenario));
  if (c.filter.find("radio_map") == std::string::npos) return sc;
  LOCD_ASSIGN_OR_RETURN(std::vector<sim::SurveyReading> survey, sim::SimulateSurvey(sc, c.seed));
  std::vector<RssiSample> samples;
  for (const sim::SurveyReading& r : survey) samples.push_back({r.pos, r.ap_id, r.rssi_dbm});
  LOCD_RETURN_IF_ERROR(AddRadioMap(samples, sc.survey.pitch_m, &sc.map));
  return sc;
}

void ExpectPoseEq(const v1::Pose& p, const Estimate& e, const std::string& what) {
  SCOPED_TRACE(what);
  ASSERT_EQ(client::StatusName(p.status()), TrackStatusName(e.status)) << p.reason() << " / " << e.reason;
  EXPECT_NEAR(p.x(), e.pose.x(), kTol);
  EXPECT_NEAR(p.y(), e.pose.y(), kTol);
  EXPECT_NEAR(WrapAngle(p.theta() - e.pose.z()), 0.0, kTol);
  ASSERT_EQ(p.covariance_size(), 9);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(p.covariance(i * 3 + j), e.cov(i, j), kTol) << i << "," << j;
  if (e.has_velocity) {
    EXPECT_NEAR(p.vx(), e.velocity.x(), kTol);
    EXPECT_NEAR(p.vy(), e.velocity.y(), kTol);
  }
}

class DeterminismTest : public ::testing::TestWithParam<Case> {
 protected:
  static void SetUpTestSuite() {
    locd_ = new testing::LocdProcess({"--insecure-dev", "--history-size", "100000", "--history-interval", "0.1"},
                                     "locd_determinism");
    ASSERT_TRUE(locd_->WaitReady()) << locd_->Output();
    conn_ = locd_->Connect().release();
    v1::CreateTenantRequest req;
    req.set_tenant_id("det");
    v1::Tenant t;
    auto ctx = conn_->NewContext("tenants/det", 10);
    ASSERT_TRUE(conn_->admin().CreateTenant(ctx.get(), req, &t).ok());
  }
  static void TearDownTestSuite() {
    delete conn_;
    conn_ = nullptr;
    if (locd_) {
      locd_->process().Signal(SIGTERM);
      EXPECT_EQ(locd_->process().Wait(20), 0) << locd_->Output();
      delete locd_;
      locd_ = nullptr;
    }
  }

  // Creates site `site_id` with the scenario's map and device `device_id` with its config.
  void Provision(const sim::Scenario& sc, const std::string& site_id, const std::vector<std::string>& devices,
                 const DeviceConfig& cfg, bool vehicle) {
    const std::string site = client::SiteName("det", site_id);
    v1::CreateSiteRequest sreq;
    sreq.set_parent("tenants/det");
    sreq.set_site_id(site_id);
    convert::SiteMapSpecToProto(sc.map, sreq.mutable_map());
    sreq.mutable_map()->set_name(site + "/map");
    v1::Site s;
    auto sctx = conn_->NewContext(site, 10);
    grpc::Status gs = conn_->admin().CreateSite(sctx.get(), sreq, &s);
    ASSERT_TRUE(gs.ok()) << client::GrpcStatusString(gs);
    for (const std::string& id : devices) {
      v1::CreateDeviceRequest dreq;
      dreq.set_parent(site);
      dreq.set_device_id(id);
      convert::DeviceConfigToProto(cfg, vehicle ? v1::DEVICE_KIND_VEHICLE : v1::DEVICE_KIND_HANDHELD,
                                  dreq.mutable_device());
      v1::Device d;
      auto dctx = conn_->NewContext(site, 10);
      gs = conn_->admin().CreateDevice(dctx.get(), dreq, &d);
      ASSERT_TRUE(gs.ok()) << client::GrpcStatusString(gs);
      EXPECT_EQ(d.effective_filter(), cfg.filter.kind);
      if (sc.initial_pose) {
        v1::SetPoseRequest preq;
        preq.set_device(client::DeviceName(site, id));
        convert::SetTimestampNanos(0, preq.mutable_time());
        preq.set_x(sc.initial_pose->pose.x());
        preq.set_y(sc.initial_pose->pose.y());
        preq.set_theta(sc.initial_pose->pose.z());
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) preq.add_covariance(sc.initial_pose->cov(i, j));
        v1::Pose p;
        auto pctx = conn_->NewContext(site, 10);
        gs = conn_->admin().SetPose(pctx.get(), preq, &p);
        ASSERT_TRUE(gs.ok()) << client::GrpcStatusString(gs);
      }
    }
  }

  // Waits until the device has applied `seq` (bounded).
  void WaitApplied(const std::string& device, uint64_t seq) {
    for (int i = 0; i < 600; ++i) {
      v1::GetDeviceStatsRequest req;
      req.set_device(device);
      v1::DeviceStats st;
      auto ctx = conn_->NewContext(device, 5);
      if (conn_->query().GetDeviceStats(ctx.get(), req, &st).ok() && st.applied_seq() >= seq &&
          st.buffered() == 0)
        return;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    FAIL() << device << " did not apply seq " << seq;
  }

  // The daemon's poses of `device` against the offline replay.
  void Compare(const std::string& device, const Offline& off, bool resent = false) {
    // Counters: every event applied once.
    v1::GetDeviceStatsRequest sreq;
    sreq.set_device(device);
    v1::DeviceStats st;
    auto sctx = conn_->NewContext(device, 10);
    ASSERT_TRUE(conn_->query().GetDeviceStats(sctx.get(), sreq, &st).ok());
    EXPECT_EQ(st.accepted_seq(), off.last_seq);
    EXPECT_EQ(st.applied_seq(), off.last_seq);
    EXPECT_EQ(st.events_applied() + st.rejected_by_filter(), off.by_seq.size()) << "an event applied twice or not at all";
    if (!resent) {
      EXPECT_EQ(st.duplicates_dropped(), 0u);  // resent events are dropped, never applied
    }
    EXPECT_EQ(st.rejected_late(), 0u);
    EXPECT_EQ(st.rejected_invalid(), 0u);

    // Final pose.
    v1::GetPoseRequest preq;
    preq.set_device(device);
    v1::Pose p;
    auto pctx = conn_->NewContext(device, 10);
    ASSERT_TRUE(conn_->query().GetPose(pctx.get(), preq, &p).ok());
    EXPECT_EQ(p.seq(), off.last_seq);
    ExpectPoseEq(p, off.by_seq.at(off.last_seq), "final pose");

    // The whole retained trajectory, page by page.
    std::vector<v1::Pose> traj;
    google::protobuf::Timestamp start;
    bool have_start = false;
    for (int page = 0; page < 100; ++page) {
      v1::GetTrajectoryRequest treq;
      treq.set_device(device);
      if (have_start) *treq.mutable_start_time() = start;
      v1::Trajectory tr;
      auto tctx = conn_->NewContext(device, 30);
      ASSERT_TRUE(conn_->query().GetTrajectory(tctx.get(), treq, &tr).ok());
      for (const auto& q : tr.poses())
        if (traj.empty() || convert::TimestampNanos(q.time()) > convert::TimestampNanos(traj.back().time()))
          traj.push_back(q);
      if (!tr.truncated() || tr.poses().empty()) break;
      start = tr.poses(tr.poses_size() - 1).time();
      convert::SetTimestampNanos(convert::TimestampNanos(start) + 1, &start);
      have_start = true;
    }
    ASSERT_GT(traj.size(), 10u);
    size_t compared = 0;
    for (const v1::Pose& q : traj) {
      auto it = off.by_seq.find(q.seq());
      if (it == off.by_seq.end()) continue;  // e.g. the SetPose entry (seq 0)
      ExpectPoseEq(q, it->second, "trajectory at seq " + std::to_string(q.seq()));
      EXPECT_EQ(convert::TimestampNanos(q.time()), off.t_ns.at(q.seq()));
      ++compared;
      if (::testing::Test::HasFailure()) return;
    }
    EXPECT_GT(compared, traj.size() / 2);
    std::cout << device << ": final pose and " << compared << " of " << traj.size()
              << " trajectory poses equal the offline replay (" << off.last_seq << " events)\n";

    // Pose at several times: the retained estimate at or just before t.
    for (double f : {0.1, 0.3, 0.5, 0.7, 0.9}) {
      const v1::Pose& ref = traj[static_cast<size_t>(f * (traj.size() - 1))];
      if (ref.seq() == 0) continue;
      google::protobuf::Timestamp t;
      convert::SetTimestampNanos(convert::TimestampNanos(ref.time()) + 1000, &t);  // 1 us after
      v1::GetPoseAtRequest areq;
      areq.set_device(device);
      *areq.mutable_time() = t;
      v1::Pose a;
      auto actx = conn_->NewContext(device, 10);
      ASSERT_TRUE(conn_->query().GetPoseAt(actx.get(), areq, &a).ok());
      EXPECT_EQ(a.seq(), ref.seq());
      ExpectPoseEq(a, off.by_seq.at(a.seq()), "pose at " + client::FormatTimestamp(t));
    }
  }

  static testing::LocdProcess* locd_;
  static Connection* conn_;
};

testing::LocdProcess* DeterminismTest::locd_ = nullptr;
Connection* DeterminismTest::conn_ = nullptr;

TEST_P(DeterminismTest, DaemonPosesEqualOfflineReplay) {
  const Case& c = GetParam();
  auto sc_or = LoadCase(c);
  ASSERT_TRUE(sc_or.ok()) << sc_or.status().ToString();
  sim::Scenario sc = *sc_or;
  // Record (what `locsim record --seed` writes), truncated to keep the test short.
  auto log_or = sim::Simulate(sc, c.seed);
  ASSERT_TRUE(log_or.ok()) << log_or.status().ToString();
  sim::EventLog log = std::move(*log_or);
  std::erase_if(log.records, [&](const sim::LogRecord& r) { return r.t > c.max_sim_seconds; });
  const std::string log_path = testing::TempPath(PrintCase({c, 0}) + ".jsonl");
  ASSERT_TRUE(sim::WriteEventLogFile(log_path, log).ok());
  // Read it back, as locctl replay does, so both sides see the file's numbers.
  auto read = sim::ReadEventLogFile(log_path);
  ASSERT_TRUE(read.ok()) << read.status().ToString();

  // Offline replay with the core code of `locsim replay`.
  auto map = SiteMap::Create(sc.map);
  ASSERT_TRUE(map.ok());
  auto steps = sim::PrepareReplay(*read, **map, sc.device_id, log_path);
  ASSERT_TRUE(steps.ok()) << steps.status().ToString();
  Offline off;
  sim::FilterSetup setup{*map, sc.device, sc.initial_pose, sc.scoring.heading};
  auto run = sim::RunFilter(*steps, setup, c.filter, c.seed, [&](const sim::ReplayStep& s, const Estimate& e) {
    off.by_seq[s.seq] = e;
    off.t_ns[s.seq] = NanosFromSeconds(s.t);
    off.last_seq = std::max(off.last_seq, s.seq);
  });
  ASSERT_TRUE(run.ok()) << run.status().ToString();
  ASSERT_GT(off.last_seq, 100u);

  // The daemon: device config = the scenario's with the filter of the spec (as RunFilter).
  DeviceConfig cfg = sc.device;
  cfg.filter.seed = c.seed;
  ASSERT_TRUE(ParseFilterSpec(c.filter, &cfg.filter).ok());
  const bool vehicle = sc.odometry.enabled || sc.rfid.enabled || sc.use_labyrinth;
  std::string site_id = PrintCase({c, 0});
  for (char& ch : site_id) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  const std::string site = client::SiteName("det", site_id);
  const std::string lib_device = sc.device_id;
  const std::string cli_device = "replayed";
  Provision(sc, site_id, {lib_device, cli_device}, cfg, vehicle);
  if (HasFatalFailure()) return;

  // 1. Through the client library: one stream, batches of 500, flush at the end.
  {
    client::IngestOptions io;
    io.site = site;
    io.max_batch_events = 500;
    client::IngestSession s(conn_, io);
    for (const sim::LogRecord& r : read->records) {
      if (r.kind != sim::LogRecord::Kind::kEvent) continue;
      v1::Event e;
      convert::EventToProto(r.event, lib_device, r.seq, &e);
      ASSERT_TRUE(s.AddProto(std::move(e)).ok());
    }
    ASSERT_TRUE(s.Flush(/*server_flush=*/true).ok());
    ASSERT_TRUE(s.Close(60).ok());
    EXPECT_TRUE(s.first_error().ok()) << s.first_error().ToString();
    EXPECT_EQ(s.AcceptedSeq(lib_device), off.last_seq);
  }
  // 2. Through `locctl replay`, mapping the log's device to another device of the site.
  {
    std::string out;
    const int rc = testing::RunProgram({LOCCTL_BIN, "--server", locd_->address(), "--json", "replay", log_path,
                                        "--site", site, "--device", sc.device_id + "=" + cli_device},
                                       testing::TempPath("replay.out"), &out, 120);
    ASSERT_EQ(rc, 0) << out;
    EXPECT_NE(out.find("\"accepted\":" + std::to_string(off.last_seq)), std::string::npos) << out;
  }
  WaitApplied(client::DeviceName(site, lib_device), off.last_seq);
  WaitApplied(client::DeviceName(site, cli_device), off.last_seq);
  if (HasFatalFailure()) return;
  Compare(client::DeviceName(site, lib_device), off);
  Compare(client::DeviceName(site, cli_device), off);
  std::remove(log_path.c_str());
}

// Durability: the same log streamed into a daemon with a data dir that is killed (SIGKILL) at
// moments while the client streams, and once stopped gracefully; after every restart the
// client resends what was not acknowledged. The final state — pose, stats, the whole retained
// trajectory, pose-at — equals the offline replay to 1e-9: nothing acknowledged was lost,
// nothing applied twice, and snapshots + log replay rebuilt the exact state.
TEST_P(DeterminismTest, KilledAndRestartedDaemonEndsInTheSameState) {
  const Case& c = GetParam();
  auto sc_or = LoadCase(c);
  ASSERT_TRUE(sc_or.ok()) << sc_or.status().ToString();
  sim::Scenario sc = *sc_or;
  auto log_or = sim::Simulate(sc, c.seed);
  ASSERT_TRUE(log_or.ok()) << log_or.status().ToString();
  sim::EventLog log = std::move(*log_or);
  std::erase_if(log.records, [&](const sim::LogRecord& r) { return r.t > c.max_sim_seconds; });
  const std::string log_path = testing::TempPath(PrintCase({c, 0}) + "_crash.jsonl");
  ASSERT_TRUE(sim::WriteEventLogFile(log_path, log).ok());
  auto read = sim::ReadEventLogFile(log_path);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  auto map = SiteMap::Create(sc.map);
  ASSERT_TRUE(map.ok());
  auto steps = sim::PrepareReplay(*read, **map, sc.device_id, log_path);
  ASSERT_TRUE(steps.ok()) << steps.status().ToString();
  Offline off;
  sim::FilterSetup setup{*map, sc.device, sc.initial_pose, sc.scoring.heading};
  ASSERT_TRUE(sim::RunFilter(*steps, setup, c.filter, c.seed, [&](const sim::ReplayStep& st, const Estimate& e) {
                off.by_seq[st.seq] = e;
                off.t_ns[st.seq] = NanosFromSeconds(st.t);
                off.last_seq = std::max(off.last_seq, st.seq);
              }).ok());
  DeviceConfig cfg = sc.device;
  cfg.filter.seed = c.seed;
  ASSERT_TRUE(ParseFilterSpec(c.filter, &cfg.filter).ok());
  const bool vehicle = sc.odometry.enabled || sc.rfid.enabled || sc.use_labyrinth;
  std::vector<v1::Event> events;
  for (const sim::LogRecord& r : read->records) {
    if (r.kind != sim::LogRecord::Kind::kEvent) continue;
    v1::Event e;
    convert::EventToProto(r.event, sc.device_id, r.seq, &e);
    events.push_back(std::move(e));
  }

  const std::string dir = testing::TempPath(PrintCase({c, 0}) + "_crash.data");
  std::filesystem::remove_all(dir);
  const std::vector<std::string> args = {"--insecure-dev", "--history-size", "100000", "--history-interval", "0.1",
                                         "--data-dir", dir, "--snapshot-interval", "1", "--shutdown-grace-ms", "500"};
  Connection* const suite_conn = conn_;
  auto proc = std::make_unique<testing::LocdProcess>(args, "locd_crash");
  ASSERT_TRUE(proc->WaitReady()) << proc->Output();
  auto conn = proc->Connect();
  conn_ = conn.get();
  {
    v1::CreateTenantRequest req;
    req.set_tenant_id("det");
    v1::Tenant t;
    auto ctx = conn_->NewContext("tenants/det", 10);
    ASSERT_TRUE(conn_->admin().CreateTenant(ctx.get(), req, &t).ok());
  }
  const std::string site_id = "crash";
  const std::string site = client::SiteName("det", site_id);
  Provision(sc, site_id, {sc.device_id}, cfg, vehicle);
  if (HasFatalFailure()) {
    conn_ = suite_conn;
    return;
  }
  const std::string device = client::DeviceName(site, sc.device_id);
  // LOCD_CRASH_CYCLES restarts (default 4; deploy/crash-test.sh runs 100), each at a random
  // moment (LOCD_CRASH_SEED) while the client streams everything not yet acknowledged; every
  // 5th restart is a graceful SIGTERM, the others SIGKILL.
  const char* cycles_env = std::getenv("LOCD_CRASH_CYCLES");
  const char* seed_env = std::getenv("LOCD_CRASH_SEED");
  const int kRestarts = cycles_env ? std::max(1, std::atoi(cycles_env)) : 4;
  std::mt19937 rng(seed_env ? static_cast<unsigned>(std::atoi(seed_env)) : 7u);
  uint64_t acked = 0;
  int kills = 0, terms = 0, mid_stream = 0;
  const auto t_start = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count(); };
  for (int k = 0; k <= kRestarts; ++k) {
    client::IngestOptions io;
    io.site = site;
    // Small batches for a short log over many restarts (e.g. 612 events, 100 cycles: 3 events),
    // so that every cycle has batches in flight; 50 otherwise.
    io.max_batch_events = std::clamp<size_t>(events.size() / (2 * kRestarts), 1, 50);
    // The daemon is restarted only after this session gave up: a short reconnect budget
    // (~0.35 s instead of the default ~31 s) keeps the test short; resending across sessions
    // is what is tested here (riding out a restart: IngestSessionTest).
    io.max_reconnects = 3;
    auto session = std::make_unique<client::IngestSession>(conn_, io);
    std::thread killer;
    const bool graceful = k % 5 == 2;
    bool in_flight = false;  // batches sent and not acknowledged when the signal went out
    if (k < kRestarts) {
      // Mid-stream: after a random delay, the kill waits (bounded) for a moment when batches
      // are sent and not yet acknowledged (on loopback an ack follows its batch within a
      // fraction of a millisecond, so a kill at a random moment mostly meets none).
      const int delay_ms = std::uniform_int_distribution<int>(5, 150)(rng);
      killer = std::thread([&proc, &session, &in_flight, delay_ms, graceful] {
        std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
        const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(1);
        for (;;) {
          const client::IngestStats s = session->stats();  // thread-safe
          in_flight = s.batches_sent > s.batches_acked;
          if (in_flight || std::chrono::steady_clock::now() > give_up) break;
          std::this_thread::sleep_for(std::chrono::microseconds(20));
        }
        proc->process().Signal(graceful ? SIGTERM : SIGKILL);
      });
    }
    // Paced so that the stream spans the restarts (~0.1 s of it per cycle), also in a run of
    // 100 cycles (unpaced, the whole log is acknowledged within the first few cycles and the
    // later kills find nothing in flight). The last cycle sends the rest at once.
    const double rate = static_cast<double>(events.size()) / (kRestarts * 0.1);  // events/s
    const auto cycle_start = std::chrono::steady_clock::now();
    size_t sent_now = 0;
    for (const auto& e : events) {
      if (e.seq() <= acked) continue;
      if (!session->AddProto(v1::Event(e)).ok()) break;
      if (k < kRestarts && ++sent_now % io.max_batch_events == 0)
        std::this_thread::sleep_until(cycle_start + std::chrono::microseconds(static_cast<int64_t>(1e6 * sent_now / rate)));
    }
    const double t_sent = elapsed();
    (void)session->Flush(/*server_flush=*/k == kRestarts);
    (void)session->Close(k == kRestarts ? 60 : 2);
    const double t_closed = elapsed();
    acked = std::max(acked, session->AcceptedSeq(sc.device_id));
    if (killer.joinable()) killer.join();  // before the session goes: the killer reads it
    session.reset();
    if (k == kRestarts) break;
    if (in_flight) ++mid_stream;
    const int rc = proc->process().Wait(30);
    EXPECT_EQ(rc, graceful ? 0 : 128 + SIGKILL) << proc->Output();
    (graceful ? terms : kills)++;
    conn_ = nullptr;
    conn.reset();
    proc = std::make_unique<testing::LocdProcess>(args, "locd_crash");
    ASSERT_TRUE(proc->WaitReady()) << proc->Output();
    const double t_ready = elapsed();
    conn = proc->Connect();
    conn_ = conn.get();
    // What the restarted daemon holds is at least what it acknowledged before the crash.
    v1::GetDeviceStatsRequest sreq;
    sreq.set_device(device);
    v1::DeviceStats st;
    auto sctx = conn_->NewContext(device, 10);
    ASSERT_TRUE(conn_->query().GetDeviceStats(sctx.get(), sreq, &st).ok());
    ASSERT_GE(st.accepted_seq(), acked) << "acknowledged events lost in restart " << k;
    if (kRestarts <= 10 || k % 10 == 0)
      std::cout << "restart " << k << (graceful ? " (SIGTERM)" : " (SIGKILL)") << ": acknowledged " << acked
                << ", the daemon holds " << st.accepted_seq() << " (sent " << t_sent << " s, closed " << t_closed
                << " s, ready again " << t_ready << " s)" << std::endl;
  }
  std::cout << kills << " kill -9 and " << terms << " SIGTERM restarts, " << mid_stream
            << " of them with batches in flight, " << events.size() << " events\n";
  EXPECT_GE(mid_stream, kRestarts / 2) << "most restarts must hit the daemon while it ingests";
  EXPECT_EQ(acked, off.last_seq);
  WaitApplied(device, off.last_seq);
  // The retained history comes back from the store after serving started: wait for it.
  for (int i = 0; i < 200; ++i) {
    v1::GetTrajectoryRequest treq;
    treq.set_device(device);
    treq.set_max_points(1);
    v1::Trajectory tr;
    auto tctx = conn_->NewContext(device, 10);
    if (conn_->query().GetTrajectory(tctx.get(), treq, &tr).ok()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (!HasFatalFailure()) Compare(device, off, /*resent=*/true);
  conn_ = suite_conn;
  conn.reset();
  proc->process().Signal(SIGTERM);
  EXPECT_EQ(proc->process().Wait(20), 0) << proc->Output();
  proc.reset();
  std::filesystem::remove_all(dir);
  std::remove(log_path.c_str());
}

INSTANTIATE_TEST_SUITE_P(Scenarios, DeterminismTest,
                         ::testing::Values(Case{"paper1_reader2.json", "cekf", 3, 60},
                                           Case{"paper1_reader2_miss20.json", "cekf_mh", 8, 60},
                                           Case{"paper1_reader2.json", "pf:200", 4, 30},
                                           Case{"paper2_warehouse.json", "ekf_wifi", 5, 120},
                                           Case{"paper2_warehouse.json", "pf_wifi:200", 6, 60},
                                           Case{"wifi_room_static.json", "pf_wifi:200:radio_map", 7, 40}),
                         PrintCase);

// Resending over a new stream (a reconnecting client) is not applied twice by the real daemon.
TEST_F(DeterminismTest, ResentEventsAreDroppedByTheDaemon) {
  auto sc_or = sim::LoadScenarioFile(std::string(LOCD_SOURCE_DIR) + "/tests/scenarios/paper1_reader2.json");
  ASSERT_TRUE(sc_or.ok());
  sim::Scenario sc = *sc_or;
  auto log = sim::Simulate(sc, 11);
  ASSERT_TRUE(log.ok());
  DeviceConfig cfg = sc.device;
  cfg.filter.kind = "cekf";
  Provision(sc, "resend", {"agv-1"}, cfg, true);
  if (HasFatalFailure()) return;
  const std::string site = client::SiteName("det", "resend");
  std::vector<v1::Event> events;
  for (const auto& r : log->records) {
    if (r.kind != sim::LogRecord::Kind::kEvent) continue;
    if (events.size() == 4000) break;
    events.emplace_back();
    convert::EventToProto(r.event, "agv-1", r.seq, &events.back());
  }
  client::IngestOptions io;
  io.site = site;
  io.max_batch_events = 100;
  client::IngestSession s(conn_, io);
  for (size_t i = 0; i < 2000; ++i) ASSERT_TRUE(s.AddProto(events[i]).ok());
  ASSERT_TRUE(s.Drain(30).ok());
  // Acks of the next 1000 events are lost with the connection; the session resends them.
  s.SetDropAcksForTest(true);
  for (size_t i = 2000; i < 3000; ++i) ASSERT_TRUE(s.AddProto(events[i]).ok());
  ASSERT_TRUE(s.Flush().ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  s.InjectDisconnectForTest();
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  s.SetDropAcksForTest(false);
  for (size_t i = 3000; i < 4000; ++i) ASSERT_TRUE(s.AddProto(events[i]).ok());
  ASSERT_TRUE(s.Flush(true).ok());
  ASSERT_TRUE(s.Close(60).ok());
  const auto st = s.stats();
  EXPECT_GE(st.reconnects, 1u);
  EXPECT_EQ(st.events_resent, 1000u);
  EXPECT_EQ(st.events_accepted + st.duplicates, 4000u + 0u) << "accepted " << st.events_accepted;
  const std::string device = client::DeviceName(site, "agv-1");
  WaitApplied(device, 4000);
  v1::GetDeviceStatsRequest req;
  req.set_device(device);
  v1::DeviceStats ds;
  auto ctx = conn_->NewContext(device, 10);
  ASSERT_TRUE(conn_->query().GetDeviceStats(ctx.get(), req, &ds).ok());
  EXPECT_EQ(ds.accepted_seq(), 4000u);
  EXPECT_EQ(ds.events_applied() + ds.rejected_by_filter(), 4000u);  // each event once
  EXPECT_EQ(ds.duplicates_dropped(), st.duplicates);
  EXPECT_EQ(ds.duplicates_dropped(), 1000u);
}

}  // namespace
}  // namespace locd
