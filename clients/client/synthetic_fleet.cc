#include "clients/client/synthetic_fleet.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "clients/client/convert.h"

namespace locd::client {

namespace v1 = locd::v1;

namespace {

constexpr double kAisleMargin = 5.0;  // m of open floor between the walls and the aisle block

std::string ApId(int i) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "02:00:00:00:00:%02x", i + 1);
  return buf;
}

Zone Rect(std::string id, double x0, double y0, double x1, double y1) {
  Zone z;
  z.id = std::move(id);
  z.polygon = {{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}};
  return z;
}

}  // namespace

SyntheticSite::SyntheticSite(const SyntheticSiteOptions& o) : o_(o) {
  TagGrid g;
  g.id_prefix = "T";
  g.origin = {0, 0};
  g.pitch = o.tag_pitch;
  g.cols = static_cast<int>(std::floor(o.width / o.tag_pitch + 1e-9)) + 1;
  g.rows = static_cast<int>(std::floor(o.height / o.tag_pitch + 1e-9)) + 1;
  spec_.tag_grids.push_back(g);

  int n = 0;
  for (double y = 5; y <= o.height - 4.999; y += o.ap_spacing)
    for (double x = 0; x <= o.width + 1e-9; x += o.ap_spacing) {
      AccessPoint a;
      a.id = ApId(n++);
      a.pos = {x, y};
      a.a_dbm = -40;
      a.n = 2.2;
      a.r_db2 = 4.0;
      spec_.access_points.push_back(a);
    }

  // Aisles parallel to y in the middle block: x in [margin, width - margin], y in
  // [margin, height - margin]; each aisle 1.5 m wide, centred on a grid line.
  const double x0 = kAisleMargin, x1 = o.width - kAisleMargin;
  const double y0 = kAisleMargin, y1 = o.height - kAisleMargin;
  for (int i = 0; i < o.aisles; ++i) {
    const double cx = std::round((x0 + (i + 0.5) * (x1 - x0) / o.aisles) / o.tag_pitch) * o.tag_pitch;
    StorageArea a;
    a.id = "aisle-" + std::to_string(i + 1);
    a.xmin = cx - 0.75;
    a.xmax = cx + 0.75;
    a.ymin = y0;
    a.ymax = y1;
    a.constrained = ConstrainedVelocity::kVx;
    a.sigma = 0.1;
    spec_.storage_areas.push_back(a);
  }
  spec_.zones.push_back(Rect("dock", 0, 0, o.width, y0 - 1));
  spec_.zones.push_back(Rect("aisles", x0, y0, x1, y1));
  spec_.zones.push_back(Rect("packing", 0, y1 + 1, o.width / 2, o.height));
  spec_.zones.push_back(Rect("charging", o.width / 2, y1 + 1, o.width, o.height));
}

SyntheticDevice::SyntheticDevice(const SiteMapSpec& map, SyntheticKind kind, int index,
                                 uint64_t seed, int64_t t0_ns, const SyntheticRates& rates)
    : map_(&map), kind_(kind), rates_(rates), t0_ns_(t0_ns), start_ns_(t0_ns),
      rng_(seed * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(index) * 7919 + (kind == SyntheticKind::kHandheld ? 1 : 0)) {
  TagGrid g;
  if (!map.tag_grids.empty()) {
    g = map.tag_grids.front();
  } else {
    g.rows = 61;
    g.cols = 81;
  }
  prefix_ = g.id_prefix.empty() ? "T" : g.id_prefix;
  grid_origin_x_ = g.origin.x();
  grid_origin_y_ = g.origin.y();
  pitch_ = g.pitch;
  rows_ = g.rows;
  cols_ = g.cols;
  const double width = (cols_ - 1) * pitch_, height = (rows_ - 1) * pitch_;
  auto snap = [&](double v) { return std::round(v / pitch_) * pitch_; };
  std::uniform_real_distribution<double> u01(0.0, 1.0);

  std::vector<Vec2> corners;
  if (kind == SyntheticKind::kVehicle) {
    speed_ = 1.0;
    yaw_rate_ = 1.5;
    const double w = snap(std::min(4 + 8 * u01(rng_), width - 2)),
                 h = snap(std::min(3 + 6 * u01(rng_), height - 2));
    const double x0 = grid_origin_x_ + snap(1 + (width - 2 - w) * u01(rng_));
    const double y0 = grid_origin_y_ + snap(1 + (height - 2 - h) * u01(rng_));
    corners = {{x0, y0}, {x0 + w, y0}, {x0 + w, y0 + h}, {x0, y0 + h}};
  } else {
    // Walk up one aisle and down a neighbouring one; cross on the open floor outside.
    speed_ = 1.2;
    yaw_rate_ = 2.0;
    // Aisles constraining v_x run along y: walk them lengthwise only.
    std::vector<const StorageArea*> aisles;
    for (const StorageArea& a : map.storage_areas)
      if (a.constrained == ConstrainedVelocity::kVx) aisles.push_back(&a);
    double xa = grid_origin_x_ + snap(width * 0.3), xb = grid_origin_x_ + snap(width * 0.6);
    double ylo = grid_origin_y_ + snap(height * 0.1), yhi = grid_origin_y_ + snap(height * 0.9);
    if (!aisles.empty()) {
      const size_t i = static_cast<size_t>(index) % aisles.size();
      const size_t j = aisles.size() == 1 ? i : (i + 1 < aisles.size() ? i + 1 : i - 1);
      xa = snap(0.5 * (aisles[i]->xmin + aisles[i]->xmax));
      xb = aisles.size() == 1 ? snap(aisles[i]->xmax + 3) : snap(0.5 * (aisles[j]->xmin + aisles[j]->xmax));
      ylo = snap(std::max(grid_origin_y_ + 0.5, std::min(aisles[i]->ymin, aisles[j]->ymin) - 2));
      yhi = snap(std::min(grid_origin_y_ + height - 0.5, std::max(aisles[i]->ymax, aisles[j]->ymax) + 2));
    }
    corners = {{xa, ylo}, {xb, ylo}, {xb, yhi}, {xa, yhi}};
  }
  if (u01(rng_) < 0.5) std::reverse(corners.begin() + 1, corners.end());

  double t = 0;
  double prev_heading = std::atan2(corners[0].y() - corners[3].y(), corners[0].x() - corners[3].x());
  for (size_t k = 0; k < corners.size(); ++k) {
    Leg l;
    l.a = corners[k];
    l.b = corners[(k + 1) % corners.size()];
    const Vec2 d = l.b - l.a;
    l.heading = std::atan2(d.y(), d.x());
    l.turn_from = prev_heading;
    l.turn_T = std::fabs(WrapAngle(l.heading - prev_heading)) / yaw_rate_;
    l.T = d.norm() / speed_;
    l.t0 = t;
    t += l.turn_T + l.T;
    prev_heading = l.heading;
    legs_.push_back(l);
  }
  period_ = t;
  // Devices of one fleet start at different points of their loops.
  const double offset = period_ * u01(rng_);
  t0_ns_ -= static_cast<int64_t>(offset * 1e9);
  const int64_t start = t0_ns;
  next_odo_ns_ = start + rates_.odometry_period_ns;
  next_rfid_ns_ = start + rates_.rfid_period_ns;
  next_imu_ns_ = start + rates_.imu_period_ns;
  wifi_phase_ns_ = static_cast<int64_t>(u01(rng_) * static_cast<double>(rates_.wifi_period_ns));
  next_wifi_ns_ = start + wifi_phase_ns_ + rates_.wifi_period_ns / 2;
  last_odo_pose_ = TruthAt(start).vec();
  last_imu_pose_ = last_odo_pose_;
  last_imu_vel_ = Vec2::Zero();
  last_imu_t_ = 0;
}

Vec3 SyntheticDevice::PoseAtLoopTime(double tau) const {
  for (const Leg& l : legs_) {
    if (tau < l.t0 + l.turn_T + l.T || &l == &legs_.back()) {
      const double s = tau - l.t0;
      if (s < l.turn_T) {
        const double dth = WrapAngle(l.heading - l.turn_from);
        return {l.a.x(), l.a.y(), WrapAngle(l.turn_from + dth * s / l.turn_T)};
      }
      const double f = l.T > 0 ? std::clamp((s - l.turn_T) / l.T, 0.0, 1.0) : 1.0;
      const Vec2 p = l.a + f * (l.b - l.a);
      return {p.x(), p.y(), WrapAngle(l.heading)};
    }
  }
  return Vec3::Zero();
}

Pose2 SyntheticDevice::TruthAt(int64_t t_ns) const {
  double tau = static_cast<double>(t_ns - t0_ns_) * 1e-9;
  tau = std::fmod(tau, period_);
  if (tau < 0) tau += period_;
  return Pose2::FromVec(PoseAtLoopTime(tau));
}

double SyntheticDevice::EventRate() const {
  if (kind_ == SyntheticKind::kVehicle)
    return 1e9 / static_cast<double>(rates_.odometry_period_ns) + 1e9 / static_cast<double>(rates_.rfid_period_ns);
  return 1e9 / static_cast<double>(rates_.imu_period_ns) + 1e9 / static_cast<double>(rates_.wifi_period_ns);
}

void SyntheticDevice::Generate(int64_t until_ns, const std::string& device, uint64_t* seq,
                               google::protobuf::RepeatedPtrField<v1::Event>* out) {
  const double ns = rates_.noise_scale;
  if (kind_ == SyntheticKind::kVehicle) {
    // Default alpha of core/filters/device_config.h, diagonal part.
    constexpr double kAlphaXY = 0.02, kAlphaTh = 0.02;
    for (;;) {
      const bool odo = next_odo_ns_ <= next_rfid_ns_;
      const int64_t t = odo ? next_odo_ns_ : next_rfid_ns_;
      if (t > until_ns) break;
      v1::Event* e = out->Add();
      e->set_device(device);
      e->set_seq((*seq)++);
      convert::SetTimestampNanos(t, e->mutable_time());
      const Vec3 p = TruthAt(t).vec();
      if (odo) {
        const Vec3& a = last_odo_pose_;
        const double dth = WrapAngle(p.z() - a.z());
        const double al = a.z() + 0.5 * dth;
        const double c = std::cos(al), s = std::sin(al);
        const double wx = p.x() - a.x(), wy = p.y() - a.y();
        double dx = c * wx + s * wy, dy = -s * wx + c * wy;
        double dt = dth;
        if (ns > 0) {
          const double sx = kAlphaXY * std::fabs(dx), sy = kAlphaXY * std::fabs(dy),
                       st = kAlphaTh * std::fabs(dth);
          dx += ns * sx * Gauss();
          dy += ns * sy * Gauss();
          dt += ns * st * Gauss();
        }
        auto* o = e->mutable_odometry();
        o->set_dx(dx);
        o->set_dy(dy);
        o->set_dtheta(dt);
        last_odo_pose_ = p;
        next_odo_ns_ += rates_.odometry_period_ns;
      } else {
        auto* r = e->mutable_rfid();
        // Binary circular detector (r = 0.1 m) around the antenna at the vehicle origin.
        const int c = static_cast<int>(std::lround((p.x() - grid_origin_x_) / pitch_));
        const int rr = static_cast<int>(std::lround((p.y() - grid_origin_y_) / pitch_));
        if (c >= 0 && c < cols_ && rr >= 0 && rr < rows_) {
          const double tx = grid_origin_x_ + c * pitch_, ty = grid_origin_y_ + rr * pitch_;
          if (std::hypot(tx - p.x(), ty - p.y()) <= 0.1)
            r->add_tag_ids(TagGrid::IdFor(prefix_, rr, c));
        }
        next_rfid_ns_ += rates_.rfid_period_ns;
      }
    }
    return;
  }
  // Handheld.
  for (;;) {
    const bool imu = next_imu_ns_ <= next_wifi_ns_;
    const int64_t t = imu ? next_imu_ns_ : next_wifi_ns_;
    if (t > until_ns) break;
    v1::Event* e = out->Add();
    e->set_device(device);
    e->set_seq((*seq)++);
    convert::SetTimestampNanos(t, e->mutable_time());
    const Vec3 p = TruthAt(t).vec();
    if (imu) {
      // Velocity of the truth over the last IMU period (zero-order hold).
      const double dt = static_cast<double>(rates_.imu_period_ns) * 1e-9;
      const Vec2 vel = (p.head<2>() - last_imu_pose_.head<2>()) / dt;
      const double c = std::cos(last_imu_pose_.z()), s = std::sin(last_imu_pose_.z());
      const Vec2 dv = vel - last_imu_vel_;
      auto* m = e->mutable_imu();
      m->set_dvx(c * dv.x() + s * dv.y() + ns * 3e-4 * Gauss());
      m->set_dvy(-s * dv.x() + c * dv.y() + ns * 3e-4 * Gauss());
      m->set_dtheta(WrapAngle(p.z() - last_imu_pose_.z()) + ns * 5e-5 * Gauss());
      last_imu_pose_ = p;
      last_imu_vel_ = vel;
      next_imu_ns_ += rates_.imu_period_ns;
    } else {
      auto* w = e->mutable_wifi();
      for (const AccessPoint& ap : map_->access_points) {
        const double d = std::max(1.0, std::hypot(ap.pos.x() - p.x(), ap.pos.y() - p.y()));
        double rssi = ap.a_dbm - 10 * ap.n * std::log10(d) + ns * std::sqrt(ap.r_db2) * Gauss();
        if (rssi < -90) continue;
        rssi = std::clamp(rssi, -150.0, 30.0);
        auto* rd = w->add_readings();
        rd->set_ap_id(ap.id);
        rd->set_rssi_dbm(rssi);
      }
      next_wifi_ns_ += rates_.wifi_period_ns;
    }
  }
}

}  // namespace locd::client
