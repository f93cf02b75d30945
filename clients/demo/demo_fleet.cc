#include "clients/demo/demo_fleet.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include <spdlog/spdlog.h>

#include "clients/client/convert.h"
#include "clients/client/synthetic_fleet.h"
#include "locd/v1/admin.grpc.pb.h"

#include "core/sim/scenario.h"
#include "core/sim/simulation.h"

namespace locd::demo {

namespace v1 = locd::v1;

namespace {

// The synthetic generator of locctl simulate, as a fallback feed.
class SyntheticFeed final : public DeviceFeed {
 public:
  SyntheticFeed(const FleetTarget& t, size_t i, int64_t t0_ns)
      : id_(t.devices[i].id),
        dev_(t.map, t.devices[i].vehicle ? client::SyntheticKind::kVehicle : client::SyntheticKind::kHandheld,
             static_cast<int>(i), t.seed, t0_ns) {}
  void Generate(int64_t until_ns, v1::EventBatch* out) override {
    dev_.Generate(until_ns, id_, &seq_, out->mutable_events());
  }

 private:
  std::string id_;
  client::SyntheticDevice dev_;
  uint64_t seq_ = 1;
};

// One simulated lap, replayed forever: lap k has times + k * lap_ns and seqs + k * lap_events.
class LoopedLapFeed final : public DeviceFeed {
 public:
  LoopedLapFeed(std::string id, std::vector<sim::LogRecord> lap, int64_t lap_ns, int64_t t0_ns)
      : id_(std::move(id)), lap_(std::move(lap)), lap_ns_(lap_ns), t0_ns_(t0_ns) {}

  void Generate(int64_t until_ns, v1::EventBatch* out) override {
    for (;;) {
      const sim::LogRecord& r = lap_[idx_];
      const int64_t t = t0_ns_ + lap_k_ * lap_ns_ + NanosFromSeconds(r.t);
      if (t > until_ns) return;
      v1::Event* e = out->add_events();
      convert::EventToProto(r.event, id_, static_cast<uint64_t>(lap_k_) * lap_.size() + r.seq, e);
      convert::SetTimestampNanos(t, e->mutable_time());
      if (++idx_ == lap_.size()) {
        idx_ = 0;
        ++lap_k_;
      }
    }
  }

 private:
  std::string id_;
  std::vector<sim::LogRecord> lap_;  // events only, seq 1..n, t in (0, lap]
  int64_t lap_ns_;
  int64_t t0_ns_;
  size_t idx_ = 0;
  int64_t lap_k_ = 0;
};

// Closed routes on the demo floor (server/demo.cc: 40 m x 30 m, aisles x in [10,13], [18,21],
// [26,29], y in [5,25]; zones dock x < 6, charging x > 34 & y < 4). Corners on the 0.5 m tag
// grid, so the vehicles drive over tag rows. Others get a route from their index.
std::vector<Vec2> VehicleRoute(size_t k) {
  static const std::vector<std::vector<Vec2>> kRoutes = {
      {{2, 2}, {16, 2}, {16, 28}, {2, 28}},
      {{24, 2}, {38, 2}, {38, 28}, {24, 28}},
      {{14.5, 4}, {36, 4}, {36, 27}, {14.5, 27}},
      {{1, 8}, {8, 8}, {8, 22}, {1, 22}},
  };
  if (k < kRoutes.size()) return kRoutes[k];
  const double x0 = 1 + static_cast<double>((k * 7) % 24), y0 = 1 + static_cast<double>((k * 5) % 18);
  return {{x0, y0}, {x0 + 10, y0}, {x0 + 10, y0 + 8}, {x0, y0 + 8}};
}

std::vector<Vec2> HandheldRoute(size_t k, const SiteMapSpec& map) {
  // Up one aisle, down the next; cross outside the aisles.
  std::vector<double> xs;
  double ylo = 3, yhi = 27;
  for (const StorageArea& a : map.storage_areas) {
    if (a.constrained != ConstrainedVelocity::kVx) continue;
    xs.push_back(std::round((a.xmin + a.xmax) / 2 * 2) / 2);
    ylo = std::min(ylo, a.ymin - 2);
    yhi = std::max(yhi, a.ymax + 2);
  }
  if (xs.size() < 2) xs = {11.5, 19.5, 27.5};
  const double xa = xs[k % xs.size()], xb = xs[(k + 1) % xs.size()];
  return {{xa, ylo}, {xa, yhi}, {xb, yhi}, {xb, ylo}};
}

StatusOr<std::unique_ptr<DeviceFeed>> MakeLapFeed(const FleetTarget& t, size_t i, int64_t t0_ns) {
  const FleetTarget::Device& d = t.devices[i];
  size_t kind_index = 0;
  for (size_t j = 0; j < i; ++j) kind_index += t.devices[j].vehicle == d.vehicle;
  sim::Scenario sc;
  sc.name = "demo-" + d.id;
  sc.device_id = d.id;
  sc.map = t.map;
  sc.device = d.config;
  std::vector<Vec2> route = d.vehicle ? VehicleRoute(kind_index) : HandheldRoute(kind_index, t.map);
  sim::TrajectorySpec& tr = sc.trajectory;
  tr.start = route[0];
  tr.waypoints.assign(route.begin() + 1, route.end());
  tr.waypoints.push_back(route[0]);  // closed: the lap ends where it started
  tr.laps = 1;
  if (d.vehicle) {
    tr.speed = 1.0;
    tr.accel = 0.5;
    tr.heading_mode = sim::HeadingMode::kConstant;  // omnidirectional vehicle (paper 1)
    tr.heading = 0;
    tr.corner_dwell = 1.0;
    sc.odometry.enabled = true;
    sc.odometry.period_ns = 3'000'000;
    sc.odometry.noise = d.config.odometry;
    sc.rfid.enabled = true;
    sc.rfid.period_ns = 20'000'000;
    sc.rfid.reader = d.config.reader;
  } else {
    tr.speed = 1.0;
    tr.accel = 0.5;
    tr.heading_mode = sim::HeadingMode::kTangent;
    // Start facing the way the last leg arrives, so the heading is continuous between laps.
    const Vec2 last = route.back() - route[0];
    tr.initial_heading = std::atan2(-last.y(), -last.x());
    tr.corner_dwell = 0.5;
    sc.imu.enabled = true;
    sc.imu.period_ns = 100'000'000;
    sc.imu.P_diag = d.config.imu.P_diag;
    sc.wifi.enabled = true;
    sc.wifi.period_ns = 1'000'000'000;
    sc.wifi.phase_ns = static_cast<int64_t>(kind_index % 10) * 100'000'000;
  }
  auto log = sim::Simulate(sc, t.seed + i);
  if (!log.ok()) return log.status().WithPrefix("demo device " + d.id);
  std::vector<sim::LogRecord> lap;
  double t_end = 0;
  for (sim::LogRecord& r : log->records) {
    t_end = std::max(t_end, r.t);
    if (r.kind == sim::LogRecord::Kind::kEvent) lap.push_back(std::move(r));
  }
  if (lap.empty()) return Status::Internal("demo device " + d.id + ": the simulated lap has no events");
  // The lap length: the last motion sample's time (a multiple of the motion period).
  const int64_t motion_period = d.vehicle ? sc.odometry.period_ns : sc.imu.period_ns;
  int64_t lap_ns = NanosFromSeconds(t_end);
  lap_ns = (lap_ns + motion_period - 1) / motion_period * motion_period;
  return std::unique_ptr<DeviceFeed>(new LoopedLapFeed(d.id, std::move(lap), lap_ns, t0_ns));
}

}  // namespace

StatusOr<std::unique_ptr<DeviceFeed>> MakeSimulatedFeed(const FleetTarget& target, size_t i, int64_t t0_ns) {
  auto f = MakeLapFeed(target, i, t0_ns);
  if (f.ok()) return f;
  spdlog::warn("demo fleet: {}; using the synthetic generator for this device", f.status().ToString());
  return std::unique_ptr<DeviceFeed>(new SyntheticFeed(target, i, t0_ns));
}

StatusOr<std::unique_ptr<DemoFleetRunner>> DemoFleetRunner::Start(FleetTarget target) {
  std::unique_ptr<DemoFleetRunner> r(new DemoFleetRunner());
  r->target_ = std::move(target);
  r->t0_ns_ = client::NowNanos();
  r->steady0_ = std::chrono::steady_clock::now();
  for (size_t i = 0; i < r->target_.devices.size(); ++i) {
    LOCD_ASSIGN_OR_RETURN(auto feed, MakeSimulatedFeed(r->target_, i, r->t0_ns_));
    r->feeds_.push_back(std::move(feed));
  }
  client::ConnectionOptions co;
  co.server = r->target_.address;
  co.key = r->target_.key;
  LOCD_ASSIGN_OR_RETURN(r->conn_, client::Connection::Create(co));
  // The fleet simulates IMU + Wi-Fi for handhelds: make sure their filter uses them (a device
  // provisioned with a vehicle filter would reject every event).
  for (FleetTarget::Device& d : r->target_.devices) {
    if (d.vehicle || d.config.filter.kind.rfind("ekf_wifi", 0) == 0) continue;
    v1::UpdateDeviceRequest req;
    req.mutable_device()->set_name(client::DeviceName(r->target_.site_name, d.id));
    req.mutable_device()->mutable_filter()->set_kind("ekf_wifi");
    req.mutable_update_mask()->add_paths("filter");
    v1::Device out;
    auto ctx = r->conn_->NewContext(r->target_.site_name, 10);
    grpc::Status s = r->conn_->admin().UpdateDevice(ctx.get(), req, &out);
    if (s.ok()) {
      spdlog::warn("demo fleet: handheld {} was provisioned with filter '{}'; switched it to '{}'", d.id,
                   d.config.filter.kind, out.effective_filter());
      d.config.filter.kind = out.effective_filter();
    } else {
      spdlog::warn("demo fleet: cannot switch handheld {} to ekf_wifi: {}", d.id, client::GrpcStatusString(s));
    }
  }
  r->thread_ = std::thread([p = r.get()] { p->Run(); });
  return r;
}

DemoFleetRunner::~DemoFleetRunner() { Stop(); }

void DemoFleetRunner::Stop() {
  {
    std::lock_guard<std::mutex> l(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void DemoFleetRunner::Run() {
  const auto interval = std::chrono::microseconds(static_cast<int64_t>(target_.batch_interval_s * 1e6));
  const auto steady0 = steady0_;  // device time = t0_ns_ + (steady now - steady0)
  auto next = std::chrono::steady_clock::now();
  while (true) {
    client::IngestOptions io;
    io.site = target_.site_name;
    io.max_inflight_batches = 256;
    io.max_reconnects = 5;
    client::IngestSession session(conn_.get(), io);
    Status st;
    for (;;) {
      {
        std::unique_lock<std::mutex> l(mu_);
        if (cv_.wait_until(l, next, [&] { return stop_; })) {
          l.unlock();
          (void)session.Close(2);
          return;
        }
      }
      const auto now = std::chrono::steady_clock::now();
      const int64_t until = t0_ns_ + std::chrono::duration_cast<std::chrono::nanoseconds>(now - steady0).count();
      for (auto& f : feeds_) {
        v1::EventBatch b;
        f->Generate(until, &b);
        if (b.events_size() == 0) continue;
        sent_ += b.events_size();
        st = session.Send(std::move(b));
        if (!st.ok()) break;
      }
      if (!st.ok()) break;
      if (!session.first_error().ok()) {
        spdlog::warn("demo fleet: the server refused a batch: {}", session.first_error().ToString());
      }
      next += interval;
      if (next < now) next = now;
    }
    // The stream could not be restored: wait a little and start a new session (events of the
    // lost batches are resent by nobody; the filters simply see a gap).
    spdlog::warn("demo fleet: ingest stream lost ({}); retrying in 1 s", st.ToString());
    std::unique_lock<std::mutex> l(mu_);
    if (cv_.wait_for(l, std::chrono::seconds(1), [&] { return stop_; })) return;
    next = std::chrono::steady_clock::now();
  }
}

}  // namespace locd::demo
