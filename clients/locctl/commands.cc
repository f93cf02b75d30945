// locctl verbs that query and administer: apply, get, list, watch, set-pose, history.
#include "clients/locctl/commands.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <numbers>
#include <sstream>

#include <nlohmann/json.hpp>

#include "clients/client/apply_file.h"
#include "clients/client/convert.h"
#include "clients/locctl/cli_util.h"
#include "core/calib/rssi_calibration.h"

namespace locd::locctl {

namespace v1 = locd::v1;
using client::Connection;

int Report(const Status& s) {
  if (s.ok()) return 0;
  std::cerr << "locctl: " << s.ToString() << "\n";
  return 1;
}

namespace {

void PrintPoseHeader(std::ostream& o) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-16s %-9s %-12s %9s %9s %8s %8s %-16s %-30s %8s\n", "DEVICE", "KIND",
                "STATUS", "X(m)", "Y(m)", "θ(deg)", "DEV(m)", "ZONES", "TIME", "SEQ");
  o << buf;
}

void PrintPoseRow(std::ostream& o, const v1::Pose& p) {
  char buf[512];
  const bool tracking = p.status() == v1::TRACK_STATUS_TRACKING;
  if (tracking)
    std::snprintf(buf, sizeof buf, "%-16s %-9s %-12s %9.3f %9.3f %8.1f %8.3f %-16s %-30s %8llu\n",
                  Short(p.device()).c_str(), client::KindName(p.kind()).c_str(),
                  client::StatusName(p.status()).c_str(), p.x(), p.y(), p.theta() * 180 / std::numbers::pi,
                  p.vda5050().deviation_range(), Zones(p).c_str(),
                  p.has_time() && p.time().seconds() > 0 ? client::FormatTimestamp(p.time()).c_str() : "-",
                  static_cast<unsigned long long>(p.seq()));
  else
    std::snprintf(buf, sizeof buf, "%-16s %-9s %-12s %9s %9s %8s %8s %-16s %-30s %8llu  %s\n",
                  Short(p.device()).c_str(), client::KindName(p.kind()).c_str(),
                  client::StatusName(p.status()).c_str(), "-", "-", "-", "-", "-",
                  p.has_time() && p.time().seconds() > 0 ? client::FormatTimestamp(p.time()).c_str() : "-",
                  static_cast<unsigned long long>(p.seq()), p.reason().c_str());
  o << buf;
}

StatusOr<v1::Pose> GetPose(const Connection& c, const GlobalFlags& g, const std::string& name) {
  v1::GetPoseRequest req;
  req.set_device(name);
  v1::Pose p;
  auto ctx = c.NewContext(name, g.timeout_s);
  LOCD_RETURN_IF_ERROR(Rpc("GetPose " + name, c.query().GetPose(ctx.get(), req, &p)));
  return p;
}

}  // namespace

int RunApply(const GlobalFlags& g, const ApplyFlags& f) {
  auto spec = client::ParseApplyFile(f.file);
  if (!spec.ok()) return Report(spec.status());
  std::vector<client::ApplyAction> actions;
  Status st;
  if (f.dry_run && !f.prune) {
    st = client::Apply(nullptr, *spec, true, &actions);
  } else {
    auto c = Connect(g);
    if (!c.ok()) return Report(c.status());
    st = client::Apply(c->get(), *spec, f.dry_run, &actions);
    // Pruning deletes; after an apply that failed half-way it would act on a server that does
    // not match the file yet, so it runs only after a complete apply.
    if (st.ok() && f.prune) st = client::Prune(c->get(), *spec, f.dry_run, &actions);
  }
  if (g.json) {
    std::cout << "{\"actions\":[";
    for (size_t i = 0; i < actions.size(); ++i) {
      const auto& a = actions[i];
      nlohmann::json j = {{"kind", a.kind}, {"name", a.name}, {"action", a.action}, {"detail", a.detail}};
      std::cout << (i ? "," : "") << j.dump();
    }
    std::cout << "],\"ok\":" << (st.ok() ? "true" : "false");
    if (!st.ok()) std::cout << ",\"error\":" << nlohmann::json(st.ToString()).dump();
    std::cout << "}\n";
  } else {
    for (const auto& a : actions)
      std::cout << a.kind << " " << a.name << " " << a.action << (a.detail.empty() ? "" : " (" + a.detail + ")") << "\n";
  }
  return Report(st);
}

int RunGet(const GlobalFlags& g, const GetFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  const std::string& name = f.name;
  const int seg = Segments(name);
  const bool is_device = seg == 6 && name.find("/devices/") != std::string::npos;
  if (is_device && !f.config && !f.stats) {
    auto p = GetPose(c, g, name);
    if (!p.ok()) return Report(p.status());
    if (g.json) {
      std::cout << client::ToJson(*p) << "\n";
    } else {
      PrintPoseHeader(std::cout);
      PrintPoseRow(std::cout, *p);
      if (p->covariance_size() == 9) {
        char buf[256];
        std::snprintf(buf, sizeof buf, "covariance (x,y,θ): [%.3g %.3g %.3g; %.3g %.3g %.3g; %.3g %.3g %.3g]\n",
                      p->covariance(0), p->covariance(1), p->covariance(2), p->covariance(3), p->covariance(4),
                      p->covariance(5), p->covariance(6), p->covariance(7), p->covariance(8));
        std::cout << buf;
      }
      std::cout << "filter: " << p->filter() << "  localization score: " << p->vda5050().localization_score()
                << (p->has_velocity() ? "  velocity: (" + std::to_string(p->vx()) + ", " + std::to_string(p->vy()) + ") m/s" : "")
                << "\n";
    }
    return 0;
  }
  if (is_device && f.stats) {
    v1::GetDeviceStatsRequest req;
    req.set_device(name);
    v1::DeviceStats s;
    auto ctx = c.NewContext(name, g.timeout_s);
    Status st = Rpc("GetDeviceStats " + name, c.query().GetDeviceStats(ctx.get(), req, &s));
    if (!st.ok()) return Report(st);
    if (g.json) {
      std::cout << client::ToJson(s) << "\n";
    } else {
      std::cout << "device:             " << s.device() << "\n"
                << "accepted_seq:       " << s.accepted_seq() << "\n"
                << "applied_seq:        " << s.applied_seq() << "\n"
                << "events_applied:     " << s.events_applied() << "\n"
                << "duplicates_dropped: " << s.duplicates_dropped() << "\n"
                << "rejected_late:      " << s.rejected_late() << "\n"
                << "rejected_invalid:   " << s.rejected_invalid() << "\n"
                << "rejected_by_filter: " << s.rejected_by_filter() << "\n"
                << "buffer_overflows:   " << s.buffer_overflows() << "\n"
                << "wifi_ignored:       " << s.wifi_readings_ignored() << " (readings of APs not in the map)\n"
                << "wifi_gated:         " << s.wifi_readings_gated() << " (readings the filter took as outliers)\n"
                << "buffered:           " << s.buffered() << "\n"
                << "history_size:       " << s.history_size() << "\n"
                << "estimator_bytes:    " << s.estimator_bytes() << "\n";
    }
    return 0;
  }
  google::protobuf::Message* out = nullptr;
  grpc::Status s;
  v1::Device dev;
  v1::Site site;
  v1::SiteMap map;
  v1::Tenant tenant;
  auto ctx = c.NewContext(name, g.timeout_s);
  if (is_device) {
    v1::GetDeviceRequest req;
    req.set_name(name);
    s = c.admin().GetDevice(ctx.get(), req, &dev);
    out = &dev;
  } else if (seg == 5 && name.size() > 4 && name.substr(name.size() - 4) == "/map") {
    v1::GetSiteMapRequest req;
    req.set_name(name);
    s = c.admin().GetSiteMap(ctx.get(), req, &map);
    out = &map;
  } else if (seg == 4) {
    v1::GetSiteRequest req;
    req.set_name(name);
    s = c.admin().GetSite(ctx.get(), req, &site);
    out = &site;
  } else if (seg == 2) {
    v1::GetTenantRequest req;
    req.set_name(name);
    s = c.admin().GetTenant(ctx.get(), req, &tenant);
    out = &tenant;
  } else {
    return Report(Status::InvalidArgument(
        "get: '" + name + "' is not a device, site, map or tenant name (e.g. tenants/t/sites/s/devices/d)"));
  }
  Status st = Rpc("get " + name, s);
  if (!st.ok()) return Report(st);
  if (g.json) {
    std::cout << client::ToJson(*out) << "\n";
  } else if (out == &map) {
    std::cout << "map " << map.name() << " revision " << map.revision() << ": " << map.tag_count() << " tags ("
              << map.tag_grids_size() << " grids, " << map.tags_size() << " explicit, " << map.removed_tags_size()
              << " removed), " << map.access_points_size() << " access points, " << map.storage_areas_size()
              << " storage areas, " << map.zones_size() << " zones\n";
    for (const auto& z : map.zones()) std::cout << "  zone " << z.id() << " (" << z.polygon_size() << " vertices)\n";
    if (map.has_radio_map()) {
      int64_t readings = 0;
      for (const auto& n : map.radio_map().nodes()) readings += n.readings_size();
      std::cout << "  radio map: " << map.radio_map().nodes_size() << " nodes, " << readings << " readings, "
                << map.radio_map().pitch() << " m grid\n";
    }
  } else {
    std::cout << out->DebugString();
  }
  return 0;
}

int RunList(const GlobalFlags& g, const ListFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  const int seg = Segments(f.parent);
  if (seg == 0 || seg == 2) {
    // Tenants, or the sites of a tenant.
    std::vector<std::string> rows;
    nlohmann::json arr = nlohmann::json::array();
    Status st;
    if (seg == 0) {
      st = Rpc("ListTenants", client::ForEachPage<v1::ListTenantsResponse>(
                                  v1::ListTenantsRequest(),
                                  [&](const v1::ListTenantsRequest& r, v1::ListTenantsResponse* resp) {
                                    auto ctx = c.NewContext(f.parent, g.timeout_s);
                                    return c.admin().ListTenants(ctx.get(), r, resp);
                                  },
                                  [&](const v1::ListTenantsResponse& resp) {
                                    for (const auto& t : resp.tenants()) {
                                      arr.push_back(nlohmann::json::parse(client::ToJson(t)));
                                      rows.push_back(t.name() + "  " + t.display_name());
                                    }
                                  }));
    } else {
      v1::ListSitesRequest req;
      req.set_parent(f.parent);
      st = Rpc("ListSites " + f.parent,
               client::ForEachPage<v1::ListSitesResponse>(
                   req,
                   [&](const v1::ListSitesRequest& r, v1::ListSitesResponse* resp) {
                     auto ctx = c.NewContext(f.parent, g.timeout_s);
                     return c.admin().ListSites(ctx.get(), r, resp);
                   },
                   [&](const v1::ListSitesResponse& resp) {
                     for (const auto& t : resp.sites()) {
                       arr.push_back(nlohmann::json::parse(client::ToJson(t)));
                       rows.push_back(t.name() + "  devices=" + std::to_string(t.device_count()) +
                                      "  map_revision=" + std::to_string(t.map_revision()) + "  " + t.display_name());
                     }
                   }));
    }
    if (!st.ok()) return Report(st);
    if (g.json)
      std::cout << nlohmann::json{{seg == 0 ? "tenants" : "sites", arr}}.dump() << "\n";
    else
      for (const auto& r : rows) std::cout << r << "\n";
    return 0;
  }
  if (seg != 4) return Report(Status::InvalidArgument("list: '" + f.parent + "' is not a tenant or site name"));
  auto kind = client::ParseKind(f.kind, "--kind");
  if (!kind.ok()) return Report(kind.status());
  if (f.devices) {
    nlohmann::json arr = nlohmann::json::array();
    std::vector<v1::Device> devs;
    v1::ListDevicesRequest req;
    req.set_parent(f.parent);
    req.set_kind(*kind);
    Status st = Rpc("ListDevices " + f.parent, client::ForEachPage<v1::ListDevicesResponse>(
                                                   req,
                                                   [&](const v1::ListDevicesRequest& r, v1::ListDevicesResponse* resp) {
                                                     auto ctx = c.NewContext(f.parent, g.timeout_s);
                                                     return c.admin().ListDevices(ctx.get(), r, resp);
                                                   },
                                                   [&](const v1::ListDevicesResponse& resp) {
                                                     for (const auto& d : resp.devices()) devs.push_back(d);
                                                   }));
    if (!st.ok()) return Report(st);
    if (g.json) {
      for (const auto& d : devs) arr.push_back(nlohmann::json::parse(client::ToJson(d)));
      std::cout << nlohmann::json{{"devices", arr}}.dump() << "\n";
    } else {
      for (const auto& d : devs)
        std::cout << d.name() << "  " << client::KindName(d.kind()) << "  " << d.effective_filter() << "  "
                  << d.display_name() << "\n";
    }
    return 0;
  }
  v1::ListPosesRequest req;
  req.set_site(f.parent);
  req.set_kind(*kind);
  req.set_zone(f.zone);
  if (!f.bbox.empty()) {
    double b[4];
    char extra;
    if (std::sscanf(f.bbox.c_str(), "%lf,%lf,%lf,%lf%c", &b[0], &b[1], &b[2], &b[3], &extra) != 4)
      return Report(Status::InvalidArgument("--bbox: expected xmin,ymin,xmax,ymax, got '" + f.bbox + "'"));
    req.mutable_bbox()->set_xmin(b[0]);
    req.mutable_bbox()->set_ymin(b[1]);
    req.mutable_bbox()->set_xmax(b[2]);
    req.mutable_bbox()->set_ymax(b[3]);
  }
  if (!f.status.empty()) {
    if (f.status == "initializing") req.set_status(v1::TRACK_STATUS_INITIALIZING);
    else if (f.status == "tracking") req.set_status(v1::TRACK_STATUS_TRACKING);
    else if (f.status == "diverged") req.set_status(v1::TRACK_STATUS_DIVERGED);
    else return Report(Status::InvalidArgument("--status: expected initializing, tracking or diverged, got '" + f.status + "'"));
  }
  if (!f.at.empty()) {
    auto t = client::ParseTime(f.at, "--at");
    if (!t.ok()) return Report(t.status());
    *req.mutable_time() = *t;
  }
  std::vector<v1::Pose> poses;
  int32_t missing = 0;
  Status st = Rpc("ListPoses " + f.parent, client::ForEachPage<v1::ListPosesResponse>(
                                               req,
                                               [&](const v1::ListPosesRequest& r, v1::ListPosesResponse* resp) {
                                                 auto ctx = c.NewContext(f.parent, g.timeout_s);
                                                 return c.query().ListPoses(ctx.get(), r, resp);
                                               },
                                               [&](const v1::ListPosesResponse& resp) {
                                                 for (const auto& p : resp.poses()) poses.push_back(p);
                                                 missing = resp.missing();
                                               }));
  if (!st.ok()) return Report(st);
  if (g.json) {
    std::cout << "{\"poses\":[";
    for (size_t i = 0; i < poses.size(); ++i) std::cout << (i ? "," : "") << client::ToJson(poses[i]);
    std::cout << "]";
    if (!f.at.empty()) std::cout << ",\"missing\":" << missing;
    std::cout << "}\n";
  } else {
    PrintPoseHeader(std::cout);
    for (const auto& p : poses) PrintPoseRow(std::cout, p);
    std::cout << poses.size() << " device(s)";
    if (!f.at.empty()) std::cout << "; " << missing << " without a pose at " << f.at;
    std::cout << "\n";
  }
  return 0;
}

int RunWatch(const GlobalFlags& g, const WatchFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  v1::WatchRequest req;
  req.set_site(f.site);
  for (const auto& d : f.devices) req.add_devices(d);
  for (const auto& z : f.zones) req.add_zones(z);
  req.set_max_rate_hz(f.max_rate_hz);
  req.set_zone_events_only(f.zone_events_only);
  req.set_send_initial(f.initial);
  auto ctx = c.NewContext(f.site, f.duration_s > 0 ? f.duration_s : 0);
  auto reader = c.watch().Watch(ctx.get(), req);
  const bool table = !g.json && !f.lines && isatty(STDOUT_FILENO);
  std::map<std::string, v1::Pose> latest;
  std::vector<std::string> recent_zone_events;
  auto last_draw = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  int64_t n = 0;
  uint64_t conflated = 0;
  v1::WatchResponse r;
  auto draw = [&] {
    std::cout << "\x1b[H\x1b[2J" << "watch " << f.site << "  (" << latest.size() << " devices, " << n
              << " updates, " << conflated << " conflated; Ctrl-C to stop)\n";
    PrintPoseHeader(std::cout);
    for (const auto& [_, p] : latest) PrintPoseRow(std::cout, p);
    if (!recent_zone_events.empty()) std::cout << "\nzone events:\n";
    for (const auto& e : recent_zone_events) std::cout << "  " << e << "\n";
    std::cout << std::flush;
  };
  while (reader->Read(&r)) {
    ++n;
    conflated = r.conflated_total();
    if (g.json) {
      std::cout << client::ToJson(r) << "\n" << std::flush;
    } else if (r.has_pose()) {
      if (table) {
        latest[r.pose().device()] = r.pose();
      } else {
        PrintPoseRow(std::cout, r.pose());
        std::cout << std::flush;
      }
    } else if (r.has_zone_event()) {
      const auto& z = r.zone_event();
      std::string line = client::FormatTimestamp(z.time()) + "  " + Short(z.device()) + " " +
                         (z.transition() == v1::ZoneEvent::TRANSITION_ENTER ? "entered" : "left") + " " + z.zone() +
                         " at (" + std::to_string(z.x()) + ", " + std::to_string(z.y()) + ")";
      if (table) {
        recent_zone_events.push_back(line);
        if (recent_zone_events.size() > 8) recent_zone_events.erase(recent_zone_events.begin());
      } else {
        std::cout << "zone " << line << "\n" << std::flush;
      }
    }
    if (table && std::chrono::steady_clock::now() - last_draw > std::chrono::milliseconds(200)) {
      draw();
      last_draw = std::chrono::steady_clock::now();
    }
    if (f.count > 0 && n >= f.count) {
      ctx->TryCancel();
      break;
    }
  }
  if (table) draw();
  grpc::Status s = reader->Finish();
  // The bound we asked for (count or duration) ends the stream: not an error.
  if ((f.count > 0 && n >= f.count) || (f.duration_s > 0 && s.error_code() == grpc::DEADLINE_EXCEEDED) ||
      s.error_code() == grpc::CANCELLED)
    return 0;
  return Report(Rpc("Watch " + f.site, s));
}

int RunSetPose(const GlobalFlags& g, const SetPoseFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  v1::SetPoseRequest req;
  req.set_device(f.device);
  req.set_x(f.x);
  req.set_y(f.y);
  req.set_theta(f.theta);
  if (!f.covariance.empty()) {
    if (f.covariance.size() != 9) return Report(Status::InvalidArgument("--covariance: expected 9 values"));
    for (double v : f.covariance) req.add_covariance(v);
  } else {
    const double d[3] = {f.sigma_xy * f.sigma_xy, f.sigma_xy * f.sigma_xy, f.sigma_theta * f.sigma_theta};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) req.add_covariance(i == j ? d[i] : 0.0);
  }
  if (!f.time.empty()) {
    auto t = client::ParseTime(f.time, "--time");
    if (!t.ok()) return Report(t.status());
    *req.mutable_time() = *t;
  }
  v1::Pose p;
  auto ctx = c.NewContext(f.device, g.timeout_s);
  Status st = Rpc("SetPose " + f.device, c.admin().SetPose(ctx.get(), req, &p));
  if (!st.ok()) return Report(st);
  if (g.json) {
    std::cout << client::ToJson(p) << "\n";
  } else {
    PrintPoseHeader(std::cout);
    PrintPoseRow(std::cout, p);
  }
  return 0;
}

int RunBackup(const GlobalFlags& g, const BackupFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  v1::BackupRequest req;
  req.set_directory(f.directory);
  v1::BackupResponse resp;
  auto ctx = c.NewContext("", g.timeout_s);
  Status st = Rpc("Backup " + f.directory, c.admin().Backup(ctx.get(), req, &resp));
  if (!st.ok()) return Report(st);
  if (g.json)
    std::cout << client::ToJson(resp) << "\n";
  else
    std::cout << "backup written to " << resp.directory() << " (" << resp.bytes() << " bytes, up to LSN "
              << resp.last_lsn() << "); restore: locd --data-dir " << resp.directory() << "\n";
  return 0;
}

int RunCalibrate(const GlobalFlags& g, const CalibrateFlags& f) {
  auto samples = ReadRssiSamplesFile(f.samples);
  if (!samples.ok()) return Report(samples.status());
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  v1::CalibrateRssiRequest req;
  req.set_site(f.site);
  req.set_apply(f.apply);
  req.set_radio_map_pitch(f.radio_map_pitch);
  for (const RssiSample& s : *samples) {
    auto* p = req.add_samples();
    p->set_x(s.pos.x());
    p->set_y(s.pos.y());
    p->set_ap_id(s.ap_id);
    p->set_rssi_dbm(s.rssi_dbm);
  }
  v1::CalibrateRssiResponse resp;
  auto ctx = c.NewContext(f.site, g.timeout_s);
  Status st = Rpc("CalibrateRssi " + f.site, c.admin().CalibrateRssi(ctx.get(), req, &resp));
  if (!st.ok()) return Report(st);
  // The stored map can be large (its radio map): only its name and revision are shown.
  v1::SiteMap stored;
  stored.set_name(resp.map().name());
  stored.set_revision(resp.map().revision());
  *stored.mutable_update_time() = resp.map().update_time();
  *resp.mutable_map() = stored;
  if (g.json) {
    std::cout << client::ToJson(resp) << "\n";
    return 0;
  }
  std::printf("%-20s %9s %6s %8s %8s %8s\n", "ACCESS POINT", "A (dBm)", "n", "R (dB2)", "SAMPLES", "RMS (dB)");
  for (const auto& a : resp.calibrations())
    std::printf("%-20s %9.2f %6.3f %8.2f %8d %8.2f\n", a.ap_id().c_str(), a.a_dbm(), a.n(), a.r_db2(), a.sample_count(),
                a.rms_residual_db());
  if (resp.has_radio_map())
    std::printf("radio map: %d nodes, %lld readings on a %g m grid (%lld samples of access points not in the map skipped)\n",
                resp.radio_map().node_count(), static_cast<long long>(resp.radio_map().reading_count()),
                resp.radio_map().pitch(), static_cast<long long>(resp.radio_map().skipped_samples()));
  if (f.apply)
    std::printf("stored in %s, revision %lld\n", stored.name().c_str(), static_cast<long long>(stored.revision()));
  else
    std::printf("not stored (give --apply to store it in the site's map)\n");
  return 0;
}

int RunHealth(const GlobalFlags& g, const HealthFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  grpc::health::v1::HealthCheckRequest req;
  req.set_service(f.service);
  grpc::health::v1::HealthCheckResponse resp;
  auto ctx = c.NewContext("", g.timeout_s);
  Status st = Rpc("Health/Check '" + f.service + "'", c.health().Check(ctx.get(), req, &resp));
  if (!st.ok()) return Report(st);
  const std::string status = grpc::health::v1::HealthCheckResponse::ServingStatus_Name(resp.status());
  if (g.json)
    std::cout << "{\"service\":\"" << f.service << "\",\"status\":\"" << status << "\"}\n";
  else
    std::cout << status << "\n";
  return resp.status() == grpc::health::v1::HealthCheckResponse::SERVING ? 0 : 1;
}

int RunHistory(const GlobalFlags& g, const HistoryFlags& f) {
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  if (!f.at.empty()) {
    if (!f.start.empty() || !f.end.empty())
      return Report(Status::InvalidArgument("history: --at excludes --start/--end"));
    auto t = client::ParseTime(f.at, "--at");
    if (!t.ok()) return Report(t.status());
    v1::GetPoseAtRequest req;
    req.set_device(f.device);
    *req.mutable_time() = *t;
    v1::Pose p;
    auto ctx = c.NewContext(f.device, g.timeout_s);
    Status st = Rpc("GetPoseAt " + f.device, c.query().GetPoseAt(ctx.get(), req, &p));
    if (!st.ok()) return Report(st);
    if (g.json) {
      std::cout << client::ToJson(p) << "\n";
    } else {
      PrintPoseHeader(std::cout);
      PrintPoseRow(std::cout, p);
    }
    return 0;
  }
  v1::GetTrajectoryRequest req;
  req.set_device(f.device);
  req.set_max_points(f.max_points);
  if (!f.start.empty()) {
    auto t = client::ParseTime(f.start, "--start");
    if (!t.ok()) return Report(t.status());
    *req.mutable_start_time() = *t;
  }
  if (!f.end.empty()) {
    auto t = client::ParseTime(f.end, "--end");
    if (!t.ok()) return Report(t.status());
    *req.mutable_end_time() = *t;
  }
  v1::Trajectory tr;
  auto ctx = c.NewContext(f.device, g.timeout_s);
  Status st = Rpc("GetTrajectory " + f.device, c.query().GetTrajectory(ctx.get(), req, &tr));
  if (!st.ok()) return Report(st);
  if (g.json) {
    std::cout << client::ToJson(tr) << "\n";
  } else {
    PrintPoseHeader(std::cout);
    for (const auto& p : tr.poses()) PrintPoseRow(std::cout, p);
    std::cout << tr.poses_size() << " pose(s)" << (tr.truncated() ? " (truncated)" : "");
    if (tr.has_oldest_time())
      std::cout << "; history " << client::FormatTimestamp(tr.oldest_time()) << " .. "
                << client::FormatTimestamp(tr.newest_time());
    std::cout << "\n";
  }
  return 0;
}

}  // namespace locd::locctl
