#include "core/sim/scenario.h"

#include <Eigen/LU>
#include <climits>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <sstream>

#include "core/events/events.h"
#include "core/sim/json_schema.h"

namespace locd::sim {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

double Positive(const JsonNode& n) {
  const double v = n.Number();
  if (!(v > 0)) n.Fail("must be > 0");
  return v;
}
double NonNegative(const JsonNode& n) {
  const double v = n.Number();
  if (!(v >= 0)) n.Fail("must be >= 0");
  return v;
}
double Probability(const JsonNode& n) {
  const double v = n.Number();
  if (!(v >= 0 && v <= 1)) n.Fail("must be in [0, 1]");
  return v;
}
int64_t Nanos(const JsonNode& n, bool positive) {
  const double s = positive ? Positive(n) : NonNegative(n);
  if (s > 1e6) n.Fail("must be <= 1e6 s");
  const int64_t ns = NanosFromSeconds(s);
  // A positive period below half a nanosecond rounds to 0: the simulator then produced no
  // events at all, silently (a property tests/fuzz/scenario_fuzzer checks).
  if (positive && ns <= 0) n.Fail("must be >= 1e-9 s");
  return ns;
}
// An integer that must lie in [lo, hi], checked before it is narrowed to an int (4294967297
// rows used to be read as 1).
int IntIn(const JsonNode& n, int lo, int hi) {
  const int64_t v = n.Int();
  if (v < lo || v > hi) n.Fail("must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return static_cast<int>(v);
}

template <int N>
Eigen::Matrix<double, N, 1> Vector(const JsonNode& n, bool positive) {
  if (n.size() != N) n.Fail("expected " + std::to_string(N) + " numbers");
  Eigen::Matrix<double, N, 1> v;
  for (int i = 0; i < N; ++i) v(i) = positive ? Positive(n.At(i)) : NonNegative(n.At(i));
  return v;
}

Mat2 ParseR(const JsonNode& reader) {
  if (reader.Has("R") && reader.Has("R_sigma")) reader.Fail("give either R or R_sigma, not both");
  if (auto s = reader.Find("R_sigma")) {
    const double sigma = Positive(*s);
    return Mat2::Identity() * sigma * sigma;
  }
  JsonNode r = reader.Get("R");
  if (r.size() != 2) r.Fail("expected a 2x2 matrix [[a, b], [c, d]]");
  Mat2 R;
  for (int i = 0; i < 2; ++i) {
    JsonNode row = r.At(i);
    if (row.size() != 2) row.Fail("expected 2 numbers");
    for (int j = 0; j < 2; ++j) R(i, j) = row.At(j).Number();
  }
  if (std::fabs(R(0, 1) - R(1, 0)) > 1e-15 || !(R(0, 0) > 0) || !(R.determinant() > 0))
    r.Fail("must be symmetric positive definite");
  return R;
}

RfidReaderConfig ParseReader(const JsonNode& n, const RfidReaderConfig& def, bool need_r) {
  n.CheckKeys({"antenna", "shape", "radius", "width", "height", "R", "R_sigma"});
  RfidReaderConfig c = def;
  if (auto a = n.Find("antenna")) {
    a->CheckKeys({"x", "y", "phi_deg"});
    c.antenna.x = a->NumberOr("x", 0);
    c.antenna.y = a->NumberOr("y", 0);
    c.antenna.theta = a->NumberOr("phi_deg", 0) * kDeg;
  }
  if (auto s = n.Find("shape")) {
    const std::string v = s->String();
    if (v == "circle") c.shape = DetectionShape::kCircle;
    else if (v == "rectangle") c.shape = DetectionShape::kRectangle;
    else s->Fail("expected \"circle\" or \"rectangle\"");
  }
  if (auto r = n.Find("radius")) c.radius = Positive(*r);
  if (auto w = n.Find("width")) c.width = Positive(*w);
  if (auto h = n.Find("height")) c.height = Positive(*h);
  if (n.Has("R") || n.Has("R_sigma")) c.R = ParseR(n);
  else if (need_r) n.Fail("missing R or R_sigma");
  return c;
}

Eigen::Matrix<double, 3, 4> ParseAlpha(const JsonNode& n) {
  if (n.size() != 3) n.Fail("expected 3 rows of 4 coefficients (sigma_x, sigma_y, sigma_theta)");
  Eigen::Matrix<double, 3, 4> a;
  for (int i = 0; i < 3; ++i) {
    JsonNode row = n.At(i);
    if (row.size() != 4) row.Fail("expected 4 coefficients (|dx|, |dy|, |dtheta|, |dphi_e|)");
    for (int j = 0; j < 4; ++j) a(i, j) = NonNegative(row.At(j));
  }
  return a;
}

void ParseMap(const JsonNode& m, SiteMapSpec* spec) {
  m.CheckKeys({"tag_grids", "tags", "removed_tags", "access_points", "storage_areas", "zones", "radio_map"});
  if (auto g = m.Find("tag_grids")) {
    for (size_t i = 0; i < g->size(); ++i) {
      JsonNode n = g->At(i);
      n.CheckKeys({"id_prefix", "origin", "pitch", "rows", "cols", "sigma"});
      TagGrid t;
      t.id_prefix = n.StringOr("id_prefix", "T");
      t.origin = n.Get("origin").Point();
      t.pitch = Positive(n.Get("pitch"));
      const int64_t rows = n.Get("rows").Int(), cols = n.Get("cols").Int();
      if (rows <= 0 || cols <= 0) n.Fail("rows and cols must be > 0");
      t.rows = IntIn(n.Get("rows"), 1, INT_MAX);
      t.cols = IntIn(n.Get("cols"), 1, INT_MAX);
      t.sigma = n.Has("sigma") ? NonNegative(n.Get("sigma")) : 0;
      spec->tag_grids.push_back(t);
    }
  }
  if (auto g = m.Find("tags")) {
    for (size_t i = 0; i < g->size(); ++i) {
      JsonNode n = g->At(i);
      n.CheckKeys({"id", "pos", "sigma"});
      spec->tags.push_back({n.Get("id").String(), n.Get("pos").Point(),
                            n.Has("sigma") ? NonNegative(n.Get("sigma")) : 0});
    }
  }
  if (auto g = m.Find("removed_tags"))
    for (size_t i = 0; i < g->size(); ++i) spec->removed_tags.push_back(g->At(i).String());
  if (auto g = m.Find("access_points")) {
    for (size_t i = 0; i < g->size(); ++i) {
      JsonNode n = g->At(i);
      n.CheckKeys({"id", "pos", "a_dbm", "n", "r_db2"});
      AccessPoint ap;
      ap.id = n.Get("id").String();
      ap.pos = n.Get("pos").Point();
      ap.a_dbm = n.Number("a_dbm");
      ap.n = Positive(n.Get("n"));
      ap.r_db2 = Positive(n.Get("r_db2"));
      spec->access_points.push_back(ap);
    }
  }
  if (auto g = m.Find("storage_areas")) {
    for (size_t i = 0; i < g->size(); ++i) {
      JsonNode n = g->At(i);
      n.CheckKeys({"id", "xmin", "xmax", "ymin", "ymax", "constrained", "sigma"});
      StorageArea a;
      a.id = n.Get("id").String();
      a.xmin = n.Number("xmin");
      a.xmax = n.Number("xmax");
      a.ymin = n.Number("ymin");
      a.ymax = n.Number("ymax");
      const std::string c = n.StringOr("constrained", "vx");
      if (c == "vx") a.constrained = ConstrainedVelocity::kVx;
      else if (c == "vy") a.constrained = ConstrainedVelocity::kVy;
      else n.Get("constrained").Fail("expected \"vx\" or \"vy\"");
      a.sigma = n.Has("sigma") ? Positive(n.Get("sigma")) : 1.0;
      spec->storage_areas.push_back(a);
    }
  }
  if (auto g = m.Find("zones")) {
    for (size_t i = 0; i < g->size(); ++i) {
      JsonNode n = g->At(i);
      n.CheckKeys({"id", "polygon"});
      Zone z;
      z.id = n.Get("id").String();
      JsonNode p = n.Get("polygon");
      for (size_t k = 0; k < p.size(); ++k) z.polygon.push_back(p.At(k).Point());
      spec->zones.push_back(z);
    }
  }
  if (auto r = m.Find("radio_map")) {  // SiteMap.radio_map; ranges checked by SiteMap::Create
    r->CheckKeys({"pitch", "nodes"});
    RadioMapSpec rs;
    rs.pitch = Positive(r->Get("pitch"));
    JsonNode nodes = r->Get("nodes");
    for (size_t i = 0; i < nodes.size(); ++i) {
      JsonNode n = nodes.At(i);
      n.CheckKeys({"x", "y", "readings"});  // as in a locctl apply file: one radio map document
      RadioMapNode node{Vec2(n.Number("x"), n.Number("y")), {}};
      JsonNode rd = n.Get("readings");
      for (size_t k = 0; k < rd.size(); ++k) {
        JsonNode x = rd.At(k);
        x.CheckKeys({"ap_id", "mean_dbm", "variance_db2", "count"});
        node.readings.push_back({x.Get("ap_id").String(), x.Number("mean_dbm"), NonNegative(x.Get("variance_db2")),
                                 IntIn(x.Get("count"), 1, INT_MAX)});
      }
      rs.nodes.push_back(std::move(node));
    }
    spec->radio_map = std::move(rs);
  }
}

void ParseDevice(const JsonNode& d, Scenario* s) {
  d.CheckKeys({"id", "reader", "odometry_noise", "imu_noise", "initial_pose", "wifi_filter"});
  s->device_id = d.StringOr("id", "agv-1");
  if (s->device_id.empty()) d.Get("id").Fail("must not be empty");
  if (auto r = d.Find("reader")) s->device.reader = ParseReader(*r, s->device.reader, true);
  if (auto o = d.Find("odometry_noise")) {
    o->CheckKeys({"alpha"});
    s->device.odometry.alpha = ParseAlpha(o->Get("alpha"));
  }
  if (auto i = d.Find("imu_noise")) {
    i->CheckKeys({"P_diag", "Q_diag", "sigma0_diag", "nominal_dt"});
    if (auto p = i->Find("P_diag")) s->device.imu.P_diag = Vector<3>(*p, true);
    if (auto q = i->Find("Q_diag")) s->device.imu.Q_diag = Vector<5>(*q, true);
    if (auto q = i->Find("sigma0_diag")) s->device.imu.sigma0_diag = Vector<5>(*q, true);
    if (auto t = i->Find("nominal_dt")) s->device.imu.nominal_dt = Positive(*t);
  }
  if (auto w = d.Find("wifi_filter")) {  // FilterConfig's Wi-Fi options (device_config.h)
    w->CheckKeys({"gate_chi2", "bias_fraction", "bias_corr_m", "bias_tau_s"});
    FilterConfig& f = s->device.filter;
    if (auto g = w->Find("gate_chi2")) f.wifi_gate_chi2 = NonNegative(*g);
    if (auto g = w->Find("bias_fraction")) {
      f.wifi_bias_fraction = NonNegative(*g);
      if (!(f.wifi_bias_fraction < 1)) g->Fail("must be < 1");
    }
    if (auto g = w->Find("bias_corr_m")) f.wifi_bias_corr_m = Positive(*g);
    if (auto g = w->Find("bias_tau_s")) f.wifi_bias_tau_s = Positive(*g);
  }
  if (auto p = d.Find("initial_pose")) {
    p->CheckKeys({"x", "y", "theta_deg", "cov_diag"});
    InitialPose ip;
    ip.pose = Vec3(p->Number("x"), p->Number("y"), p->NumberOr("theta_deg", 0) * kDeg);
    ip.cov = Vector<3>(p->Get("cov_diag"), true).asDiagonal();
    s->initial_pose = ip;
  }
}

void ParseTrajectory(const JsonNode& t, TrajectorySpec* tr) {
  t.CheckKeys({"start", "waypoints", "laps", "speed", "accel", "yaw_rate_deg_s", "yaw_accel_deg_s2",
               "heading", "start_dwell_s", "corner_dwell_s", "end_dwell_s", "truth"});
  tr->start = t.Get("start").Point();
  JsonNode w = t.Get("waypoints");
  if (w.size() == 0) w.Fail("needs at least one waypoint");
  for (size_t i = 0; i < w.size(); ++i) tr->waypoints.push_back(w.At(i).Point());
  tr->laps = t.Has("laps") ? IntIn(t.Get("laps"), 1, 10000) : 1;
  tr->speed = Positive(t.Get("speed"));
  if (auto a = t.Find("accel")) tr->accel = Positive(*a);
  if (auto a = t.Find("yaw_rate_deg_s")) tr->yaw_rate = Positive(*a) * kDeg;
  if (auto a = t.Find("yaw_accel_deg_s2")) tr->yaw_accel = Positive(*a) * kDeg;
  JsonNode h = t.Get("heading");
  h.CheckKeys({"mode", "deg", "offset_deg", "initial_deg"});
  const std::string mode = h.Get("mode").String();
  if (mode == "constant") {
    tr->heading_mode = HeadingMode::kConstant;
    tr->heading = h.Number("deg") * kDeg;
    if (h.Has("offset_deg") || h.Has("initial_deg")) h.Fail("constant heading takes only \"deg\"");
  } else if (mode == "tangent") {
    tr->heading_mode = HeadingMode::kTangent;
    tr->heading_offset = h.NumberOr("offset_deg", 0) * kDeg;
    if (h.Has("initial_deg")) tr->initial_heading = h.Number("initial_deg") * kDeg;
    if (h.Has("deg")) h.Get("deg").Fail("tangent heading takes offset_deg/initial_deg, not deg");
  } else {
    h.Get("mode").Fail("expected \"constant\" or \"tangent\"");
  }
  if (auto d = t.Find("start_dwell_s")) tr->start_dwell = NonNegative(*d);
  if (auto d = t.Find("corner_dwell_s")) tr->corner_dwell = NonNegative(*d);
  if (auto d = t.Find("end_dwell_s")) tr->end_dwell = NonNegative(*d);
  if (auto m = t.Find("truth")) {
    const std::string v = m->String();
    if (v == "planned") tr->truth = TruthMode::kPlanned;
    else if (v == "odometry_driven") tr->truth = TruthMode::kOdometryDriven;
    else m->Fail("expected \"planned\" or \"odometry_driven\"");
  }
}

std::string ResolvePath(const std::string& base_dir, const std::string& p) {
  std::filesystem::path path(p);
  if (path.is_absolute() || base_dir.empty()) return p;
  return (std::filesystem::path(base_dir) / path).lexically_normal().string();
}

void ParseSensors(const JsonNode& s, Scenario* sc) {
  s.CheckKeys({"odometry", "rfid", "imu", "wifi", "pose_fix"});
  if (auto f = s.Find("pose_fix")) {
    f->CheckKeys({"period_s", "phase_s", "sigma_xy", "sigma_theta", "stations"});
    PoseFixSimSpec& pf = sc->pose_fix;
    pf.enabled = true;
    if (auto p = f->Find("period_s")) pf.period_ns = Nanos(*p, true);
    if (auto p = f->Find("phase_s")) pf.phase_ns = Nanos(*p, false);
    // Bounds of the fixes it produces (kMinFixVariance .. kMaxFixVariance).
    auto sigma = [](const JsonNode& n) {
      const double v = Positive(n);
      if (v * v < kMinFixVariance || v * v > kMaxFixVariance) n.Fail("must be in [1e-5, 1000]");
      return v;
    };
    if (auto p = f->Find("sigma_xy")) pf.sigma_xy = sigma(*p);
    if (auto p = f->Find("sigma_theta")) pf.sigma_theta = sigma(*p);
    if (auto st = f->Find("stations")) {
      if (st->size() > 10'000) st->Fail("at most 10000 stations");
      for (size_t i = 0; i < st->size(); ++i) {
        JsonNode n = st->At(i);
        n.CheckKeys({"pos", "radius_m"});
        JsonNode pos = n.Get("pos");
        if (pos.size() != 2) pos.Fail("expected 2 numbers");
        PoseFixSimSpec::Station station;
        station.pos = Vec2(pos.At(0).Number(), pos.At(1).Number());
        if (!(std::fabs(station.pos.x()) <= SiteMap::kMaxCoordinate && std::fabs(station.pos.y()) <= SiteMap::kMaxCoordinate))
          pos.Fail("must be within 1e6 m of the origin");
        if (auto r = n.Find("radius_m")) station.radius_m = Positive(*r);
        pf.stations.push_back(station);
      }
    }
  }
  sc->odometry.noise = sc->device.odometry;
  sc->rfid.reader = sc->device.reader;
  sc->imu.P_diag = sc->device.imu.P_diag;
  if (auto o = s.Find("odometry")) {
    o->CheckKeys({"period_s", "alpha"});
    sc->odometry.enabled = true;
    if (auto p = o->Find("period_s")) sc->odometry.period_ns = Nanos(*p, true);
    if (auto a = o->Find("alpha")) sc->odometry.noise.alpha = ParseAlpha(*a);
  }
  if (auto r = s.Find("rfid")) {
    r->CheckKeys({"period_s", "phase_s", "delay_s", "tag_sigma", "miss_probability", "reader"});
    sc->rfid.enabled = true;
    if (auto p = r->Find("period_s")) sc->rfid.period_ns = Nanos(*p, true);
    if (auto p = r->Find("phase_s")) sc->rfid.phase_ns = Nanos(*p, false);
    if (auto d = r->Find("delay_s")) {
      if (d->is_array()) {
        if (d->size() != 2) d->Fail("expected a number or [min, max]");
        sc->rfid.delay_min = NonNegative(d->At(0));
        sc->rfid.delay_max = NonNegative(d->At(1));
        if (sc->rfid.delay_max < sc->rfid.delay_min) d->Fail("max < min");
      } else {
        sc->rfid.delay_min = sc->rfid.delay_max = NonNegative(*d);
      }
      if (sc->rfid.delay_max > 10) d->Fail("must be <= 10 s");
    }
    if (auto t = r->Find("tag_sigma")) sc->rfid.tag_sigma = NonNegative(*t);
    if (auto m = r->Find("miss_probability")) sc->rfid.miss_probability = Probability(*m);
    if (auto g = r->Find("reader")) sc->rfid.reader = ParseReader(*g, sc->device.reader, false);
  }
  if (auto i = s.Find("imu")) {
    i->CheckKeys({"period_s", "P_diag"});
    sc->imu.enabled = true;
    if (auto p = i->Find("period_s")) sc->imu.period_ns = Nanos(*p, true);
    if (auto p = i->Find("P_diag")) sc->imu.P_diag = Vector<3>(*p, false);
  }
  if (auto w = s.Find("wifi")) {
    w->CheckKeys({"period_s", "phase_s", "shadowing_db", "scan_miss_probability",
                  "ap_miss_probability", "min_rssi_dbm", "quantize_db", "correlated_shadowing",
                  "foreign_aps", "outliers", "moved_aps"});
    sc->wifi.enabled = true;
    if (auto p = w->Find("period_s")) sc->wifi.period_ns = Nanos(*p, true);
    if (auto p = w->Find("phase_s")) sc->wifi.phase_ns = Nanos(*p, false);
    if (auto p = w->Find("shadowing_db")) sc->wifi.shadowing_db = NonNegative(*p);
    if (auto p = w->Find("scan_miss_probability")) sc->wifi.scan_miss_probability = Probability(*p);
    if (auto p = w->Find("ap_miss_probability")) sc->wifi.ap_miss_probability = Probability(*p);
    if (auto p = w->Find("min_rssi_dbm")) sc->wifi.min_rssi_dbm = p->Number();
    if (auto p = w->Find("quantize_db")) sc->wifi.quantize_db = NonNegative(*p);
    if (auto c = w->Find("correlated_shadowing")) {
      c->CheckKeys({"sigma_db", "correlation_m", "temporal_sigma_db", "temporal_tau_s", "components"});
      CorrelatedShadowingSpec& cs = sc->wifi.correlated;
      cs.enabled = true;
      if (auto p = c->Find("sigma_db")) cs.sigma_db = NonNegative(*p);
      if (auto p = c->Find("correlation_m")) cs.correlation_m = Positive(*p);
      if (auto p = c->Find("temporal_sigma_db")) cs.temporal_sigma_db = NonNegative(*p);
      if (auto p = c->Find("temporal_tau_s")) cs.temporal_tau_s = Positive(*p);
      if (auto p = c->Find("components")) cs.components = IntIn(*p, 1, 4096);
      // Bounded memory: components x APs sinusoids of 24 bytes.
      if (static_cast<double>(cs.components) * static_cast<double>(sc->map.access_points.size()) > 4e6)
        c->Fail("components x access points must be <= 4e6");
    }
    if (auto f = w->Find("foreign_aps")) {
      f->CheckKeys({"count", "probability", "rssi_dbm"});
      ForeignApSpec& fa = sc->wifi.foreign;
      fa.count = IntIn(f->Get("count"), 0, 1000);
      if (auto p = f->Find("probability")) fa.probability = Probability(*p);
      if (auto r = f->Find("rssi_dbm")) {
        if (r->size() != 2) r->Fail("expected [min, max]");
        fa.rssi_min_dbm = r->At(0).Number();
        fa.rssi_max_dbm = r->At(1).Number();
        if (!(fa.rssi_max_dbm >= fa.rssi_min_dbm)) r->Fail("max < min");
      }
    }
    if (auto o = w->Find("outliers")) {
      o->CheckKeys({"probability", "min_db", "max_db"});
      RssiOutlierSpec& os = sc->wifi.outliers;
      if (auto p = o->Find("probability")) os.probability = Probability(*p);
      if (auto p = o->Find("min_db")) os.min_db = NonNegative(*p);
      if (auto p = o->Find("max_db")) os.max_db = NonNegative(*p);
      if (os.max_db < os.min_db) o->Get("max_db").Fail("must be >= min_db");
    }
    if (auto m = w->Find("moved_aps")) {
      for (size_t i = 0; i < m->size(); ++i) {
        JsonNode n = m->At(i);
        n.CheckKeys({"id", "pos", "at_s"});
        MovedApSpec mv;
        mv.id = n.Get("id").String();
        mv.pos = n.Get("pos").Point();
        mv.at_s = NonNegative(n.Get("at_s"));
        bool known = false;
        for (const AccessPoint& ap : sc->map.access_points) known = known || ap.id == mv.id;
        if (!known) n.Get("id").Fail("not an access point of the map");
        sc->wifi.moved_aps.push_back(mv);
      }
    }
  }
}

Scenario ParseOrThrow(const nlohmann::json& j, const std::string& base_dir) {
  JsonNode root(j, "");
  root.CheckKeys({"name", "description", "map", "device", "filters", "trajectory", "labyrinth",
                  "sensors", "scoring", "survey"});
  Scenario s;
  s.name = root.Get("name").String();
  if (s.name.empty()) root.Get("name").Fail("must not be empty");
  s.description = root.StringOr("description", "");
  ParseMap(root.Get("map"), &s.map);
  if (auto d = root.Find("device")) ParseDevice(*d, &s);
  if (auto f = root.Find("filters"))
    for (size_t i = 0; i < f->size(); ++i) s.filters.push_back(f->At(i).String());
  const bool has_traj = root.Has("trajectory"), has_lab = root.Has("labyrinth");
  if (has_traj == has_lab) root.Fail("needs exactly one of \"trajectory\" and \"labyrinth\"");
  if (has_traj) {
    ParseTrajectory(root.Get("trajectory"), &s.trajectory);
  } else {
    JsonNode l = root.Get("labyrinth");
    l.CheckKeys({"input", "ground_truth", "yaw_sign", "wheel_base_factor", "heading_window",
                 "min_speed"});
    s.use_labyrinth = true;
    s.labyrinth.input_path = ResolvePath(base_dir, l.Get("input").String());
    s.labyrinth.ground_truth_path = ResolvePath(base_dir, l.Get("ground_truth").String());
    s.labyrinth.yaw_sign = l.NumberOr("yaw_sign", -1);
    if (s.labyrinth.yaw_sign != 1 && s.labyrinth.yaw_sign != -1) l.Get("yaw_sign").Fail("must be 1 or -1");
    if (l.Has("wheel_base_factor")) s.labyrinth.wheel_base_factor = Positive(l.Get("wheel_base_factor"));
    s.labyrinth.heading_window = l.Has("heading_window") ? IntIn(l.Get("heading_window"), 1, 100) : 2;
    if (l.Has("min_speed")) s.labyrinth.min_speed = NonNegative(l.Get("min_speed"));
  }
  ParseSensors(root.Get("sensors"), &s);
  if (auto sc = root.Find("scoring")) {
    sc->CheckKeys({"heading", "truth_period_s"});
    s.scoring.heading = sc->BoolOr("heading", true);
    if (auto p = sc->Find("truth_period_s")) s.scoring.truth_period_ns = Nanos(*p, true);
  }
  if (auto sv = root.Find("survey")) {
    sv->CheckKeys({"pitch_m", "scans_per_point", "area"});
    if (auto p = sv->Find("pitch_m")) s.survey.pitch_m = Positive(*p);
    if (auto p = sv->Find("scans_per_point")) s.survey.scans_per_point = IntIn(*p, 1, 1000);
    if (auto a = sv->Find("area")) {
      if (a->size() != 4) a->Fail("expected [xmin, ymin, xmax, ymax]");
      std::array<double, 4> v;
      for (size_t i = 0; i < 4; ++i) v[i] = a->At(i).Number();
      if (!(v[2] > v[0]) || !(v[3] > v[1])) a->Fail("needs xmax > xmin and ymax > ymin");
      s.survey.area = v;
    }
  }
  // Cross-field checks.
  if (s.use_labyrinth && !s.odometry.enabled)
    root.Get("sensors").Fail("a labyrinth scenario needs sensors.odometry");
  if (s.use_labyrinth && s.imu.enabled) root.Get("sensors").Get("imu").Fail("not available with labyrinth");
  if (!s.use_labyrinth && s.odometry.enabled == s.imu.enabled)
    root.Get("sensors").Fail("needs exactly one motion sensor: odometry or imu");
  if (s.trajectory.truth == TruthMode::kOdometryDriven && !s.odometry.enabled)
    root.Get("trajectory").Get("truth").Fail("odometry_driven needs sensors.odometry");
  if (s.rfid.enabled && s.map.tags.empty() && s.map.tag_grids.empty())
    root.Get("map").Fail("sensors.rfid needs tags in the map");
  if (s.wifi.enabled && s.map.access_points.empty())
    root.Get("map").Fail("sensors.wifi needs access_points in the map");
  return s;
}

}  // namespace

StatusOr<Scenario> ParseScenario(const nlohmann::json& root, const std::string& base_dir) {
  try {
    Scenario s = ParseOrThrow(root, base_dir);
    auto map = SiteMap::Create(s.map);  // validate the map now, with the map's own messages
    if (!map.ok()) return map.status().WithPrefix("map");
    return s;
  } catch (const SchemaError& e) {
    return Status::InvalidArgument(e.message);
  }
}

nlohmann::ordered_json RadioMapToJson(const RadioMapSpec& spec) {
  nlohmann::ordered_json nodes = nlohmann::ordered_json::array();
  for (const RadioMapNode& n : spec.nodes) {
    nlohmann::ordered_json readings = nlohmann::ordered_json::array();
    for (const RadioMapReading& r : n.readings)
      readings.push_back({{"ap_id", r.ap_id}, {"mean_dbm", r.mean_dbm}, {"variance_db2", r.var_db2}, {"count", r.count}});
    nodes.push_back({{"x", n.pos.x()}, {"y", n.pos.y()}, {"readings", std::move(readings)}});
  }
  return {{"pitch", spec.pitch}, {"nodes", std::move(nodes)}};
}

StatusOr<Scenario> LoadScenarioFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(path + ": cannot open scenario file");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  const std::string ext = std::filesystem::path(path).extension().string();
  StatusOr<nlohmann::json> tree = (ext == ".yaml" || ext == ".yml") ? ParseYamlText(text, path)
                                                                    : ParseJsonText(text, path);
  if (!tree.ok()) return tree.status();
  const std::string dir = std::filesystem::path(path).parent_path().string();
  auto s = ParseScenario(*tree, dir);
  if (!s.ok()) return s.status().WithPrefix(path);
  s->source_path = path;
  return s;
}

}  // namespace locd::sim
