// Fuzzes the RFID vehicle filters with event sequences: the bytes choose a filter kind and a
// sequence of events — odometry increments, read cycles of the map's tags, pose fixes and
// manual poses — which go through Resolve (what ValidateEvent and the map refuse never reaches
// a filter, as in the daemon) and are applied in order, with times that may repeat or go back.
//
// Properties beyond "no crash": after every event the estimate is finite and its covariance
// symmetric with no negative variance; an event the filter refuses as INVALID_ARGUMENT (a time
// going back) leaves the estimate bit for bit as it was; every error names what failed; a
// snapshot taken at the end loads into a new filter of the same kind, which then answers the
// next event bit for bit as the original does.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "core/filters/estimator.h"
#include "core/filters/factory.h"
#include "core/filters/filter_spec.h"
#include "core/map/site_map.h"
#include "tests/fuzz/fuzz_util.h"

namespace locd::fuzz {
namespace {

// The first byte of an input indexes this list; tests/fuzz/make_filter_events_seeds.py (KINDS)
// encodes its seeds with the same order: change both together.
constexpr const char* kKinds[] = {"odometry", "qekf", "cekf", "cekf_ht", "cekf_pass", "cekf_mh", "pf:30"};
constexpr int kRows = 8, kCols = 8;
constexpr double kPitch = 0.25;
constexpr size_t kMaxEvents = 4000;

const std::shared_ptr<const SiteMap>& Map() {
  static const std::shared_ptr<const SiteMap> map = [] {
    SiteMapSpec spec;
    spec.tag_grids.push_back(TagGrid{.id_prefix = "T", .pitch = kPitch, .rows = kRows, .cols = kCols});
    auto m = SiteMap::Create(spec);
    if (!m.ok()) std::abort();
    return *m;
  }();
  return map;
}

// Reads the input front to back; past the end every read gives 0.
class Bytes {
 public:
  Bytes(const uint8_t* d, size_t n) : d_(d), n_(n) {}
  bool done() const { return i_ >= n_; }
  uint8_t u8() { return i_ < n_ ? d_[i_++] : 0; }
  uint16_t u16() { return static_cast<uint16_t>(u8() | (u8() << 8)); }
  // A value in [lo, hi] (65536 steps), or, when `raw` is set, the next 8 bytes as a double
  // (NaN, infinities, huge values: what validation must refuse).
  double num(double lo, double hi, bool raw) {
    if (raw) {
      uint64_t b = 0;
      for (int k = 0; k < 8; ++k) b |= static_cast<uint64_t>(u8()) << (8 * k);
      double v;
      std::memcpy(&v, &b, sizeof v);
      return v;
    }
    return lo + (hi - lo) * (u16() / 65535.0);
  }

 private:
  const uint8_t* d_;
  size_t n_, i_ = 0;
};

bool SameBits(const Estimate& a, const Estimate& b) {
  return std::memcmp(a.pose.data(), b.pose.data(), sizeof(double) * 3) == 0 &&
         std::memcmp(a.cov.data(), b.cov.data(), sizeof(double) * 9) == 0 && a.status == b.status && a.t == b.t;
}

void CheckEstimate(const Estimator& f, const char* kind) {
  const Estimate e = f.estimate();
  FUZZ_CHECK(e.pose.allFinite() && e.cov.allFinite(), std::string(kind) + ": estimate not finite");
  const double scale = std::max(1.0, e.cov.cwiseAbs().maxCoeff());
  FUZZ_CHECK((e.cov - e.cov.transpose()).cwiseAbs().maxCoeff() <= 1e-9 * scale,
             std::string(kind) + ": covariance not symmetric");
  for (int k = 0; k < 3; ++k) FUZZ_CHECK(e.cov(k, k) >= 0, std::string(kind) + ": negative variance");
}

// The next event, or nothing when the bytes describe one that Resolve refuses. SetPose events
// come back as a pose fix with set_pose = true.
struct Next {
  bool valid = false;
  bool set_pose = false;
  ResolvedEvent e;
};

Next Decode(Bytes& in, double* t, const SiteMap& map) {
  const uint8_t op = in.u8();
  const bool raw = (op & 0x80) != 0;
  // Time step 0..63 ms (0: the same time again, refused for a second motion increment); bit 6
  // of the op steps back 5 ms instead (refused as going back).
  const double dt = (op & 0x40) ? -0.005 : 0.001 * (in.u8() & 0x3f);
  *t = std::max(0.0, *t + dt);
  Event ev;
  ev.t = QuantizeTime(*t);
  Next out;
  switch (op % 4) {
    case 0: {
      OdometryIncrement u;
      u.dx = in.num(-0.05, 0.05, raw);
      u.dy = in.num(-0.01, 0.01, false);
      u.dtheta = in.num(-0.3, 0.3, false);
      ev.payload = u;
      break;
    }
    case 1: {
      RfidScanEvent s;
      const int n = in.u8() % 4;
      for (int k = 0; k < n; ++k) s.tag_ids.push_back(map.tag(in.u8() % map.tags().size()).id);
      ev.payload = s;
      break;
    }
    case 2:
    case 3: {
      PoseFix f;
      f.x = in.num(-0.5, kPitch * kCols + 0.5, raw);
      f.y = in.num(-0.5, kPitch * kRows + 0.5, false);
      f.has_theta = (in.u8() & 1) != 0 || op % 4 == 3;
      f.theta = in.num(-4, 4, false);
      const double vx = std::pow(10.0, in.num(-8, 1, false)), vy = std::pow(10.0, in.num(-8, 1, false));
      const double vt = std::pow(10.0, in.num(-8, 1, false));
      f.cov = {vx, 0, 0, 0, vy, 0, 0, 0, f.has_theta ? vt : 0.0};
      ev.payload = f;
      out.set_pose = op % 4 == 3;
      break;
    }
  }
  auto r = Resolve(ev, map);
  if (!r.ok()) {
    FUZZ_CHECK(!r.status().message().empty(), "Resolve: empty error message");
    return out;
  }
  out.valid = true;
  out.e = std::move(*r);
  return out;
}

Status ApplyNext(Estimator& f, const Next& n) {
  if (!n.set_pose) return f.Apply(n.e);
  const auto& fix = std::get<PoseFix>(n.e.payload);
  Mat3 cov;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) cov(i, j) = fix.Cov(i, j);
  return f.SetPose(n.e.t, Vec3(fix.x, fix.y, fix.theta), cov);
}

void TestOne(const uint8_t* data, size_t size) {
  if (size < 1) return;
  Bytes in(data, size);
  const char* kind = kKinds[in.u8() % std::size(kKinds)];
  DeviceConfig cfg;
  cfg.reader.shape = DetectionShape::kCircle;
  cfg.reader.radius = 0.1;
  cfg.reader.R = Mat2::Identity() * (0.005 * 0.005);
  cfg.odometry.alpha *= 50.0;
  FUZZ_CHECK(ParseFilterSpec(kind, &cfg.filter).ok(), std::string("spec ") + kind);
  auto made = MakeEstimator(cfg, Map());
  FUZZ_CHECK(made.ok(), std::string(kind) + ": " + made.status().ToString());
  Estimator& f = **made;
  const SiteMap& map = *Map();
  double t = 0;
  Next last;
  size_t applied = 0, refused = 0, invalid = 0;
  for (size_t k = 0; k < kMaxEvents && !in.done(); ++k) {
    Next n = Decode(in, &t, map);
    if (!n.valid) {
      ++invalid;
      continue;
    }
    const Estimate before = f.estimate();
    const Status st = ApplyNext(f, n);
    if (!st.ok()) {
      ++refused;
      FUZZ_CHECK(!st.message().empty(), std::string(kind) + ": error without a message");
      if (st.code() == StatusCode::kInvalidArgument)
        FUZZ_CHECK(SameBits(before, f.estimate()), std::string(kind) + ": refused event changed the estimate: " + st.ToString());
    } else {
      ++applied;
      last = n;
    }
    CheckEstimate(f, kind);
  }
  // LOCD_FUZZ_VERBOSE=1: what an input did (to check that seeds reach tracking).
  static const bool verbose = std::getenv("LOCD_FUZZ_VERBOSE") != nullptr;
  if (verbose)
    std::fprintf(stderr, "%s: %zu applied, %zu refused, %zu not resolved; status %d (%s)\n", kind, applied, refused,
                 invalid, static_cast<int>(f.estimate().status), f.estimate().reason.c_str());
  // Snapshot: a new filter loaded from it answers the last accepted event again (time moved
  // on by 1 ms) exactly as the original.
  std::string snap;
  f.SaveState(&snap);
  auto copy = MakeEstimator(cfg, Map());
  FUZZ_CHECK(copy.ok(), "second estimator");
  const Status loaded = (*copy)->LoadState(snap);
  FUZZ_CHECK(loaded.ok(), std::string(kind) + ": own snapshot refused: " + loaded.ToString());
  FUZZ_CHECK(SameBits(f.estimate(), (*copy)->estimate()), std::string(kind) + ": restored estimate differs");
  if (last.valid) {
    last.e.t = QuantizeTime(std::max(last.e.t, f.last_time()) + 0.001);
    const Status a = ApplyNext(f, last), b = ApplyNext(**copy, last);
    FUZZ_CHECK(a.code() == b.code(), std::string(kind) + ": restored filter answers differently");
    FUZZ_CHECK(SameBits(f.estimate(), (*copy)->estimate()), std::string(kind) + ": restored filter diverges");
  }
}

}  // namespace
}  // namespace locd::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  locd::fuzz::TestOne(data, size);
  return 0;
}
