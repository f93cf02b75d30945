// Units of server/ without a network: names, keys and roles, the device pipeline's ordering
// and dedupe policy, the watch queue's conflation bound, configuration precedence.
#include <gtest/gtest.h>

#include <atomic>
#include <condition_variable>
#include <cstdio>
#include <fstream>
#include <functional>
#include <memory>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "server/auth.h"
#include "server/config.h"
#include "server/device.h"
#include "server/device_pipeline.h"
#include "server/fair_executor.h"
#include "server/key_limiter.h"
#include "server/names.h"
#include "server/quota.h"
#include "server/watch_hub.h"
#include "tests/server/test_estimator.h"

namespace locd::server {
namespace {

TEST(NamesTest, ParsesAndRejects) {
  auto d = ParseDeviceName("tenants/acme/sites/hall-1/devices/agv_7", "name");
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(d->tenant, "acme");
  EXPECT_EQ(d->site, "hall-1");
  EXPECT_EQ(d->device, "agv_7");
  EXPECT_TRUE(ParseSiteMapName("tenants/a/sites/b/map", "name").ok());
  EXPECT_TRUE(ParseApiKeyName("tenants/a/apiKeys/0f3a", "name").ok());
  for (const char* bad : {"", "tenants/acme/sites/hall/devices", "tenants//sites/hall", "tenant/acme/sites/hall",
                          "tenants/acme/sites/hall/devices/Agv", "tenants/acme/sites/hall/devices/a b",
                          "tenants/acme/sites/hall/devices/-x", "tenants/acme/sites/hall/devices/x/extra"}) {
    auto r = ParseDeviceName(bad, "device");
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_EQ(r.status().message().rfind("device:", 0), 0u) << r.status().message();
  }
  EXPECT_FALSE(ValidateId(std::string(64, 'a'), "id").ok());
  EXPECT_TRUE(ValidateId(std::string(63, 'a'), "id").ok());
}

TEST(AuthTest, BearerAndRoles) {
  EXPECT_EQ(*ParseBearer("Bearer abc"), "abc");
  EXPECT_EQ(*ParseBearer("bearer   abc "), "abc");
  EXPECT_FALSE(ParseBearer("Basic abc").ok());
  EXPECT_FALSE(ParseBearer("Bearer ").ok());

  KeyStore keys;
  ASSERT_TRUE(keys.SetBootstrapKey("0123456789abcdef").ok());
  EXPECT_FALSE(keys.SetBootstrapKey("short").ok());
  std::string secret;
  auto k = keys.Create("acme", Role::kIngest, "gw", &secret);
  ASSERT_TRUE(k.ok());
  EXPECT_EQ(secret.rfind("locd_", 0), 0u);
  auto p = keys.Authenticate(secret);
  ASSERT_TRUE(p.ok());
  EXPECT_FALSE(p->global);
  EXPECT_EQ(p->tenant, "acme");
  EXPECT_TRUE(CheckAccess(*p, "acme", Access::kIngest).ok());
  EXPECT_EQ(CheckAccess(*p, "acme", Access::kRead).code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(CheckAccess(*p, "globex", Access::kIngest).code(), StatusCode::kPermissionDenied);
  auto g = keys.Authenticate("0123456789abcdef");
  ASSERT_TRUE(g.ok());
  EXPECT_TRUE(g->global);
  EXPECT_TRUE(CheckAccess(*g, "anyone", Access::kGlobalAdmin).ok());
  EXPECT_EQ(keys.Authenticate("nope").status().code(), StatusCode::kUnauthenticated);
  EXPECT_EQ(keys.List("acme").size(), 1u);
  ASSERT_TRUE(keys.Delete("acme", k->id).ok());
  EXPECT_FALSE(keys.Authenticate(secret).ok());
}

// --- DevicePipeline ---------------------------------------------------------------------

class PipelineTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto m = SiteMap::Create(SiteMapSpec{});
    ASSERT_TRUE(m.ok());
    map_ = m.value();
    DeviceSpec spec;
    spec.config.filter.kind = "test_integrator";
    dev_ = std::make_shared<Device>("t", "s", "d", 0, spec, 0);
    PipelineOptions o;
    o.reorder_window_ns = 100'000'000;  // 100 ms
    o.history_interval_ns = 0;
    o.history_capacity = 5;
    sink_ = std::make_unique<DeviceSink>(dev_.get(), nullptr, o.history_capacity);
    p_ = std::make_unique<DevicePipeline>(DeviceIdentity{dev_->name, dev_->id, dev_->site_name}, spec,
                                          std::make_unique<testing::IntegratorEstimator>(), map_, 1, o, sink_.get());
  }
  void Offer(uint64_t seq, double t, double dx, double dtheta = 0) {
    const int64_t t_ns = NanosFromSeconds(t);
    ResolvedEvent ev;
    ev.t = SecondsFromNanos(t_ns);
    ev.payload = OdometryIncrement{dx, 0, dtheta, 0};
    p_->Offer(seq, t_ns, ev, *map_, 1, /*now_ns=*/0, &out_);
  }
  Vec3 Pose() {
    p_->Publish();
    return dev_->latest()->est.pose;
  }
  std::shared_ptr<const SiteMap> map_;
  std::shared_ptr<Device> dev_;
  std::unique_ptr<DeviceSink> sink_;
  std::unique_ptr<DevicePipeline> p_;
  DeviceBatchOutcome out_;
};

TEST_F(PipelineTest, BuffersWithinWindowAndReleasesInTimeOrder) {
  Offer(1, 1.00, 1.0);
  Offer(2, 1.05, 0.0, M_PI / 2);
  EXPECT_EQ(p_->Ack().accepted_seq, 2u);
  EXPECT_EQ(p_->Ack().applied_seq, 0u);  // both within 100 ms of the latest: buffered
  Offer(3, 1.02, 0.0, -M_PI / 2);        // late but within the window: sorted in
  Offer(4, 1.20, 1.0);                   // watermark 1.10 releases seq 1, 3, 2
  EXPECT_EQ(p_->Ack().applied_seq, 3u);  // seq 4 still buffered
  EXPECT_EQ(p_->Ack().buffered, 1u);
  p_->FlushAll(0, &out_);
  const Vec3 x = Pose();
  // 1 m along x, turn -90 deg, turn +90 deg, 1 m along x: (2, 0).
  EXPECT_NEAR(x.x(), 2.0, 1e-12);
  EXPECT_NEAR(x.y(), 0.0, 1e-12);
  EXPECT_EQ(out_.accepted, 4u);
  EXPECT_EQ(out_.rejected, 0u);
}

TEST_F(PipelineTest, RejectsEventsOlderThanTheWatermarkAndCountsThem) {
  Offer(1, 2.0, 1.0);
  Offer(2, 1.85, 1.0);  // watermark 1.9: late
  EXPECT_EQ(out_.rejected, 1u);
  ASSERT_EQ(out_.rejected_list.size(), 1u);
  EXPECT_EQ(out_.rejected_list[0].status.code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(out_.rejected_list[0].seq, 2u);
  EXPECT_EQ(p_->Ack().accepted_seq, 2u);  // a resend of seq 2 is a duplicate, not re-judged
  p_->FlushAll(0, &out_);
  EXPECT_NEAR(Pose().x(), 1.0, 1e-12);
  EXPECT_EQ(dev_->stats().rejected_late, 1u);
}

TEST_F(PipelineTest, DuplicatesAreDroppedAndHistoryIsBounded) {
  for (uint64_t s = 1; s <= 10; ++s) Offer(s, 0.5 * static_cast<double>(s), 0.1);
  for (uint64_t s = 1; s <= 10; ++s) Offer(s, 0.5 * static_cast<double>(s), 0.1);
  EXPECT_EQ(out_.duplicates, 10u);
  p_->FlushAll(0, &out_);
  EXPECT_NEAR(Pose().x(), 1.0, 1e-12);
  EXPECT_EQ(dev_->history_size(), 5u);
  HistoryEntry h;
  int64_t oldest = 0;
  EXPECT_FALSE(dev_->HistoryAt(NanosFromSeconds(1.0), &h, &oldest));  // evicted
  ASSERT_TRUE(dev_->HistoryAt(NanosFromSeconds(4.2), &h, &oldest));
  EXPECT_EQ(h.seq, 8u);
}

// --- WatchSubscriber ----------------------------------------------------------------------

// A writer whose first write never completes until the test says so.
class StuckWriter : public WatchWriter {
 public:
  void Write(WatchItem item) override {
    std::lock_guard<std::mutex> l(mu);
    ++writes;
    last = std::move(item);
  }
  void Finish(Status) override { finished = true; }
  int Writes() {
    std::lock_guard<std::mutex> l(mu);
    return writes;
  }
  WatchItem Last() {
    std::lock_guard<std::mutex> l(mu);
    return last;
  }
  std::mutex mu;
  int writes = 0;
  std::atomic<bool> finished{false};
  WatchItem last;
};

bool Eventually(const std::function<bool()>& f) {
  for (int i = 0; i < 500; ++i) {
    if (f()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return f();
}

std::shared_ptr<PoseSnapshot> Pose(int device, uint64_t seq) {
  auto p = std::make_shared<PoseSnapshot>();
  p->device_name = "dev" + std::to_string(device);
  p->device_id = p->device_name;
  p->seq = seq;
  return p;
}

TEST(WatchSubscriberTest, ConflatesToOnePosePerDeviceWhileAWriteIsStuck) {
  WatchHub hub(WatchHub::Options{4});
  auto sub = hub.Subscribe("tenants/t/sites/s", WatchFilter{});
  StuckWriter w;
  sub->Attach(&w);
  hub.PublishPose("tenants/t/sites/s", Pose(0, 1));
  // The producer only wakes the idle subscriber; the timer thread starts the write.
  ASSERT_TRUE(Eventually([&] { return w.Writes() == 1; }));
  for (int i = 1; i < 1000; ++i) {
    for (int d = 0; d < 3; ++d) hub.PublishPose("tenants/t/sites/s", Pose(d, static_cast<uint64_t>(i + 1)));
    hub.PublishZoneEvent("tenants/t/sites/s", ZoneEventRecord{"dev0", "dev0", "z", i % 2 == 0, i, 0, 0});
  }
  EXPECT_EQ(w.Writes(), 1);  // the first write never completes
  const auto s = sub->stats();
  EXPECT_EQ(s.pending_poses, 3u);  // one per device: the latest
  EXPECT_EQ(s.pending_zone_events, 4u);
  EXPECT_EQ(s.zone_events_dropped_total, 995u);
  // dev0: 998 of its 999 later poses replaced, dev1/dev2: 998 each.
  EXPECT_EQ(s.conflated_total, 3u * 998u);
  // Completing the write delivers zone events first, then the latest pose of each device.
  for (int i = 0; i < 4; ++i) {
    sub->OnWriteDone(true);
    EXPECT_TRUE(w.Last().zone_event.has_value());
  }
  std::set<std::string> devices;
  for (int i = 0; i < 3; ++i) {
    sub->OnWriteDone(true);
    const WatchItem item = w.Last();
    ASSERT_TRUE(item.pose != nullptr);
    EXPECT_EQ(item.pose->seq, 1000u);
    EXPECT_TRUE(item.conflated);
    EXPECT_EQ(item.conflated_total, 3u * 998u);
    devices.insert(item.pose->device_name);
  }
  EXPECT_EQ(devices.size(), 3u);
  sub->OnWriteDone(true);
  EXPECT_EQ(w.Writes(), 1 + 4 + 3);  // nothing else pending
  // Idle again: the next publication is delivered, not conflated.
  hub.PublishPose("tenants/t/sites/s", Pose(1, 1001));
  ASSERT_TRUE(Eventually([&] { return w.Writes() == 9; }));
  EXPECT_FALSE(w.Last().conflated);
  EXPECT_EQ(w.Last().pose->seq, 1001u);
  sub->Close(Status::Unavailable("bye"));
  EXPECT_FALSE(w.finished);  // a write is in flight
  sub->OnWriteDone(true);
  EXPECT_TRUE(w.finished);
  sub->Detach();
  hub.Unsubscribe(sub);
}

// A stalled subscriber costs the producer nothing per pose: the feed is written once per
// publication whatever the number of subscribers, and only idle subscribers are woken.
TEST(WatchSubscriberTest, StalledSubscribersAreNotTouchedByProducers) {
  WatchHub hub(WatchHub::Options{4});
  std::vector<std::shared_ptr<WatchSubscriber>> subs;
  std::vector<std::unique_ptr<StuckWriter>> writers;
  for (int i = 0; i < 50; ++i) {
    subs.push_back(hub.Subscribe("tenants/t/sites/s", WatchFilter{}));
    writers.push_back(std::make_unique<StuckWriter>());
    subs.back()->Attach(writers.back().get());
  }
  hub.PublishPose("tenants/t/sites/s", Pose(0, 1));
  for (auto& w : writers) ASSERT_TRUE(Eventually([&] { return w->Writes() == 1; }));
  // Every subscriber is now stalled. 10,000 publications later each has written nothing more
  // and holds exactly one pending pose per device, the latest.
  for (int i = 2; i <= 10001; ++i) hub.PublishPose("tenants/t/sites/s", Pose(i % 2, static_cast<uint64_t>(i)));
  for (size_t i = 0; i < subs.size(); ++i) {
    EXPECT_EQ(writers[i]->Writes(), 1);
    const auto st = subs[i]->stats();
    EXPECT_EQ(st.pending_poses, 2u);
    subs[i]->OnWriteDone(true);
    const uint64_t seq = writers[i]->Last().pose->seq;
    EXPECT_TRUE(seq == 10000u || seq == 10001u) << seq;
    subs[i]->Close(Status::Unavailable("bye"));
    subs[i]->OnWriteDone(true);
    subs[i]->Detach();
    hub.Unsubscribe(subs[i]);
  }
}

// A tenant's watchers together write at most max_watch_updates_per_s poses; beyond it poses
// conflate and each device's latest still arrives.
TEST(WatchSubscriberTest, TenantWatchBudgetPacesPoseWritesAndKeepsTheLatest) {
  WatchHub hub(WatchHub::Options{4});
  TenantQuota q;
  q.max_watch_updates_per_s = 40;
  auto usage = std::make_shared<TenantUsage>("t", q);
  auto sub = hub.Subscribe("tenants/t/sites/s", WatchFilter{}, usage);
  StuckWriter w;
  sub->Attach(&w);
  const auto t0 = std::chrono::steady_clock::now();
  for (int round = 1; round <= 3; ++round)
    for (int d = 0; d < 100; ++d) hub.PublishPose("tenants/t/sites/s", Pose(d, static_cast<uint64_t>(round)));
  // Complete writes as they come until every device's round-3 pose arrived.
  std::set<std::string> latest;
  int completed = 0;
  for (int i = 0; i < 2000 && latest.size() < 100; ++i) {
    if (w.Writes() > completed) {
      const WatchItem item = w.Last();
      if (item.pose && item.pose->seq == 3) latest.insert(item.pose->device_name);
      ++completed;
      sub->OnWriteDone(true);
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(latest.size(), 100u);
  // One second's worth at once, then 40/s (an upper bound, not a timing assertion); the 300
  // publications conflated to about one write per device.
  EXPECT_LE(w.Writes(), 40 + static_cast<int>(elapsed * 40) + 2);
  EXPECT_LE(w.Writes(), 200);
  sub->Close(Status::Unavailable("bye"));
  sub->OnWriteDone(true);
  sub->Detach();
  hub.Unsubscribe(sub);
}

// --- configuration precedence -------------------------------------------------------------

TEST(ConfigTest, FlagsBeatEnvironmentBeatFile) {
  const std::string path = ::testing::TempDir() + "/locd_config_test.yaml";
  {
    std::ofstream f(path);
    f << "listen: 10.0.0.1:1\nallow-plaintext: true\nworkers: 3\nreorder_window_ms: 7\nlog:\n  format: json\n";
  }
  std::map<std::string, std::string> env = {{"LOCD_WORKERS", "5"}, {"LOCD_ADMIN_KEY", "env-admin-key-0123456"}};
  const char* argv[] = {"locd", "--config", path.c_str(), "--workers", "9"};
  LocdConfig cfg;
  std::string msg;
  ASSERT_EQ(ParseConfig(5, argv, env, &cfg, &msg), -1) << msg;
  EXPECT_EQ(cfg.server.listen, "10.0.0.1:1");                   // file
  EXPECT_EQ(cfg.server.engine.workers, 9);                      // flag over env over file
  EXPECT_EQ(cfg.server.admin_key, "env-admin-key-0123456");     // env
  EXPECT_EQ(cfg.server.engine.pipeline.reorder_window_ns, 7'000'000);
  EXPECT_EQ(cfg.log_format, "json");                            // nested key log.format

  const char* argv2[] = {"locd", "--config", path.c_str()};
  LocdConfig cfg2;
  ASSERT_EQ(ParseConfig(3, argv2, env, &cfg2, &msg), -1) << msg;
  EXPECT_EQ(cfg2.server.engine.workers, 5);  // env over file

  {
    std::ofstream f(path);
    f << "no_such_flag: 1\n";
  }
  LocdConfig cfg3;
  EXPECT_EQ(ParseConfig(3, argv2, {}, &cfg3, &msg), 2);
  EXPECT_NE(msg.find("no-such-flag"), std::string::npos) << msg;
  const char* argv4[] = {"locd", "--insecure-dev", "--log-format", "xml"};
  LocdConfig cfg4;
  EXPECT_EQ(ParseConfig(4, argv4, {}, &cfg4, &msg), 2);
  std::remove(path.c_str());
}

TEST(ConfigTest, TenantShareOfTheHttpWorkers) {
  std::string msg;
  const char* argv[] = {"locd", "--insecure-dev", "--http-tenant-requests", "3"};
  LocdConfig cfg;
  ASSERT_EQ(ParseConfig(4, argv, {{"LOCD_HTTP_TENANT_STREAMS", "5"}}, &cfg, &msg), -1) << msg;
  EXPECT_EQ(cfg.server.http_tenant_requests, 3);
  EXPECT_EQ(cfg.server.http_tenant_streams, 5);
  const char* unset[] = {"locd", "--insecure-dev"};
  LocdConfig cfg2;
  ASSERT_EQ(ParseConfig(2, unset, {}, &cfg2, &msg), -1) << msg;
  EXPECT_EQ(cfg2.server.http_tenant_requests, 0);  // 0 = derived from --http-threads at start
  const char* zero[] = {"locd", "--insecure-dev", "--http-tenant-requests", "0"};
  LocdConfig cfg3;
  EXPECT_EQ(ParseConfig(4, zero, {}, &cfg3, &msg), 2);
  EXPECT_NE(msg.find("--http-tenant-requests"), std::string::npos) << msg;
  const char* query[] = {"locd", "--insecure-dev", "--query-threads", "6", "--query-tenant-calls", "2"};
  LocdConfig cfg4;
  ASSERT_EQ(ParseConfig(6, query, {}, &cfg4, &msg), -1) << msg;
  EXPECT_EQ(cfg4.server.query_threads, 6);
  EXPECT_EQ(cfg4.server.query_tenant_calls, 2);
  const char* no_threads[] = {"locd", "--insecure-dev", "--query-threads", "0"};
  LocdConfig cfg5;
  EXPECT_EQ(ParseConfig(4, no_threads, {}, &cfg5, &msg), 2);
  EXPECT_NE(msg.find("--query-threads"), std::string::npos) << msg;
}

// --- FairExecutor: a tenant's jobs never take more than its share of the pool --------------

TEST(FairExecutorTest, AtMostPerKeyJobsOfAKeyRunAndAnotherKeyStartsMeanwhile) {
  FairExecutor ex(4, 2);
  std::mutex mu;
  std::condition_variable cv;
  bool release = false;
  std::atomic<int> a_running{0}, a_peak{0}, a_done{0};
  for (int i = 0; i < 8; ++i)
    ex.Submit("tenants/a", [&] {
      const int now = a_running.fetch_add(1) + 1;
      int p = a_peak.load();
      while (now > p && !a_peak.compare_exchange_weak(p, now)) {
      }
      std::unique_lock<std::mutex> l(mu);
      cv.wait(l, [&] { return release; });
      a_running.fetch_sub(1);
      a_done.fetch_add(1);
    });
  // a's two running jobs block; its six others wait. b's job starts at once on a free thread.
  for (int i = 0; i < 5000 && a_running.load() < 2; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_EQ(a_running.load(), 2);  // (no ASSERT: the blocked jobs must be released below)
  std::atomic<bool> b_ran{false};
  ex.Submit("tenants/b", [&] { b_ran.store(true); });
  for (int i = 0; i < 5000 && !b_ran.load(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_TRUE(b_ran.load());
  EXPECT_EQ(a_running.load(), 2);
  {
    std::lock_guard<std::mutex> l(mu);
    release = true;
  }
  cv.notify_all();
  ex.Stop();  // runs what is queued
  EXPECT_EQ(a_done.load(), 8);
  EXPECT_EQ(a_peak.load(), 2);
}

TEST(FairExecutorTest, OnePerKeyRunsAKeysJobsInOrderAndAfterStopInline) {
  FairExecutor ex(3);
  std::mutex mu;
  std::vector<int> order;
  std::atomic<int> running{0}, peak{0};
  for (int i = 0; i < 50; ++i)
    ex.Submit("k", [&, i] {
      const int now = running.fetch_add(1) + 1;
      int p = peak.load();
      while (now > p && !peak.compare_exchange_weak(p, now)) {
      }
      {
        std::lock_guard<std::mutex> l(mu);
        order.push_back(i);
      }
      running.fetch_sub(1);
    });
  ex.Stop();
  ASSERT_EQ(order.size(), 50u);
  for (int i = 0; i < 50; ++i) EXPECT_EQ(order[i], i);
  EXPECT_EQ(peak.load(), 1);
  bool inline_ran = false;
  ex.Submit("k", [&] { inline_ran = true; });
  EXPECT_TRUE(inline_ran);
}

TEST(TenantUsageTest, ReservationsKeepACountThenCommitQuotaExactWithoutHoldingALock) {
  TenantUsage usage("tenants/t");
  int64_t objects = 1;  // what count() sees: one object exists
  auto count = [&] { return objects; };
  auto a = usage.Reserve("max_devices", 3, count);
  ASSERT_TRUE(a.ok());
  // A second creation is admitted while the first one is still committing (nothing held).
  auto b = usage.Reserve("max_devices", 3, count);
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(usage.reserved("max_devices"), 2);
  // 1 object + 2 places: the quota of 3 is reached.
  auto c = usage.Reserve("max_devices", 3, count);
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), StatusCode::kResourceExhausted);
  EXPECT_NE(c.status().message().find("max_devices (3)"), std::string::npos) << c.status().message();
  // Another quota of the tenant is counted apart.
  EXPECT_TRUE(usage.Reserve("max_webhooks", 1, [] { return int64_t{0}; }).ok());
  // a commits: its object is counted and its place let go in one step.
  a->Publish([&] { ++objects; });
  EXPECT_EQ(usage.reserved("max_devices"), 1);
  EXPECT_FALSE(usage.Reserve("max_devices", 3, count).ok());  // 2 objects + 1 place
  // b fails: dropped unpublished, its place is back.
  { auto gone = std::move(b).value(); }
  EXPECT_EQ(usage.reserved("max_devices"), 0);
  EXPECT_TRUE(usage.Reserve("max_devices", 3, count).ok());
  EXPECT_EQ(usage.reserved("max_devices"), 0);  // that one was dropped at once too
}

TEST(KeyLimiterTest, AtMostLimitSlotsPerKeyReleasedWithTheLastCopy) {
  KeyLimiter lim(2);
  auto a1 = lim.TryAcquire("tenants/a");
  auto a2 = lim.TryAcquire("tenants/a");
  ASSERT_NE(a1, nullptr);
  ASSERT_NE(a2, nullptr);
  EXPECT_EQ(lim.TryAcquire("tenants/a"), nullptr);  // a holds its two
  auto b = lim.TryAcquire("tenants/b");               // b is not affected
  EXPECT_NE(b, nullptr);
  EXPECT_NE(lim.TryAcquire(""), nullptr);             // the global admin is a key of its own
  auto copy = a1;                                     // a slot kept by two owners (a stream)
  a1.reset();
  EXPECT_EQ(lim.TryAcquire("tenants/a"), nullptr);
  copy.reset();
  EXPECT_NE(lim.TryAcquire("tenants/a"), nullptr);
  EXPECT_EQ(KeyLimiter(0).limit(), 1);  // never less than one
}

TEST(KeyLimiterTest, OneRequestMayWaitBrieflyForASlotOthersAreRefusedAtOnce) {
  using std::chrono::milliseconds;
  KeyLimiter lim(1);
  auto held = lim.TryAcquire("t");
  ASSERT_NE(held, nullptr);
  EXPECT_EQ(lim.TryAcquire("t", milliseconds(30)), nullptr);  // nobody lets go: refused after the grace
  std::atomic<bool> got{false};
  std::thread waiter([&] { got.store(lim.TryAcquire("t", milliseconds(10'000)) != nullptr); });
  // While one waits, a second is refused at once (no second worker spent waiting).
  for (int i = 0; i < 10'000 && lim.waiting("t") == 0; ++i) std::this_thread::sleep_for(milliseconds(1));
  ASSERT_EQ(lim.waiting("t"), 1);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(lim.TryAcquire("t", milliseconds(5'000)), nullptr);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, milliseconds(2'000));
  held.reset();  // the waiter gets the slot
  waiter.join();
  EXPECT_TRUE(got.load());
}

TEST(KeyLimiterTest, SlotsOutliveTheLimiterAndConcurrentUseStaysWithinTheLimit) {
  std::shared_ptr<const void> kept;
  {
    KeyLimiter lim(1);
    kept = lim.TryAcquire("k");
  }
  kept.reset();  // releases into the limiter's state, which the slot keeps alive
  KeyLimiter lim(3);
  std::atomic<int> inside{0}, peak{0}, refused{0};
  std::vector<std::thread> threads;
  for (int i = 0; i < 8; ++i)
    threads.emplace_back([&] {
      for (int j = 0; j < 2000; ++j) {
        auto slot = lim.TryAcquire("t");
        if (!slot) {
          refused.fetch_add(1);
          continue;
        }
        const int now = inside.fetch_add(1) + 1;
        int p = peak.load();
        while (now > p && !peak.compare_exchange_weak(p, now)) {
        }
        inside.fetch_sub(1);
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_LE(peak.load(), 3);
  EXPECT_NE(lim.TryAcquire("t"), nullptr);  // everything was given back
}

}  // namespace
}  // namespace locd::server
