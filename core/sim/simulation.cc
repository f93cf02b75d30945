#include "core/sim/simulation.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <tuple>

#include "core/models/imu_model.h"
#include "core/models/rssi_model.h"
#include "core/sim/imu_simulator.h"
#include "core/sim/labyrinth.h"
#include "core/sim/odometry_simulator.h"
#include "core/sim/rfid_simulator.h"
#include "core/sim/trajectory.h"
#include "core/sim/wifi_simulator.h"

namespace locd::sim {
namespace {

// The true pose at motion sample times, interpolated linearly in between (consistent with the
// zero-order-hold discretisation of the motion models).
class TruthTrack {
 public:
  void Add(int64_t t, const Vec3& p) {
    t_.push_back(t);
    p_.push_back(p);
  }
  Pose2 At(int64_t t) const {
    if (t <= t_.front()) return Pose2::FromVec(p_.front());
    if (t >= t_.back()) return Pose2::FromVec(p_.back());
    const size_t i = std::upper_bound(t_.begin(), t_.end(), t) - t_.begin();  // t_[i-1] <= t < t_[i]
    const double f = static_cast<double>(t - t_[i - 1]) / static_cast<double>(t_[i] - t_[i - 1]);
    const Vec3& a = p_[i - 1];
    const Vec3& b = p_[i];
    return {a.x() + f * (b.x() - a.x()), a.y() + f * (b.y() - a.y()),
            WrapAngle(a.z() + f * WrapAngle(b.z() - a.z()))};
  }
  const std::vector<int64_t>& times() const { return t_; }
  const std::vector<Vec3>& poses() const { return p_; }
  int64_t end() const { return t_.back(); }

 private:
  std::vector<int64_t> t_;
  std::vector<Vec3> p_;
};

struct Pending {
  int64_t t_ns;
  int priority;  // 0 motion, 1 scan, 2 truth
  LogRecord rec;
};

}  // namespace

StatusOr<EventLog> Simulate(const Scenario& sc, uint64_t seed) {
  auto map_or = SiteMap::Create(sc.map);
  if (!map_or.ok()) return map_or.status().WithPrefix("map");
  std::shared_ptr<const SiteMap> map = *map_or;

  std::vector<Pending> out;
  TruthTrack truth;
  std::vector<int64_t> truth_times;  // candidate scoring times (motion sample times, k >= 1)
  auto motion = [&](int64_t t, EventPayload p) {
    LogRecord r;
    r.kind = LogRecord::Kind::kEvent;
    r.event.payload = std::move(p);
    out.push_back({t, 0, std::move(r)});
  };

  if (sc.use_labyrinth) {
    auto data = LoadLabyrinth(sc.labyrinth);
    if (!data.ok()) return data.status();
    for (size_t i = 0; i < data->gt_t_ns.size(); ++i) truth.Add(data->gt_t_ns[i], data->gt_pose[i]);
    for (size_t i = 0; i < data->increments.size(); ++i) motion(data->odo_t_ns[i + 1], data->increments[i]);
    for (size_t i = 1; i < data->gt_t_ns.size(); ++i) truth_times.push_back(data->gt_t_ns[i]);
  } else {
    auto traj_or = Trajectory::Create(sc.trajectory);
    if (!traj_or.ok()) return traj_or.status();
    const Trajectory& traj = *traj_or;
    const int64_t period = sc.odometry.enabled ? sc.odometry.period_ns : sc.imu.period_ns;
    const int64_t n = static_cast<int64_t>(std::ceil(traj.duration() * 1e9 / static_cast<double>(period)));
    if (n > 50'000'000) return Status::ResourceExhausted("scenario: more than 5e7 motion samples");
    auto at = [&](int64_t k) { return traj.At(SecondsFromNanos(k * period)); };
    if (sc.odometry.enabled) {
      OdometrySimulator odo(sc.odometry.noise, SimRng::ForStream(seed, "odometry"));
      Vec3 plan_prev = at(0).pose, x = plan_prev;
      truth.Add(0, x);
      for (int64_t k = 1; k <= n; ++k) {
        const Vec3 plan = at(k).pose;
        const OdometryIncrement u = OdometrySimulator::TrueIncrement(plan_prev, plan);
        if (sc.trajectory.truth == TruthMode::kPlanned) {
          x = plan;
          motion(k * period, odo.Measure(u));
        } else {
          x = odo.Drive(x, u);
          motion(k * period, u);
        }
        truth.Add(k * period, x);
        truth_times.push_back(k * period);
        plan_prev = plan;
      }
    } else {
      ImuSimulator imu(sc.imu.P_diag, SimRng::ForStream(seed, "imu"));
      const double Ts = SecondsFromNanos(period);
      const TruthState s0 = at(0);
      ImuModel::State x;
      x << s0.pose.x(), s0.pose.y(), s0.velocity.x(), s0.velocity.y(), s0.pose.z();
      truth.Add(0, Vec3(x(0), x(1), x(4)));
      for (int64_t k = 1; k <= n; ++k) {
        const TruthState s = at(k);
        ImuModel::State y;
        y << x(0) + Ts * x(2), x(1) + Ts * x(3), s.velocity.x(), s.velocity.y(), s.pose.z();
        motion(k * period, imu.Measure(ImuSimulator::TrueIncrement(x, y)));
        x = y;
        truth.Add(k * period, Vec3(x(0), x(1), x(4)));
        truth_times.push_back(k * period);
      }
    }
  }
  const int64_t t_end = truth.end();

  if (sc.rfid.enabled) {
    RfidSimulator rfid(map, sc.rfid, SimRng::ForStream(seed, "rfid"));
    for (int64_t t = sc.rfid.phase_ns + sc.rfid.period_ns; t <= t_end; t += sc.rfid.period_ns) {
      const int64_t seen_at = std::max<int64_t>(0, t - NanosFromSeconds(rfid.DrawDelay()));
      LogRecord r;
      r.event.payload = RfidScanEvent{rfid.Read(truth.At(seen_at))};
      out.push_back({t, 1, std::move(r)});
    }
  }
  if (sc.wifi.enabled) {
    WifiSimulator wifi = WifiSimulator::ForRun(map, sc.wifi, seed);
    for (int64_t t = sc.wifi.phase_ns + sc.wifi.period_ns; t <= t_end; t += sc.wifi.period_ns) {
      const Pose2 p = truth.At(t);
      WifiScanEvent scan = wifi.Scan(Vec2(p.x, p.y), SecondsFromNanos(t));
      if (scan.readings.empty()) continue;
      LogRecord r;
      r.event.payload = std::move(scan);
      out.push_back({t, 1, std::move(r)});
    }
  }
  if (sc.pose_fix.enabled) {
    const PoseFixSimSpec& spec = sc.pose_fix;
    SimRng rng = SimRng::ForStream(seed, "pose_fix");
    for (int64_t t = spec.phase_ns + spec.period_ns; t <= t_end; t += spec.period_ns) {
      const Pose2 p = truth.At(t);
      if (!spec.stations.empty() &&
          std::none_of(spec.stations.begin(), spec.stations.end(), [&](const PoseFixSimSpec::Station& s) {
            return std::hypot(p.x - s.pos.x(), p.y - s.pos.y()) <= s.radius_m;
          }))
        continue;
      PoseFix f;
      f.x = p.x + spec.sigma_xy * rng.Gaussian();
      f.y = p.y + spec.sigma_xy * rng.Gaussian();
      f.cov[0] = f.cov[4] = spec.sigma_xy * spec.sigma_xy;
      if (spec.sigma_theta) {
        f.has_theta = true;
        f.theta = WrapAngle(p.theta + *spec.sigma_theta * rng.Gaussian());
        f.cov[8] = *spec.sigma_theta * *spec.sigma_theta;
      }
      LogRecord r;
      r.event.payload = f;
      out.push_back({t, 1, std::move(r)});
    }
  }
  int64_t next_truth = 0;
  for (int64_t t : truth_times) {
    if (sc.scoring.truth_period_ns > 0) {
      if (t < next_truth) continue;
      next_truth = t + sc.scoring.truth_period_ns;
    }
    LogRecord r;
    r.kind = LogRecord::Kind::kTruth;
    r.truth = truth.At(t);
    out.push_back({t, 2, std::move(r)});
  }

  std::stable_sort(out.begin(), out.end(), [](const Pending& a, const Pending& b) {
    return std::tie(a.t_ns, a.priority) < std::tie(b.t_ns, b.priority);
  });
  EventLog log;
  log.header.scenario = sc.name;
  log.header.seed = seed;
  log.header.devices = {sc.device_id};
  log.records.reserve(out.size());
  uint64_t seq = 0;
  for (Pending& p : out) {
    LogRecord& r = p.rec;
    r.device = sc.device_id;
    r.t = SecondsFromNanos(p.t_ns);
    if (r.kind == LogRecord::Kind::kEvent) {
      r.seq = ++seq;
      r.event.t = r.t;
    }
    log.records.push_back(std::move(r));
  }
  return log;
}

StatusOr<std::array<double, 4>> SurveyArea(const Scenario& sc) {
  if (sc.survey.area) return *sc.survey.area;
  if (sc.map.access_points.empty()) return Status::InvalidArgument("survey: the map has no access points");
  std::array<double, 4> a{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
                          -std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
  for (const AccessPoint& ap : sc.map.access_points) {
    a[0] = std::min(a[0], ap.pos.x());
    a[1] = std::min(a[1], ap.pos.y());
    a[2] = std::max(a[2], ap.pos.x());
    a[3] = std::max(a[3], ap.pos.y());
  }
  if (!(a[2] > a[0]) || !(a[3] > a[1]))
    return Status::InvalidArgument("survey: the access points span no area; give survey.area");
  return a;
}

StatusOr<std::vector<SurveyReading>> SimulateSurvey(const Scenario& sc, uint64_t seed) {
  auto map_or = SiteMap::Create(sc.map);
  if (!map_or.ok()) return map_or.status().WithPrefix("map");
  LOCD_ASSIGN_OR_RETURN(const auto a, SurveyArea(sc));
  const double pitch = sc.survey.pitch_m;
  const int64_t nx = 1 + static_cast<int64_t>(std::floor((a[2] - a[0]) / pitch + 1e-9));
  const int64_t ny = 1 + static_cast<int64_t>(std::floor((a[3] - a[1]) / pitch + 1e-9));
  if (nx * ny * sc.survey.scans_per_point > 1'000'000)
    return Status::ResourceExhausted("survey: more than 1e6 scans (pitch too small for the area)");
  WifiSimulator wifi = WifiSimulator::ForSurvey(*map_or, sc.wifi, seed);
  const double period = SecondsFromNanos(sc.wifi.period_ns);
  std::vector<SurveyReading> out;
  int64_t k = 0;
  for (int64_t iy = 0; iy < ny; ++iy)
    for (int64_t ix = 0; ix < nx; ++ix) {
      const Vec2 p(a[0] + ix * pitch, a[1] + iy * pitch);
      for (int r = 0; r < sc.survey.scans_per_point; ++r, ++k)
        for (const WifiReadingEvent& w : wifi.Scan(p, k * period).readings) {
          // A reading under its AP (closer than eq. 4's floor distance) is no survey sample.
          const auto ap = (*map_or)->FindAp(w.ap_id);
          if (ap && (p - (*map_or)->access_point(*ap).pos).norm() < RssiModel::kMinDistance) continue;
          out.push_back({p, w.ap_id, w.rssi_dbm});
        }
    }
  return out;
}

}  // namespace locd::sim
