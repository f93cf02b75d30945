#include "clients/client/apply_file.h"

#include <google/protobuf/util/field_mask_util.h>
#include <google/protobuf/util/message_differencer.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <set>
#include <sstream>
#include <string_view>

#include "clients/client/convert.h"
#include "core/filters/filter_spec.h"

namespace locd::client {

namespace v1 = locd::v1;

namespace {

// A failed call as a Status prefixed with `what` (the call and its resource).
Status RpcError(const std::string& what, const grpc::Status& s) {
  Status st = FromGrpc(s);
  return Status(st.code(), what + ": " + st.message());
}

struct ParseError {
  std::string message;
};

// A YAML node with its path from the root and the file name, for error messages.
class Node {
 public:
  Node(YAML::Node n, std::string path, const std::string* file)
      : n_(std::move(n)), path_(std::move(path)), file_(file) {}

  [[noreturn]] void Fail(const std::string& msg) const {
    const YAML::Mark m = n_.Mark();
    std::string where = *file_;
    if (m.line >= 0) where += ":" + std::to_string(m.line + 1) + ":" + std::to_string(m.column + 1);
    throw ParseError{where + ": " + (path_.empty() ? "<root>" : path_) + ": " + msg};
  }
  int line() const { return n_.Mark().line + 1; }
  const std::string& path() const { return path_; }

  bool IsMap() const { return n_.IsMap(); }
  bool IsSeq() const { return n_.IsSequence(); }
  bool IsScalar() const { return n_.IsScalar(); }

  void ExpectMap() const {
    if (!n_.IsMap()) Fail("expected a mapping (key: value)");
  }
  void CheckKeys(std::initializer_list<std::string_view> allowed) const {
    ExpectMap();
    for (auto it = n_.begin(); it != n_.end(); ++it) {
      const std::string k = it->first.as<std::string>();
      bool ok = false;
      for (auto a : allowed) ok = ok || a == k;
      if (!ok) {
        std::string list;
        for (auto a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
        Node(it->first, Child(k), file_).Fail("unknown field (expected one of: " + list + ")");
      }
    }
  }
  bool Has(const std::string& key) const { return n_.IsMap() && n_[key]; }
  Node Get(const std::string& key) const {
    if (!Has(key)) Fail("missing required field '" + key + "'");
    return Node(n_[key], Child(key), file_);
  }
  size_t size() const {
    if (!n_.IsSequence()) Fail("expected a list");
    return n_.size();
  }
  Node At(size_t i) const { return Node(n_[i], path_ + "[" + std::to_string(i) + "]", file_); }

  std::string String() const {
    if (!n_.IsScalar()) Fail("expected a string");
    return n_.Scalar();
  }
  double Number() const {
    if (!n_.IsScalar()) Fail("expected a number");
    const std::string& s = n_.Scalar();
    try {
      size_t used = 0;
      double v = std::stod(s, &used);
      if (used != s.size()) Fail("expected a number, got '" + s + "'");
      if (!std::isfinite(v)) Fail("not finite");
      return v;
    } catch (const ParseError&) {
      throw;
    } catch (...) {
      Fail("expected a number, got '" + s + "'");
    }
  }
  int64_t Int() const {
    const double v = Number();
    if (v != std::floor(v) || std::fabs(v) > 9e15) Fail("expected an integer");
    return static_cast<int64_t>(v);
  }
  bool Bool() const {
    if (!n_.IsScalar()) Fail("expected true or false");
    const std::string& s = n_.Scalar();
    if (s == "true" || s == "True" || s == "yes") return true;
    if (s == "false" || s == "False" || s == "no") return false;
    Fail("expected true or false, got '" + s + "'");
  }
  std::vector<double> Numbers(size_t n_expected = 0) const {
    const size_t n = size();
    if (n_expected && n != n_expected)
      Fail("expected " + std::to_string(n_expected) + " numbers, got " + std::to_string(n));
    std::vector<double> out;
    for (size_t i = 0; i < n; ++i) out.push_back(At(i).Number());
    return out;
  }

 private:
  std::string Child(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  YAML::Node n_;
  std::string path_;
  const std::string* file_;
};

// Resource ids (resources.proto): 1..63 of [a-z0-9-_.], starting with a letter or digit.
void CheckId(const Node& n, const std::string& id) {
  auto bad = [&](const std::string& why) { n.Fail("'" + id + "' is not a valid id: " + why); };
  if (id.empty() || id.size() > 63) bad("1 to 63 characters");
  if (!std::isalnum(static_cast<unsigned char>(id[0]))) bad("must start with a letter or digit");
  for (char c : id)
    if (!(std::islower(static_cast<unsigned char>(c)) || std::isdigit(static_cast<unsigned char>(c)) ||
          c == '-' || c == '_' || c == '.'))
      bad("only a-z, 0-9, '-', '_' and '.'");
}

void ParsePoint(const Node& n, double* x, double* y) {
  auto v = n.Numbers(2);
  *x = v[0];
  *y = v[1];
}

void ParseMap(const Node& n, v1::SiteMap* m, bool* radio_map_declared) {
  n.CheckKeys({"tags", "tag_grids", "removed_tags", "access_points", "storage_areas", "zones", "radio_map"});
  *radio_map_declared = n.Has("radio_map");
  if (n.Has("radio_map") && n.Get("radio_map").IsScalar()) {
    Node r = n.Get("radio_map");
    if (r.String() != "none") r.Fail("expected a radio map {pitch, nodes} or none (remove the site's radio map)");
  } else if (n.Has("radio_map")) {  // the server checks the ranges and the grid (errors name the node)
    Node r = n.Get("radio_map");
    r.CheckKeys({"pitch", "nodes"});
    auto* rm = m->mutable_radio_map();
    Node pitch = r.Get("pitch");
    if (!(pitch.Number() > 0)) pitch.Fail("must be > 0");
    rm->set_pitch(pitch.Number());
    Node nodes = r.Get("nodes");
    for (size_t i = 0; i < nodes.size(); ++i) {
      Node nd = nodes.At(i);
      nd.CheckKeys({"x", "y", "readings"});
      auto* p = rm->add_nodes();
      p->set_x(nd.Get("x").Number());
      p->set_y(nd.Get("y").Number());
      Node rd = nd.Get("readings");
      for (size_t k = 0; k < rd.size(); ++k) {
        Node x = rd.At(k);
        x.CheckKeys({"ap_id", "mean_dbm", "variance_db2", "count"});
        auto* q = p->add_readings();
        q->set_ap_id(x.Get("ap_id").String());
        q->set_mean_dbm(x.Get("mean_dbm").Number());
        q->set_variance_db2(x.Has("variance_db2") ? x.Get("variance_db2").Number() : 0.0);
        Node c = x.Get("count");
        if (c.Int() < 1 || c.Int() > INT32_MAX) c.Fail("must be an integer >= 1");
        q->set_count(static_cast<int32_t>(c.Int()));
      }
    }
  }
  if (n.Has("tags")) {
    Node l = n.Get("tags");
    for (size_t i = 0; i < l.size(); ++i) {
      Node t = l.At(i);
      t.CheckKeys({"id", "x", "y", "sigma"});
      auto* p = m->add_tags();
      p->set_id(t.Get("id").String());
      p->set_x(t.Get("x").Number());
      p->set_y(t.Get("y").Number());
      if (t.Has("sigma")) p->set_sigma(t.Get("sigma").Number());
    }
  }
  if (n.Has("tag_grids")) {
    Node l = n.Get("tag_grids");
    for (size_t i = 0; i < l.size(); ++i) {
      Node g = l.At(i);
      g.CheckKeys({"id_prefix", "origin", "pitch", "rows", "cols", "sigma"});
      auto* p = m->add_tag_grids();
      if (g.Has("id_prefix")) p->set_id_prefix(g.Get("id_prefix").String());
      if (g.Has("origin")) {
        double x, y;
        ParsePoint(g.Get("origin"), &x, &y);
        p->set_origin_x(x);
        p->set_origin_y(y);
      }
      Node pitch = g.Get("pitch");
      if (pitch.Number() <= 0) pitch.Fail("must be > 0");
      p->set_pitch(pitch.Number());
      Node rows = g.Get("rows"), cols = g.Get("cols");
      if (rows.Int() <= 0) rows.Fail("must be > 0");
      if (cols.Int() <= 0) cols.Fail("must be > 0");
      p->set_rows(static_cast<int32_t>(rows.Int()));
      p->set_cols(static_cast<int32_t>(cols.Int()));
      if (g.Has("sigma")) p->set_sigma(g.Get("sigma").Number());
    }
  }
  if (n.Has("removed_tags")) {
    Node l = n.Get("removed_tags");
    for (size_t i = 0; i < l.size(); ++i) m->add_removed_tags(l.At(i).String());
  }
  if (n.Has("access_points")) {
    Node l = n.Get("access_points");
    for (size_t i = 0; i < l.size(); ++i) {
      Node a = l.At(i);
      a.CheckKeys({"id", "x", "y", "a_dbm", "n", "r_db2"});
      auto* p = m->add_access_points();
      p->set_id(a.Get("id").String());
      p->set_x(a.Get("x").Number());
      p->set_y(a.Get("y").Number());
      p->set_a_dbm(a.Has("a_dbm") ? a.Get("a_dbm").Number() : -40.0);
      p->set_n(a.Has("n") ? a.Get("n").Number() : 2.0);
      p->set_r_db2(a.Has("r_db2") ? a.Get("r_db2").Number() : 1.0);
    }
  }
  if (n.Has("storage_areas")) {
    Node l = n.Get("storage_areas");
    for (size_t i = 0; i < l.size(); ++i) {
      Node s = l.At(i);
      s.CheckKeys({"id", "xmin", "xmax", "ymin", "ymax", "constrained", "sigma"});
      auto* p = m->add_storage_areas();
      p->set_id(s.Get("id").String());
      p->set_xmin(s.Get("xmin").Number());
      p->set_xmax(s.Get("xmax").Number());
      p->set_ymin(s.Get("ymin").Number());
      p->set_ymax(s.Get("ymax").Number());
      Node c = s.Get("constrained");
      const std::string v = c.String();
      if (v == "vx" || v == "VX")
        p->set_constrained(v1::CONSTRAINED_AXIS_VX);
      else if (v == "vy" || v == "VY")
        p->set_constrained(v1::CONSTRAINED_AXIS_VY);
      else
        c.Fail("expected vx (aisles along y) or vy (aisles along x), got '" + v + "'");
      p->set_sigma(s.Has("sigma") ? s.Get("sigma").Number() : 1.0);
    }
  }
  if (n.Has("zones")) {
    Node l = n.Get("zones");
    for (size_t i = 0; i < l.size(); ++i) {
      Node z = l.At(i);
      z.CheckKeys({"id", "display_name", "polygon"});
      auto* p = m->add_zones();
      p->set_id(z.Get("id").String());
      if (z.Has("display_name")) p->set_display_name(z.Get("display_name").String());
      Node poly = z.Get("polygon");
      if (poly.size() < 3) poly.Fail("a polygon needs at least 3 vertices");
      for (size_t k = 0; k < poly.size(); ++k) {
        auto* v = p->add_polygon();
        double x, y;
        ParsePoint(poly.At(k), &x, &y);
        v->set_x(x);
        v->set_y(y);
      }
    }
  }
}

// A filter: a filter spec ("cekf", "pf:1000", "ekf_wifi:unconstrained"; the one parser of
// core/filters/filter_spec.h) or a mapping. Both accept the same kinds and particle counts.
void ParseFilter(const Node& n, v1::FilterConfig* f) {
  if (n.IsScalar()) {
    auto spec = ParseFilterSpec(n.String());
    if (!spec.ok()) n.Fail(spec.status().message());
    convert::FilterSpecToProto(*spec, f);
    return;
  }
  n.CheckKeys({"kind", "particles", "speed_constraint", "seed", "miss_reads", "wifi_gate_chi2", "wifi_bias_fraction",
               "wifi_bias_corr_m", "wifi_bias_tau_s", "wifi_radio_map"});
  if (n.Has("kind")) {
    Node k = n.Get("kind");
    const std::string kind = k.String();
    if (!kind.empty()) {  // empty: the device kind's default
      const Status st = CheckFilterKind(kind);
      if (!st.ok()) k.Fail(st.message());
    }
    f->set_kind(kind);
  }
  if (n.Has("particles")) {
    Node p = n.Get("particles");
    const Status st = CheckParticleCount(p.Int());
    if (!st.ok()) p.Fail(st.message());
    f->set_particles(static_cast<int32_t>(p.Int()));
  }
  if (n.Has("speed_constraint")) f->set_speed_constraint(n.Get("speed_constraint").Bool());
  if (n.Has("seed")) {
    Node s = n.Get("seed");
    if (s.Int() < 0) s.Fail("must be >= 0");
    f->set_seed(static_cast<uint64_t>(s.Int()));
  }
  // Ranges are the server's (ValidateDeviceConfig names the field); here only the types.
  if (n.Has("miss_reads")) {
    Node m = n.Get("miss_reads");
    if (m.Int() < 1 || m.Int() > kMaxMissReads) m.Fail("must be an integer in [1, " + std::to_string(kMaxMissReads) + "]");
    f->set_miss_reads(static_cast<int32_t>(m.Int()));
  }
  if (n.Has("wifi_gate_chi2")) f->set_wifi_gate_chi2(n.Get("wifi_gate_chi2").Number());
  if (n.Has("wifi_bias_fraction")) f->set_wifi_bias_fraction(n.Get("wifi_bias_fraction").Number());
  if (n.Has("wifi_bias_corr_m")) f->set_wifi_bias_corr_m(n.Get("wifi_bias_corr_m").Number());
  if (n.Has("wifi_bias_tau_s")) f->set_wifi_bias_tau_s(n.Get("wifi_bias_tau_s").Number());
  if (n.Has("wifi_radio_map")) f->set_wifi_radio_map(n.Get("wifi_radio_map").Bool());
}

void ParseDevice(const Node& n, ApplyDevice* d) {
  n.CheckKeys({"id", "display_name", "kind", "filter", "rfid_reader", "odometry_noise", "imu_noise"});
  Node id = n.Get("id");
  d->id = id.String();
  CheckId(id, d->id);
  d->line = n.line();
  v1::Device& dev = d->device;
  if (n.Has("display_name")) dev.set_display_name(n.Get("display_name").String());
  Node kind = n.Get("kind");
  auto k = ParseKind(kind.String(), kind.path());
  if (!k.ok() || *k == v1::DEVICE_KIND_UNSPECIFIED)
    kind.Fail("unknown device kind '" + kind.String() + "' (vehicle or handheld)");
  dev.set_kind(*k);
  if (n.Has("filter")) ParseFilter(n.Get("filter"), dev.mutable_filter());
  if (n.Has("rfid_reader")) {
    Node r = n.Get("rfid_reader");
    r.CheckKeys({"antenna", "shape", "radius", "width", "height", "measurement_covariance"});
    auto* p = dev.mutable_rfid_reader();
    if (r.Has("antenna")) {
      auto a = r.Get("antenna").Numbers(3);
      p->set_antenna_x(a[0]);
      p->set_antenna_y(a[1]);
      p->set_antenna_phi(a[2]);
    }
    if (r.Has("shape")) {
      Node s = r.Get("shape");
      const std::string v = s.String();
      if (v == "circle")
        p->set_shape(v1::DETECTION_SHAPE_CIRCLE);
      else if (v == "rectangle")
        p->set_shape(v1::DETECTION_SHAPE_RECTANGLE);
      else
        s.Fail("expected circle or rectangle, got '" + v + "'");
    }
    for (const char* f : {"radius", "width", "height"}) {
      if (!r.Has(f)) continue;
      Node v = r.Get(f);
      if (v.Number() <= 0) v.Fail("must be > 0");
      if (std::string_view(f) == "radius") p->set_radius(v.Number());
      if (std::string_view(f) == "width") p->set_width(v.Number());
      if (std::string_view(f) == "height") p->set_height(v.Number());
    }
    if (r.Has("measurement_covariance"))
      for (double v : r.Get("measurement_covariance").Numbers(4)) p->add_measurement_covariance(v);
  }
  if (n.Has("odometry_noise")) {
    Node o = n.Get("odometry_noise");
    o.CheckKeys({"alpha"});
    for (double v : o.Get("alpha").Numbers(12)) dev.mutable_odometry_noise()->add_alpha(v);
  }
  if (n.Has("imu_noise")) {
    Node m = n.Get("imu_noise");
    m.CheckKeys({"p_diag", "q_diag", "sigma0_diag", "nominal_dt"});
    auto* p = dev.mutable_imu_noise();
    if (m.Has("p_diag"))
      for (double v : m.Get("p_diag").Numbers(3)) p->add_p_diag(v);
    if (m.Has("q_diag"))
      for (double v : m.Get("q_diag").Numbers(5)) p->add_q_diag(v);
    if (m.Has("sigma0_diag"))
      for (double v : m.Get("sigma0_diag").Numbers(5)) p->add_sigma0_diag(v);
    if (m.Has("nominal_dt")) {
      Node v = m.Get("nominal_dt");
      if (v.Number() <= 0) v.Fail("must be > 0");
      p->set_nominal_dt(v.Number());
    }
  }
}

void ParseSite(const Node& n, ApplySite* s) {
  n.CheckKeys({"name", "tenant", "id", "display_name", "map", "devices"});
  s->line = n.line();
  if (n.Has("name")) {
    Node name = n.Get("name");
    Status st = ParseSiteName(name.String(), name.path(), &s->tenant, &s->id);
    if (!st.ok()) name.Fail("'" + name.String() + "' is not a site name (tenants/{tenant}/sites/{site})");
    if (n.Has("tenant") || n.Has("id")) n.Fail("give either name or tenant + id, not both");
    CheckId(name, s->tenant);
    CheckId(name, s->id);
  } else {
    Node t = n.Get("tenant"), id = n.Get("id");
    s->tenant = t.String();
    s->id = id.String();
    CheckId(t, s->tenant);
    CheckId(id, s->id);
  }
  if (n.Has("display_name")) s->site.set_display_name(n.Get("display_name").String());
  if (n.Has("map")) {
    s->has_map = true;
    ParseMap(n.Get("map"), &s->map, &s->radio_map_declared);
  }
  if (n.Has("devices")) {
    Node l = n.Get("devices");
    for (size_t i = 0; i < l.size(); ++i) {
      ApplyDevice d;
      ParseDevice(l.At(i), &d);
      for (const ApplyDevice& prev : s->devices)
        if (prev.id == d.id) l.At(i).Get("id").Fail("device '" + d.id + "' is listed twice");
      s->devices.push_back(std::move(d));
    }
  }
}

}  // namespace

StatusOr<ApplySpec> ParseApplyText(const std::string& text, const std::string& name) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(name + ":" + std::to_string(e.mark.line + 1) + ":" +
                                   std::to_string(e.mark.column + 1) + ": " + e.msg);
  }
  ApplySpec spec;
  try {
    Node r(root, "", &name);
    if (!root || root.IsNull()) return Status::InvalidArgument(name + ": empty file");
    r.CheckKeys({"tenants", "sites"});
    if (r.Has("tenants")) {
      Node l = r.Get("tenants");
      for (size_t i = 0; i < l.size(); ++i) {
        Node t = l.At(i);
        t.CheckKeys({"id", "display_name"});
        ApplyTenant at;
        Node id = t.Get("id");
        at.id = id.String();
        CheckId(id, at.id);
        at.line = t.line();
        if (t.Has("display_name")) at.tenant.set_display_name(t.Get("display_name").String());
        spec.tenants.push_back(std::move(at));
      }
    }
    if (r.Has("sites")) {
      Node l = r.Get("sites");
      for (size_t i = 0; i < l.size(); ++i) {
        ApplySite s;
        ParseSite(l.At(i), &s);
        spec.sites.push_back(std::move(s));
      }
    }
  } catch (const ParseError& e) {
    return Status::InvalidArgument(e.message);
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(name + ":" + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
  return spec;
}

StatusOr<ApplySpec> ParseApplyFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::NotFound(path + ": cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ParseApplyText(ss.str(), path);
}

Status Apply(const Connection* connp, const ApplySpec& spec, bool dry_run,
             std::vector<ApplyAction>* actions) {
  if (dry_run) {
    for (const ApplyTenant& t : spec.tenants) actions->push_back({"tenant", "tenants/" + t.id, "would apply", ""});
    for (const ApplySite& site : spec.sites) {
      actions->push_back({"site", site.name(), "would apply", site.has_map ? "with map" : ""});
      for (const ApplyDevice& d : site.devices)
        actions->push_back({"device", DeviceName(site.name(), d.id), "would apply", KindName(d.device.kind())});
    }
    return Status::Ok();
  }
  // Not bound before this check: `locctl apply --dry-run` passes no connection (a null
  // reference is undefined behaviour; found by tests/fuzz/apply_file_fuzzer under UBSan).
  if (!connp) return Status::InvalidArgument("apply: no connection");
  const Connection& conn = *connp;
  for (const ApplyTenant& t : spec.tenants) {
    const std::string name = "tenants/" + t.id;
    v1::GetTenantRequest get;
    get.set_name(name);
    v1::Tenant out;
    auto ctx = conn.NewContext(name, 30);
    grpc::Status s = conn.admin().GetTenant(ctx.get(), get, &out);
    if (s.ok()) {
      actions->push_back({"tenant", name, "unchanged", ""});
      continue;
    }
    if (s.error_code() != grpc::NOT_FOUND && s.error_code() != grpc::PERMISSION_DENIED)
      return RpcError("tenant " + name, s);
    v1::CreateTenantRequest req;
    req.set_tenant_id(t.id);
    *req.mutable_tenant() = t.tenant;
    auto ctx2 = conn.NewContext(name, 30);
    s = conn.admin().CreateTenant(ctx2.get(), req, &out);
    if (!s.ok() && s.error_code() != grpc::ALREADY_EXISTS) return RpcError("tenant " + name, s);
    actions->push_back({"tenant", name, s.ok() ? "created" : "unchanged", ""});
  }
  for (const ApplySite& site : spec.sites) {
    const std::string name = site.name();
    v1::CreateSiteRequest req;
    req.set_parent("tenants/" + site.tenant);
    req.set_site_id(site.id);
    *req.mutable_site() = site.site;
    if (site.has_map) {
      *req.mutable_map() = site.map;
      req.mutable_map()->set_name(name + "/map");
    }
    v1::Site out;
    auto ctx = conn.NewContext(name, 60);
    grpc::Status s = conn.admin().CreateSite(ctx.get(), req, &out);
    if (s.ok()) {
      actions->push_back({"site", name, "created",
                          site.has_map ? "map revision " + std::to_string(out.map_revision()) : ""});
    } else if (s.error_code() == grpc::ALREADY_EXISTS) {
      if (site.has_map) {
        v1::ReplaceSiteMapRequest mreq;
        *mreq.mutable_map() = site.map;
        mreq.mutable_map()->set_name(name + "/map");
        std::string kept;
        if (!site.radio_map_declared) {  // the file says nothing of it: the site keeps its radio map
          v1::GetSiteMapRequest greq;
          greq.set_name(name + "/map");
          v1::SiteMap current;
          auto gctx = conn.NewContext(name, 60);
          s = conn.admin().GetSiteMap(gctx.get(), greq, &current);
          if (!s.ok()) return RpcError("map " + name + "/map", s);
          if (current.has_radio_map()) {
            *mreq.mutable_map()->mutable_radio_map() = current.radio_map();
            kept = ", radio map kept (" + std::to_string(current.radio_map().nodes_size()) + " nodes)";
          }
        }
        v1::SiteMap mout;
        auto mctx = conn.NewContext(name, 60);
        s = conn.admin().ReplaceSiteMap(mctx.get(), mreq, &mout);
        if (!s.ok() && !kept.empty()) {  // say that the radio map in the error is the site's, not the file's
          Status st = RpcError("map " + name + "/map", s);
          return Status(st.code(), st.message() +
                                       " (the map kept the site's radio map: the file has no radio_map; "
                                       "`radio_map: none` drops it)");
        }
        if (!s.ok()) return RpcError("map " + name + "/map", s);
        actions->push_back({"map", name + "/map", "replaced",
                            "revision " + std::to_string(mout.revision()) + ", " +
                                std::to_string(mout.tag_count()) + " tags" + kept});
      } else {
        actions->push_back({"site", name, "unchanged", ""});
      }
    } else {
      return RpcError("site " + name, s);
    }
    for (const ApplyDevice& d : site.devices) {
      const std::string dname = DeviceName(name, d.id);
      v1::CreateDeviceRequest dreq;
      dreq.set_parent(name);
      dreq.set_device_id(d.id);
      *dreq.mutable_device() = d.device;
      v1::Device dout;
      auto dctx = conn.NewContext(name, 30);
      s = conn.admin().CreateDevice(dctx.get(), dreq, &dout);
      if (s.ok()) {
        actions->push_back({"device", dname, "created", dout.effective_filter()});
        continue;
      }
      if (s.error_code() != grpc::ALREADY_EXISTS) return RpcError("device " + dname, s);
      // Update only what the file sets, and only if it differs: an update of anything but
      // display_name rebuilds the device's estimator.
      v1::GetDeviceRequest greq;
      greq.set_name(dname);
      v1::Device current;
      auto gctx = conn.NewContext(name, 30);
      s = conn.admin().GetDevice(gctx.get(), greq, &current);
      if (!s.ok()) return RpcError("device " + dname, s);
      google::protobuf::util::MessageDifferencer diff;
      diff.set_scope(google::protobuf::util::MessageDifferencer::PARTIAL);
      if (diff.Compare(d.device, current)) {
        actions->push_back({"device", dname, "unchanged", current.effective_filter()});
        continue;
      }
      v1::UpdateDeviceRequest ureq;
      *ureq.mutable_device() = d.device;
      ureq.mutable_device()->set_name(dname);
      const v1::Device& dd = d.device;
      if (!dd.display_name().empty()) ureq.mutable_update_mask()->add_paths("display_name");
      ureq.mutable_update_mask()->add_paths("kind");
      if (dd.has_rfid_reader()) ureq.mutable_update_mask()->add_paths("rfid_reader");
      if (dd.has_odometry_noise()) ureq.mutable_update_mask()->add_paths("odometry_noise");
      if (dd.has_imu_noise()) ureq.mutable_update_mask()->add_paths("imu_noise");
      if (dd.has_filter()) ureq.mutable_update_mask()->add_paths("filter");
      auto uctx = conn.NewContext(name, 30);
      s = conn.admin().UpdateDevice(uctx.get(), ureq, &dout);
      if (!s.ok()) return RpcError("device " + dname, s);
      actions->push_back({"device", dname, "updated", dout.effective_filter()});
    }
  }
  return Status::Ok();
}

Status Prune(const Connection* connp, const ApplySpec& spec, bool dry_run, std::vector<ApplyAction>* actions) {
  if (!connp) return Status::InvalidArgument("apply --prune: no connection (pruning reads the server)");
  const Connection& conn = *connp;
  std::set<std::string> declared_sites;
  for (const ApplySite& site : spec.sites) declared_sites.insert(site.name());
  std::vector<std::pair<std::string, std::string>> doomed;  // (kind, name), in deletion order
  for (const ApplySite& site : spec.sites) {
    std::set<std::string> declared;
    for (const ApplyDevice& d : site.devices) declared.insert(DeviceName(site.name(), d.id));
    v1::ListDevicesRequest req;
    req.set_parent(site.name());
    req.set_page_size(1000);
    grpc::Status s = ForEachPage<v1::ListDevicesResponse>(
        req,
        [&](const v1::ListDevicesRequest& r, v1::ListDevicesResponse* resp) {
          auto ctx = conn.NewContext(site.name(), 30);
          return conn.admin().ListDevices(ctx.get(), r, resp);
        },
        [&](const v1::ListDevicesResponse& resp) {
          for (const auto& d : resp.devices())
            if (!declared.count(d.name())) doomed.push_back({"device", d.name()});
        });
    if (!s.ok()) return RpcError("prune: ListDevices " + site.name(), s);
  }
  for (const ApplyTenant& t : spec.tenants) {
    const std::string parent = "tenants/" + t.id;
    v1::ListSitesRequest req;
    req.set_parent(parent);
    req.set_page_size(1000);
    grpc::Status s = ForEachPage<v1::ListSitesResponse>(
        req,
        [&](const v1::ListSitesRequest& r, v1::ListSitesResponse* resp) {
          auto ctx = conn.NewContext(parent, 30);
          return conn.admin().ListSites(ctx.get(), r, resp);
        },
        [&](const v1::ListSitesResponse& resp) {
          for (const auto& site : resp.sites())
            if (!declared_sites.count(site.name())) doomed.push_back({"site", site.name()});
        });
    if (!s.ok()) return RpcError("prune: ListSites " + parent, s);
  }
  for (const auto& [kind, name] : doomed) {
    if (dry_run) {
      actions->push_back({kind, name, "would delete", "not in the file"});
      continue;
    }
    grpc::Status s;
    v1::DeleteResponse out;
    auto ctx = conn.NewContext(name, 60);
    if (kind == "device") {
      v1::DeleteDeviceRequest req;
      req.set_name(name);
      s = conn.admin().DeleteDevice(ctx.get(), req, &out);
    } else {
      v1::DeleteSiteRequest req;
      req.set_name(name);
      s = conn.admin().DeleteSite(ctx.get(), req, &out);
    }
    // Gone meanwhile (another client, or its site went first): what prune wanted.
    if (!s.ok() && s.error_code() != grpc::NOT_FOUND) return RpcError("prune: delete " + kind + " " + name, s);
    actions->push_back({kind, name, "deleted", "not in the file"});
  }
  return Status::Ok();
}

}  // namespace locd::client
