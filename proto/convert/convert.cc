#include "proto/convert/convert.h"

#include <string>
#include <utility>

namespace locd::convert {

namespace v1 = locd::v1;

// --- timestamps ---

void SetTimestampNanos(int64_t ns, google::protobuf::Timestamp* ts) {
  int64_t sec = ns / 1'000'000'000;
  int64_t nanos = ns % 1'000'000'000;
  if (nanos < 0) {
    nanos += 1'000'000'000;
    sec -= 1;
  }
  ts->set_seconds(sec);
  ts->set_nanos(static_cast<int32_t>(nanos));
}

StatusOr<int64_t> NanosFromTimestamp(const google::protobuf::Timestamp& ts, std::string_view field) {
  if (ts.nanos() < 0 || ts.nanos() >= 1'000'000'000)
    return Status::InvalidArgument(std::string(field) + ": nanos " + std::to_string(ts.nanos()) +
                                   " outside [0, 1e9)");
  if (ts.seconds() < 0) return Status::InvalidArgument(std::string(field) + ": before 1970-01-01");
  if (ts.seconds() > 9'000'000'000LL) return Status::InvalidArgument(std::string(field) + ": too far in the future");
  return TimestampNanos(ts);
}

int64_t TimestampNanos(const google::protobuf::Timestamp& ts) {
  return ts.seconds() * 1'000'000'000LL + ts.nanos();
}

google::protobuf::Timestamp TimestampFromSeconds(double t) {
  google::protobuf::Timestamp ts;
  SetTimestampNanos(NanosFromSeconds(t), &ts);
  return ts;
}

double SecondsFromTimestamp(const google::protobuf::Timestamp& ts) { return SecondsFromNanos(TimestampNanos(ts)); }

// --- events ---

void EventToProto(const Event& e, std::string_view device, uint64_t seq, v1::Event* out) {
  EventToProto(e, NanosFromSeconds(e.t), device, seq, out);
}

void EventToProto(const Event& e, int64_t t_ns, std::string_view device, uint64_t seq, v1::Event* out) {
  out->set_device(std::string(device));
  out->set_seq(seq);
  SetTimestampNanos(t_ns, out->mutable_time());
  if (const auto* o = std::get_if<OdometryIncrement>(&e.payload)) {
    auto* p = out->mutable_odometry();
    p->set_dx(o->dx);
    p->set_dy(o->dy);
    p->set_dtheta(o->dtheta);
    p->set_dphi_e(o->dphi_e);
  } else if (const auto* u = std::get_if<ImuIncrement>(&e.payload)) {
    auto* p = out->mutable_imu();
    p->set_dvx(u->dvx);
    p->set_dvy(u->dvy);
    p->set_dtheta(u->dtheta);
  } else if (const auto* r = std::get_if<RfidScanEvent>(&e.payload)) {
    auto* p = out->mutable_rfid();
    for (const auto& id : r->tag_ids) p->add_tag_ids(id);
  } else if (const auto* f = std::get_if<PoseFix>(&e.payload)) {
    auto* p = out->mutable_pose_fix();
    p->set_x(f->x);
    p->set_y(f->y);
    if (f->has_theta) p->set_theta(f->theta);
    const size_t n = f->dim();
    for (size_t i = 0; i < n; ++i)
      for (size_t j = 0; j < n; ++j) p->add_covariance(f->Cov(i, j));
  } else {
    const auto& w = std::get<WifiScanEvent>(e.payload);
    auto* p = out->mutable_wifi();
    for (const auto& rd : w.readings) {
      auto* q = p->add_readings();
      q->set_ap_id(rd.ap_id);
      q->set_rssi_dbm(rd.rssi_dbm);
    }
  }
}

StatusOr<Event> EventFromProto(const v1::Event& e, int64_t* t_ns) {
  if (!e.has_time()) return Status::InvalidArgument("time: required");
  LOCD_ASSIGN_OR_RETURN(const int64_t ns, NanosFromTimestamp(e.time(), "time"));
  Event out;
  out.t = SecondsFromNanos(ns);
  switch (e.payload_case()) {
    case v1::Event::kOdometry: {
      const auto& o = e.odometry();
      out.payload = OdometryIncrement{o.dx(), o.dy(), o.dtheta(), o.dphi_e()};
      break;
    }
    case v1::Event::kImu: {
      const auto& u = e.imu();
      out.payload = ImuIncrement{u.dvx(), u.dvy(), u.dtheta()};
      break;
    }
    case v1::Event::kRfid: {
      RfidScanEvent r;
      r.tag_ids.assign(e.rfid().tag_ids().begin(), e.rfid().tag_ids().end());
      out.payload = std::move(r);
      break;
    }
    case v1::Event::kWifi: {
      WifiScanEvent w;
      w.readings.reserve(static_cast<size_t>(e.wifi().readings_size()));
      for (const auto& rd : e.wifi().readings()) w.readings.push_back({rd.ap_id(), rd.rssi_dbm()});
      out.payload = std::move(w);
      break;
    }
    case v1::Event::kPoseFix: {
      const auto& f = e.pose_fix();
      const double theta = f.theta();
      LOCD_ASSIGN_OR_RETURN(PoseFix fix, MakePoseFix(f.x(), f.y(), f.has_theta() ? &theta : nullptr,
                                                     f.covariance().data(), static_cast<size_t>(f.covariance_size())));
      out.payload = fix;
      break;
    }
    default:
      return Status::InvalidArgument("payload: required (one of odometry, imu, rfid, wifi, pose_fix)");
  }
  LOCD_RETURN_IF_ERROR(ValidateEvent(out));
  if (t_ns != nullptr) *t_ns = ns;
  return out;
}

// --- site maps ---

StatusOr<SiteMapSpec> SiteMapFromProto(const v1::SiteMap& m) {
  SiteMapSpec s;
  s.tags.reserve(static_cast<size_t>(m.tags_size()));
  for (const auto& t : m.tags()) s.tags.push_back(Tag{t.id(), Vec2(t.x(), t.y()), t.sigma()});
  for (int i = 0; i < m.tag_grids_size(); ++i) {
    const auto& g = m.tag_grids(i);
    if (static_cast<int64_t>(g.rows()) * g.cols() > 10'000'000)
      return Status::ResourceExhausted("map.tag_grids[" + std::to_string(i) + "]: more than 10 million tags");
    TagGrid tg;
    tg.id_prefix = g.id_prefix().empty() ? "T" : g.id_prefix();
    tg.origin = Vec2(g.origin_x(), g.origin_y());
    tg.pitch = g.pitch();
    tg.rows = g.rows();
    tg.cols = g.cols();
    tg.sigma = g.sigma();
    s.tag_grids.push_back(std::move(tg));
  }
  s.removed_tags.assign(m.removed_tags().begin(), m.removed_tags().end());
  for (const auto& a : m.access_points()) {
    AccessPoint ap;
    ap.id = a.id();
    ap.pos = Vec2(a.x(), a.y());
    ap.a_dbm = a.a_dbm();
    ap.n = a.n();
    ap.r_db2 = a.r_db2();
    s.access_points.push_back(std::move(ap));
  }
  for (int i = 0; i < m.storage_areas_size(); ++i) {
    const auto& a = m.storage_areas(i);
    StorageArea sa;
    sa.id = a.id();
    sa.xmin = a.xmin();
    sa.xmax = a.xmax();
    sa.ymin = a.ymin();
    sa.ymax = a.ymax();
    if (a.constrained() == v1::CONSTRAINED_AXIS_VX)
      sa.constrained = ConstrainedVelocity::kVx;
    else if (a.constrained() == v1::CONSTRAINED_AXIS_VY)
      sa.constrained = ConstrainedVelocity::kVy;
    else
      return Status::InvalidArgument("map.storage_areas[" + std::to_string(i) + "] (id '" + a.id() +
                                     "').constrained: required (CONSTRAINED_AXIS_VX or _VY)");
    sa.sigma = a.sigma();
    s.storage_areas.push_back(std::move(sa));
  }
  for (const auto& z : m.zones()) {
    Zone zone;
    zone.id = z.id();
    for (const auto& p : z.polygon()) zone.polygon.emplace_back(p.x(), p.y());
    s.zones.push_back(std::move(zone));
  }
  if (m.has_radio_map()) {
    const auto& r = m.radio_map();
    int64_t readings = 0;
    for (const auto& node : r.nodes()) readings += node.readings_size();
    if (readings > static_cast<int64_t>(SiteMap::kMaxRadioMapReadings))
      return Status::ResourceExhausted("map.radio_map: more than " + std::to_string(SiteMap::kMaxRadioMapReadings) +
                                       " readings (" + std::to_string(readings) + ")");
    RadioMapSpec rs;
    rs.pitch = r.pitch();
    rs.nodes.reserve(static_cast<size_t>(r.nodes_size()));
    for (const auto& node : r.nodes()) {
      RadioMapNode n{Vec2(node.x(), node.y()), {}};
      n.readings.reserve(static_cast<size_t>(node.readings_size()));
      for (const auto& x : node.readings()) n.readings.push_back({x.ap_id(), x.mean_dbm(), x.variance_db2(), x.count()});
      rs.nodes.push_back(std::move(n));
    }
    s.radio_map = std::move(rs);
  }
  return s;
}

void SiteMapSpecToProto(const SiteMapSpec& spec, v1::SiteMap* out) {
  out->clear_tags();
  out->clear_tag_grids();
  out->clear_removed_tags();
  out->clear_access_points();
  out->clear_storage_areas();
  out->clear_zones();
  out->clear_radio_map();
  for (const Tag& t : spec.tags) {
    auto* p = out->add_tags();
    p->set_id(t.id);
    p->set_x(t.pos.x());
    p->set_y(t.pos.y());
    p->set_sigma(t.sigma);
  }
  for (const TagGrid& g : spec.tag_grids) {
    auto* p = out->add_tag_grids();
    p->set_id_prefix(g.id_prefix);
    p->set_origin_x(g.origin.x());
    p->set_origin_y(g.origin.y());
    p->set_pitch(g.pitch);
    p->set_rows(g.rows);
    p->set_cols(g.cols);
    p->set_sigma(g.sigma);
  }
  for (const auto& id : spec.removed_tags) out->add_removed_tags(id);
  for (const AccessPoint& a : spec.access_points) {
    auto* p = out->add_access_points();
    p->set_id(a.id);
    p->set_x(a.pos.x());
    p->set_y(a.pos.y());
    p->set_a_dbm(a.a_dbm);
    p->set_n(a.n);
    p->set_r_db2(a.r_db2);
  }
  for (const StorageArea& s : spec.storage_areas) {
    auto* p = out->add_storage_areas();
    p->set_id(s.id);
    p->set_xmin(s.xmin);
    p->set_xmax(s.xmax);
    p->set_ymin(s.ymin);
    p->set_ymax(s.ymax);
    p->set_constrained(s.constrained == ConstrainedVelocity::kVx ? v1::CONSTRAINED_AXIS_VX : v1::CONSTRAINED_AXIS_VY);
    p->set_sigma(s.sigma);
  }
  for (const Zone& z : spec.zones) {
    auto* p = out->add_zones();
    p->set_id(z.id);
    for (const Vec2& v : z.polygon) {
      auto* q = p->add_polygon();
      q->set_x(v.x());
      q->set_y(v.y());
    }
  }
  if (spec.radio_map) {
    auto* r = out->mutable_radio_map();
    r->set_pitch(spec.radio_map->pitch);
    for (const RadioMapNode& n : spec.radio_map->nodes) {
      auto* p = r->add_nodes();
      p->set_x(n.pos.x());
      p->set_y(n.pos.y());
      for (const RadioMapReading& x : n.readings) {
        auto* q = p->add_readings();
        q->set_ap_id(x.ap_id);
        q->set_mean_dbm(x.mean_dbm);
        q->set_variance_db2(x.var_db2);
        q->set_count(x.count);
      }
    }
  }
}

// --- devices ---

v1::DeviceKind DeviceKindToProto(DeviceKind k) {
  return k == DeviceKind::kVehicle ? v1::DEVICE_KIND_VEHICLE : v1::DEVICE_KIND_HANDHELD;
}

StatusOr<DeviceKind> DeviceKindFromProto(v1::DeviceKind k, std::string_view field) {
  switch (k) {
    case v1::DEVICE_KIND_VEHICLE: return DeviceKind::kVehicle;
    case v1::DEVICE_KIND_HANDHELD: return DeviceKind::kHandheld;
    default:
      return Status::InvalidArgument(std::string(field) + ": required (DEVICE_KIND_VEHICLE or DEVICE_KIND_HANDHELD)");
  }
}

StatusOr<DeviceSpec> DeviceSpecFromProto(const v1::Device& d) {
  DeviceSpec spec;
  spec.display_name = d.display_name();
  LOCD_ASSIGN_OR_RETURN(spec.kind, DeviceKindFromProto(d.kind(), "device.kind"));
  DeviceConfig& c = spec.config;
  const auto& r = d.rfid_reader();
  if (r.has_antenna_x()) c.reader.antenna.x = r.antenna_x();
  if (r.has_antenna_y()) c.reader.antenna.y = r.antenna_y();
  if (r.has_antenna_phi()) c.reader.antenna.theta = r.antenna_phi();
  switch (r.shape()) {
    case v1::DETECTION_SHAPE_UNSPECIFIED:
    case v1::DETECTION_SHAPE_CIRCLE: break;
    case v1::DETECTION_SHAPE_RECTANGLE: c.reader.shape = DetectionShape::kRectangle; break;
    default:
      return Status::InvalidArgument("device.rfid_reader.shape: unknown value " + std::to_string(r.shape()) +
                                     " (DETECTION_SHAPE_CIRCLE or DETECTION_SHAPE_RECTANGLE)");
  }
  if (r.has_radius()) c.reader.radius = r.radius();
  if (r.has_width()) c.reader.width = r.width();
  if (r.has_height()) c.reader.height = r.height();
  if (r.measurement_covariance_size() != 0) {
    if (r.measurement_covariance_size() != 4)
      return Status::InvalidArgument("device.rfid_reader.measurement_covariance: expected 4 values (2x2 row-major), got " +
                                     std::to_string(r.measurement_covariance_size()));
    c.reader.R << r.measurement_covariance(0), r.measurement_covariance(1), r.measurement_covariance(2),
        r.measurement_covariance(3);
  }
  const auto& o = d.odometry_noise();
  if (o.alpha_size() != 0) {
    if (o.alpha_size() != 12)
      return Status::InvalidArgument("device.odometry_noise.alpha: expected 12 values (3x4 row-major), got " +
                                     std::to_string(o.alpha_size()));
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 4; ++j) c.odometry.alpha(i, j) = o.alpha(i * 4 + j);
  }
  const auto& imu = d.imu_noise();
  if (imu.p_diag_size() != 0) {
    if (imu.p_diag_size() != 3) return Status::InvalidArgument("device.imu_noise.p_diag: expected 3 values");
    for (int i = 0; i < 3; ++i) c.imu.P_diag(i) = imu.p_diag(i);
  }
  if (imu.q_diag_size() != 0) {
    if (imu.q_diag_size() != 5) return Status::InvalidArgument("device.imu_noise.q_diag: expected 5 values");
    for (int i = 0; i < 5; ++i) c.imu.Q_diag(i) = imu.q_diag(i);
  }
  if (imu.sigma0_diag_size() != 0) {
    if (imu.sigma0_diag_size() != 5) return Status::InvalidArgument("device.imu_noise.sigma0_diag: expected 5 values");
    for (int i = 0; i < 5; ++i) c.imu.sigma0_diag(i) = imu.sigma0_diag(i);
  }
  if (imu.has_nominal_dt()) c.imu.nominal_dt = imu.nominal_dt();
  const auto& f = d.filter();
  c.filter.kind = f.kind();
  if (f.has_particles()) c.filter.particles = f.particles();
  if (f.has_speed_constraint()) c.filter.speed_constraint = f.speed_constraint();
  if (f.has_seed()) c.filter.seed = f.seed();
  if (f.has_miss_reads()) c.filter.miss_reads = f.miss_reads();
  if (f.has_wifi_gate_chi2()) c.filter.wifi_gate_chi2 = f.wifi_gate_chi2();
  if (f.has_wifi_bias_fraction()) c.filter.wifi_bias_fraction = f.wifi_bias_fraction();
  if (f.has_wifi_bias_corr_m()) c.filter.wifi_bias_corr_m = f.wifi_bias_corr_m();
  if (f.has_wifi_bias_tau_s()) c.filter.wifi_bias_tau_s = f.wifi_bias_tau_s();
  if (f.has_wifi_radio_map()) c.filter.wifi_use_radio_map = f.wifi_radio_map();
  return spec;
}

void DeviceSpecToProto(const DeviceSpec& spec, v1::Device* out) {
  out->set_display_name(spec.display_name);
  DeviceConfigToProto(spec.config, DeviceKindToProto(spec.kind), out);
}

void DeviceConfigToProto(const DeviceConfig& cfg, v1::DeviceKind kind, v1::Device* out) {
  out->set_kind(kind);
  auto* r = out->mutable_rfid_reader();
  r->set_antenna_x(cfg.reader.antenna.x);
  r->set_antenna_y(cfg.reader.antenna.y);
  r->set_antenna_phi(cfg.reader.antenna.theta);
  r->set_shape(cfg.reader.shape == DetectionShape::kCircle ? v1::DETECTION_SHAPE_CIRCLE : v1::DETECTION_SHAPE_RECTANGLE);
  r->set_radius(cfg.reader.radius);
  r->set_width(cfg.reader.width);
  r->set_height(cfg.reader.height);
  r->clear_measurement_covariance();
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j) r->add_measurement_covariance(cfg.reader.R(i, j));
  auto* o = out->mutable_odometry_noise();
  o->clear_alpha();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) o->add_alpha(cfg.odometry.alpha(i, j));
  auto* m = out->mutable_imu_noise();
  m->clear_p_diag();
  m->clear_q_diag();
  m->clear_sigma0_diag();
  for (int i = 0; i < 3; ++i) m->add_p_diag(cfg.imu.P_diag(i));
  for (int i = 0; i < 5; ++i) m->add_q_diag(cfg.imu.Q_diag(i));
  for (int i = 0; i < 5; ++i) m->add_sigma0_diag(cfg.imu.sigma0_diag(i));
  m->set_nominal_dt(cfg.imu.nominal_dt);
  auto* f = out->mutable_filter();
  f->set_kind(cfg.filter.kind);
  f->set_particles(cfg.filter.particles);
  f->set_speed_constraint(cfg.filter.speed_constraint);
  f->set_seed(cfg.filter.seed);
  f->set_miss_reads(cfg.filter.miss_reads);
  if (cfg.filter.wifi_gate_chi2) f->set_wifi_gate_chi2(*cfg.filter.wifi_gate_chi2);
  f->set_wifi_bias_fraction(cfg.filter.wifi_bias_fraction);
  f->set_wifi_bias_corr_m(cfg.filter.wifi_bias_corr_m);
  f->set_wifi_bias_tau_s(cfg.filter.wifi_bias_tau_s);
  f->set_wifi_radio_map(cfg.filter.wifi_use_radio_map);
}

// --- filters ---

void FilterSpecToProto(const FilterSpec& spec, v1::FilterConfig* out) {
  out->set_kind(spec.kind);
  if (spec.particles) out->set_particles(*spec.particles);
  if (spec.speed_constraint) out->set_speed_constraint(*spec.speed_constraint);
  if (spec.miss_reads) out->set_miss_reads(*spec.miss_reads);
  if (spec.wifi_gate_chi2) out->set_wifi_gate_chi2(*spec.wifi_gate_chi2);
  if (spec.wifi_use_radio_map) out->set_wifi_radio_map(*spec.wifi_use_radio_map);
}

}  // namespace locd::convert
