// Estimator state snapshots (Estimator::SaveState / LoadState) and their byte codec
// (core/common/byte_io.h): for every filter kind, an estimator restored from a snapshot taken
// at any point of a scenario run gives bit-identical outputs for the rest of the run; bad
// records (truncated at any length, corrupted, another version, kind or particle count) fail
// with a clear Status and leave the estimator unchanged.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/common/byte_io.h"
#include "core/filters/cekf_mh.h"
#include "core/filters/factory.h"
#include "core/filters/particle_filter.h"
#include "core/filters/rfid_kalman_filter.h"
#include "core/sim/evaluator.h"
#include "core/sim/scenario.h"
#include "core/sim/simulation.h"
#include "tests/core/scenario_run.h"

namespace locd {
namespace {

// ---------------------------------------------------------------------------------------
// ByteWriter / ByteReader

TEST(ByteIo, RoundTripIsExactLittleEndianAndBitForBit) {
  std::string buf;
  ByteWriter w(&buf);
  w.U8(0xab);
  w.U32(0x01020304);
  w.U64(0x1122334455667788ULL);
  w.I64(-2);
  const double odd[] = {-0.0, std::numeric_limits<double>::infinity(), std::numeric_limits<double>::denorm_min(),
                        std::bit_cast<double>(0x7ff8000000000123ULL) /* NaN with a payload */, 0.1};
  for (double d : odd) w.F64(d);
  w.Str("pf");
  w.Bool(true);
  Mat3 m;
  m << 1, 2, 3, 4, 5, 6, 7, 8, 9;
  w.Mat(m);
  EXPECT_EQ(buf.substr(1, 4), std::string("\x04\x03\x02\x01", 4));  // little-endian

  ByteReader r(buf);
  uint8_t u8 = 0;
  uint32_t u32 = 0;
  uint64_t u64 = 0;
  int64_t i64 = 0;
  ASSERT_TRUE(r.U8(&u8) && r.U32(&u32) && r.U64(&u64) && r.I64(&i64));
  EXPECT_EQ(u8, 0xab);
  EXPECT_EQ(u32, 0x01020304u);
  EXPECT_EQ(u64, 0x1122334455667788ULL);
  EXPECT_EQ(i64, -2);
  for (double d : odd) {
    double x = 1;
    ASSERT_TRUE(r.F64(&x));
    EXPECT_EQ(std::bit_cast<uint64_t>(x), std::bit_cast<uint64_t>(d));
  }
  std::string s;
  bool b = false;
  Mat3 m2 = Mat3::Zero();
  ASSERT_TRUE(r.Str(&s) && r.Bool(&b) && r.Mat(&m2));
  EXPECT_EQ(s, "pf");
  EXPECT_TRUE(b);
  EXPECT_EQ(m2, m);
  EXPECT_TRUE(r.empty());
  EXPECT_TRUE(r.status().ok());
}

TEST(ByteIo, UnderflowFailsLeavesTheOutputAndIsSticky) {
  const std::string buf("\x01\x02\x03", 3);
  ByteReader r(buf);
  uint32_t v = 7;
  EXPECT_FALSE(r.U32(&v));
  EXPECT_EQ(v, 7u);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("truncated"), std::string::npos) << r.status().message();
  uint8_t b = 9;
  EXPECT_FALSE(r.U8(&b));  // enough bytes, but the reader has failed
  EXPECT_EQ(b, 9);
  EXPECT_EQ(r.offset(), 0u);
}

TEST(ByteIo, LengthsAndCountsAreCheckedBeforeAllocating) {
  std::string buf;
  ByteWriter w(&buf);
  w.U32(0xffffffffu);  // a 4 GiB string or a 4-billion element count
  w.U32(1);
  {
    ByteReader r(buf);
    std::string s = "kept";
    EXPECT_FALSE(r.Str(&s));
    EXPECT_EQ(s, "kept");
  }
  {
    ByteReader r(buf);
    uint32_t n = 3;
    EXPECT_FALSE(r.Count(&n, 0xffffffffu, 8, "particles"));
    EXPECT_EQ(n, 3u);
  }
  {
    ByteReader r(buf);
    uint32_t n = 3;
    EXPECT_FALSE(r.Count(&n, 10, 1, "hypotheses"));
    EXPECT_NE(r.status().message().find("hypotheses: count 4294967295 exceeds the maximum 10"), std::string::npos)
        << r.status().message();
  }
  ByteReader r(std::string_view("\x02", 1));
  bool b = false;
  EXPECT_FALSE(r.Bool(&b));
  EXPECT_NE(r.status().message().find("not a bool"), std::string::npos);
}

// ---------------------------------------------------------------------------------------
// Scenario runs

using namespace locd::testing;  // NOLINT: the scenario runs (tests/core/scenario_run.h)

std::string Snapshot(const Estimator& e) {
  std::string s;
  e.SaveState(&s);
  return s;
}

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }
template <typename M>
bool SameBits(const Eigen::MatrixBase<M>& a, const Eigen::MatrixBase<M>& b) {
  const typename M::PlainObject x = a, y = b;
  return std::memcmp(x.data(), y.data(), sizeof(double) * x.size()) == 0;
}

// "" iff a and b are bit-identical; otherwise what differs.
std::string Diff(const Estimate& a, const Estimate& b) {
  std::string d;
  if (!SameBits(a.t, b.t)) d += " t";
  if (!SameBits(a.pose, b.pose)) d += " pose";
  if (!SameBits(a.cov, b.cov)) d += " cov";
  if (a.has_velocity != b.has_velocity) d += " has_velocity";
  if (!SameBits(a.velocity, b.velocity)) d += " velocity";
  if (!SameBits(a.velocity_cov, b.velocity_cov)) d += " velocity_cov";
  if (a.status != b.status) d += " status";
  if (a.reason != b.reason) d += " reason ('" + a.reason + "' vs '" + b.reason + "')";
  return d;
}

// Runs `ref` over run.events[from..) and, in lockstep, a fresh estimator restored from ref's
// snapshot at every event index i (before event i) for which save(i, ref) holds. After
// every event each restored copy must return the same Status and a bit-identical estimate;
// at the end its snapshot must equal ref's. Returns the number of restored copies.
int CheckRestoredCopies(Estimator* ref, const DeviceConfig& cfg, const ScenarioRun& run, size_t from,
                        const std::function<bool(size_t, const Estimator&)>& save) {
  struct Copy {
    size_t at;
    std::unique_ptr<Estimator> e;
  };
  std::vector<Copy> copies;
  for (size_t i = from; i <= run.events.size(); ++i) {
    if (save(i, *ref)) {
      const std::string snap = Snapshot(*ref);
      std::unique_ptr<Estimator> c = Make(cfg, run);
      const Status st = c->LoadState(snap);
      EXPECT_TRUE(st.ok()) << cfg.filter.kind << " at event " << i << ": " << st.ToString();
      if (!st.ok()) return -1;
      EXPECT_EQ(Snapshot(*c), snap) << cfg.filter.kind << ": re-saving a restored estimator";
      EXPECT_EQ(Diff(c->estimate(), ref->estimate()), "") << cfg.filter.kind << " at event " << i;
      copies.push_back({i, std::move(c)});
    }
    if (i == run.events.size()) break;
    const Status sr = ref->Apply(run.events[i]);
    const Estimate er = ref->estimate();
    for (Copy& c : copies) {
      const Status sc = c.e->Apply(run.events[i]);
      const std::string d = Diff(c.e->estimate(), er);
      if (sc.code() != sr.code() || sc.message() != sr.message() || !d.empty()) {
        ADD_FAILURE() << cfg.filter.kind << " restored at event " << c.at << ", event " << i << ": status '"
                      << sc.ToString() << "' vs '" << sr.ToString() << "';" << d;
        return -1;
      }
    }
  }
  const std::string final_ref = Snapshot(*ref);
  for (const Copy& c : copies) EXPECT_EQ(Snapshot(*c.e), final_ref) << cfg.filter.kind << " restored at " << c.at;
  return static_cast<int>(copies.size());
}

std::unique_ptr<Estimator> Start(const DeviceConfig& cfg, const ScenarioRun& run, bool set_pose) {
  std::unique_ptr<Estimator> e = Make(cfg, run);
  if (e && set_pose && run.initial_pose) {
    EXPECT_TRUE(e->SetPose(0.0, run.initial_pose->pose, run.initial_pose->cov).ok());
  }
  return e;
}

class EstimatorState : public ::testing::TestWithParam<std::string> {};

// Snapshots before the first event, while initializing, right when tracking starts and at a
// quarter, half and three quarters of the run; for the Wi-Fi kinds both with the scenario's
// initial pose (ekf_wifi_mh splits into heading hypotheses) and initialized from scans.
TEST_P(EstimatorState, RestoredEstimatorContinuesBitForBit) {
  const std::string kind = GetParam();
  const ScenarioRun& run = RunFor(kind);
  const DeviceConfig cfg = ConfigFor(kind, run);
  const size_t n = run.events.size();
  for (bool set_pose : IsWifi(kind) ? std::vector<bool>{true, false} : std::vector<bool>{false}) {
    SCOPED_TRACE(set_pose ? "with the initial pose" : "initialized from the sensors");
    std::unique_ptr<Estimator> ref = Start(cfg, run, set_pose);
    bool was_tracking = false;
    bool saw_initializing = false;
    size_t max_bytes = 0;
    const int copies = CheckRestoredCopies(ref.get(), cfg, run, 0, [&](size_t i, const Estimator& e) {
      const TrackStatus s = e.estimate().status;
      const bool first_tracking = !was_tracking && s == TrackStatus::kTracking;
      was_tracking = was_tracking || s == TrackStatus::kTracking;
      const bool initializing = s == TrackStatus::kInitializing && i == 5;
      saw_initializing = saw_initializing || initializing;
      const bool save = i == 0 || initializing || first_tracking || i == n / 4 || i == n / 2 || i == 3 * n / 4;
      if (save) max_bytes = std::max(max_bytes, Snapshot(e).size());
      return save;
    });
    EXPECT_GE(copies, 4);
    EXPECT_TRUE(was_tracking);
    if (!set_pose) {
      EXPECT_TRUE(saw_initializing) << "no snapshot while initializing";
    }
    std::printf("[ state    ] %-12s %-28s %zu events, largest snapshot %zu bytes\n", kind.c_str(),
                set_pose ? "(initial pose)" : "", n, max_bytes);
  }
}

// A diverged estimator (numerical failure: RFID filters by their test hook, Wi-Fi filters by
// an absurd but finite IMU increment) is restored as diverged and re-initializes exactly
// like the original.
TEST_P(EstimatorState, DivergedEstimatorIsRestoredExactly) {
  const std::string kind = GetParam();
  const ScenarioRun& run = RunFor(kind);
  const DeviceConfig cfg = ConfigFor(kind, run, 300);
  std::unique_ptr<Estimator> ref = Start(cfg, run, true);
  size_t half = run.events.size() / 2;
  while (run.events[half].t == run.events[half - 1].t) ++half;  // room for an event in between
  for (size_t i = 0; i < half; ++i) ref->Apply(run.events[i]);
  ASSERT_EQ(ref->estimate().status, TrackStatus::kTracking) << kind;
  if (auto* k = dynamic_cast<RfidKalmanFilter*>(ref.get())) k->InjectNumericalFailureForTest();
  if (auto* p = dynamic_cast<ParticleFilter*>(ref.get())) p->InjectNumericalFailureForTest();
  if (auto* b = dynamic_cast<CekfMh*>(ref.get())) b->InjectNumericalFailureForTest();
  size_t from = half;
  if (IsWifi(kind)) {
    // Between two events: an IMU increment that overflows the covariance.
    const double t = 0.5 * (run.events[half - 1].t + run.events[half].t);
    const Status st = ref->Apply(ResolvedEvent{t, ImuIncrement{1e300, 1e300, 1.0}});
    EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
  } else {
    // The next committed update fails.
    Status st;
    while (st.ok() && from < run.events.size()) st = ref->Apply(run.events[from++]);
    EXPECT_EQ(st.code(), StatusCode::kInternal) << st.ToString();
  }
  ASSERT_EQ(ref->estimate().status, TrackStatus::kDiverged) << kind << ": " << ref->estimate().reason;
  bool recovered = false;
  const int copies = CheckRestoredCopies(ref.get(), cfg, run, from, [&](size_t i, const Estimator& e) {
    const bool diverged = e.estimate().status == TrackStatus::kDiverged;
    recovered = recovered || !diverged;
    return i == from || (diverged && i == from + 20);
  });
  EXPECT_EQ(copies, 2);
  EXPECT_TRUE(recovered) << kind << " never re-initialized after diverging";
}

// A snapshot cut at every length fails with INVALID_ARGUMENT and leaves the target as it
// was; flipping any single byte never crashes, and a load it fails leaves the target as it
// was too.
TEST_P(EstimatorState, TruncatedOrCorruptedStateFailsCleanly) {
  const std::string kind = GetParam();
  const ScenarioRun& run = RunFor(kind);
  const DeviceConfig cfg = ConfigFor(kind, run, 16);
  std::unique_ptr<Estimator> src = Start(cfg, run, true);
  std::unique_ptr<Estimator> target = Start(cfg, run, true);
  const size_t n = run.events.size();
  for (size_t i = 0; i < n / 2; ++i) {
    src->Apply(run.events[i]);
    if (i < n / 4) target->Apply(run.events[i]);
  }
  const std::string snap = Snapshot(*src);
  const std::string before = Snapshot(*target);
  ASSERT_NE(snap, before);
  for (size_t len = 0; len < snap.size(); ++len) {
    const Status st = target->LoadState(std::string_view(snap).substr(0, len));
    ASSERT_EQ(st.code(), StatusCode::kInvalidArgument) << kind << ": prefix of " << len << " bytes: " << st.ToString();
    ASSERT_EQ(Snapshot(*target), before) << kind << ": prefix of " << len << " bytes changed the estimator";
  }
  int refused = 0;
  for (size_t k = 0; k < snap.size(); ++k) {
    std::string bad = snap;
    bad[k] = static_cast<char>(bad[k] ^ 0x5a);
    const Status st = target->LoadState(bad);
    if (st.ok()) {
      ASSERT_TRUE(target->LoadState(before).ok());
    } else {
      ++refused;
      ASSERT_EQ(Snapshot(*target), before) << kind << ": corrupt byte " << k << " changed the estimator";
    }
  }
  EXPECT_GT(refused, 0);
  EXPECT_EQ(target->LoadState(snap + "x").message(),
            "estimator state of kind '" + kind + "': 1 trailing bytes");
  EXPECT_EQ(Snapshot(*target), before);
  ASSERT_TRUE(target->LoadState(snap).ok());
  EXPECT_EQ(Snapshot(*target), snap);
}

INSTANTIATE_TEST_SUITE_P(Kinds, EstimatorState, ::testing::ValuesIn(KnownFilterKinds()),
                         [](const ::testing::TestParamInfo<std::string>& p) { return p.param; });

// ---------------------------------------------------------------------------------------
// Header checks

std::unique_ptr<Estimator> TrackingPf(int particles) {
  const DeviceConfig cfg = ConfigFor("pf", RfidRun(), particles);
  std::unique_ptr<Estimator> e = Make(cfg, RfidRun());
  for (size_t i = 0; i < 4000; ++i) e->Apply(RfidRun().events[i]);
  EXPECT_EQ(e->estimate().status, TrackStatus::kTracking);
  return e;
}

TEST(EstimatorStateHeader, AnotherVersionIsRefusedWithBothVersions) {
  const std::string snap = Snapshot(*TrackingPf(100));
  std::unique_ptr<Estimator> e = Make(ConfigFor("pf", RfidRun(), 100), RfidRun());
  const std::string before = Snapshot(*e);
  std::string bad = snap;
  bad[4] = 5;  // version (u32 at byte 4, little-endian)
  Status st = e->LoadState(bad);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(st.message(), "estimator state version 5, this build reads 2 to 4");
  bad[4] = 1;
  st = e->LoadState(bad);
  EXPECT_EQ(st.message(), "estimator state version 1, this build reads 2 to 4");
  bad[4] = 2;  // the pf's layout did not change in versions 3 and 4
  ASSERT_TRUE(e->LoadState(bad).ok());
  EXPECT_EQ(Snapshot(*e), snap);
  e = Make(ConfigFor("pf", RfidRun(), 100), RfidRun());
  bad = snap;
  bad[0] = 'X';
  EXPECT_NE(e->LoadState(bad).message().find("not an estimator state"), std::string::npos);
  EXPECT_EQ(Snapshot(*e), before);
}

// State version 3 added the odometry covariance of each cekf_ht / cekf_pass pass in progress.
// A version 2 state is still read: without passes in progress its layout is the same (it
// loads, and re-saving it gives the current record, which for cekf_pass is version 3's; version 4
// changed only pf_wifi); with passes, the version 2 reader
// expects no covariance, so the same bytes relabelled as version 2 are refused — the reader
// follows the version it is given.
TEST(EstimatorStateHeader, VersionTwoChordStateIsReadWithoutThePassCovariance) {
  const ScenarioRun& run = RfidRun();
  const DeviceConfig cfg = ConfigFor("cekf_pass", run);
  std::unique_ptr<Estimator> e = Make(cfg, run);
  int without_passes = 0, with_passes = 0;
  for (size_t i = 0; i < 6000 && i < run.events.size(); ++i) {
    ASSERT_TRUE(e->Apply(run.events[i]).ok());
    if (e->estimate().status != TrackStatus::kTracking || i % 25 != 0) continue;
    const std::string v3 = Snapshot(*e);
    std::string v2 = v3;
    v2[4] = 2;
    std::unique_ptr<Estimator> c = Make(cfg, run);
    const Status st = c->LoadState(v2);
    if (st.ok()) {
      ++without_passes;
      EXPECT_EQ(Snapshot(*c), v3) << "event " << i;
    } else {
      ++with_passes;
      EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << st.ToString();
    }
  }
  EXPECT_GT(without_passes, 0);
  EXPECT_GT(with_passes, 0);
}

TEST(EstimatorStateHeader, AnotherKindIsRefusedNamingBothKinds) {
  const std::string snap = Snapshot(*TrackingPf(100));
  std::unique_ptr<Estimator> cekf = Make(ConfigFor("cekf", RfidRun()), RfidRun());
  const std::string before = Snapshot(*cekf);
  const Status st = cekf->LoadState(snap);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(st.message(), "state of kind 'pf' cannot be loaded into 'cekf'");
  EXPECT_EQ(Snapshot(*cekf), before);
}

TEST(EstimatorStateHeader, ParticleCountMustMatchTheConfiguration) {
  const std::string snap = Snapshot(*TrackingPf(1000));
  std::unique_ptr<Estimator> pf = Make(ConfigFor("pf", RfidRun(), 500), RfidRun());
  const std::string before = Snapshot(*pf);
  const Status st = pf->LoadState(snap);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(st.message(),
            "estimator state of kind 'pf': state has 1000 particles, this filter has 500 (filter.particles)");
  EXPECT_EQ(Snapshot(*pf), before);
}

// An estimator without snapshot support says so instead of restoring half of its state.
class NoSnapshots final : public Estimator {
 public:
  Estimate estimate() const override { return {}; }
  std::string_view kind() const override { return "no_snapshots"; }
  std::unique_ptr<Estimator> Clone() const override { return std::make_unique<NoSnapshots>(*this); }
  size_t MemoryBytes() const override { return sizeof(*this); }

 protected:
  Status DoSetPose(double, const Vec3&, const Mat3&) override { return Status::Ok(); }
  void DoReset() override {}
};

TEST(EstimatorStateHeader, EstimatorWithoutSupportIsUnimplemented) {
  NoSnapshots e;
  const Status st = e.LoadState(Snapshot(e));
  EXPECT_EQ(st.code(), StatusCode::kUnimplemented);
  EXPECT_EQ(st.message(), "filter 'no_snapshots' does not support state snapshots");
}

}  // namespace
}  // namespace locd
