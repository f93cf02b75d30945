// locctl verbs that remove and observe: delete, top.
#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <numbers>
#include <thread>

#include <nlohmann/json.hpp>

#include "clients/client/convert.h"
#include "clients/locctl/cli_util.h"
#include "clients/locctl/commands.h"
#include "proto/convert/convert.h"

namespace locd::locctl {

namespace v1 = locd::v1;
using client::Connection;

namespace {

enum class Kind { kTenant, kSite, kDevice, kApiKey, kUnknown };

Kind KindOf(const std::string& name) {
  const int seg = Segments(name);
  if (name.rfind("tenants/", 0) != 0) return Kind::kUnknown;
  if (seg == 2) return Kind::kTenant;
  if (seg == 4 && name.find("/sites/") != std::string::npos) return Kind::kSite;
  if (seg == 4 && name.find("/apiKeys/") != std::string::npos) return Kind::kApiKey;
  if (seg == 6 && name.find("/sites/") != std::string::npos && name.find("/devices/") != std::string::npos)
    return Kind::kDevice;
  return Kind::kUnknown;
}

// What deleting a tenant or a site takes with it, e.g. "its 2 sites and 14 devices".
StatusOr<std::string> WhatItTakes(const Connection& c, const GlobalFlags& g, const std::string& name, Kind kind) {
  if (kind == Kind::kSite) {
    v1::GetSiteRequest req;
    req.set_name(name);
    v1::Site site;
    auto ctx = c.NewContext(name, g.timeout_s);
    LOCD_RETURN_IF_ERROR(Rpc("GetSite " + name, c.admin().GetSite(ctx.get(), req, &site)));
    return "its " + std::to_string(site.device_count()) + " device(s), their history and open streams";
  }
  uint64_t sites = 0, devices = 0;
  v1::ListSitesRequest req;
  req.set_parent(name);
  req.set_page_size(1000);
  LOCD_RETURN_IF_ERROR(Rpc("ListSites " + name, client::ForEachPage<v1::ListSitesResponse>(
                                                    req,
                                                    [&](const v1::ListSitesRequest& r, v1::ListSitesResponse* resp) {
                                                      auto ctx = c.NewContext(name, g.timeout_s);
                                                      return c.admin().ListSites(ctx.get(), r, resp);
                                                    },
                                                    [&](const v1::ListSitesResponse& resp) {
                                                      for (const auto& s : resp.sites()) {
                                                        ++sites;
                                                        devices += s.device_count();
                                                      }
                                                    })));
  return "its " + std::to_string(sites) + " site(s), " + std::to_string(devices) + " device(s) and all its API keys";
}

Status DeleteOne(const Connection& c, const GlobalFlags& g, const std::string& name, Kind kind) {
  v1::DeleteResponse out;
  auto ctx = c.NewContext(name, g.timeout_s);
  switch (kind) {
    case Kind::kTenant: {
      v1::DeleteTenantRequest req;
      req.set_name(name);
      return Rpc("DeleteTenant " + name, c.admin().DeleteTenant(ctx.get(), req, &out));
    }
    case Kind::kSite: {
      v1::DeleteSiteRequest req;
      req.set_name(name);
      return Rpc("DeleteSite " + name, c.admin().DeleteSite(ctx.get(), req, &out));
    }
    case Kind::kDevice: {
      v1::DeleteDeviceRequest req;
      req.set_name(name);
      return Rpc("DeleteDevice " + name, c.admin().DeleteDevice(ctx.get(), req, &out));
    }
    case Kind::kApiKey: {
      v1::DeleteApiKeyRequest req;
      req.set_name(name);
      return Rpc("DeleteApiKey " + name, c.admin().DeleteApiKey(ctx.get(), req, &out));
    }
    case Kind::kUnknown: break;
  }
  return Status::InvalidArgument("delete: '" + name + "' is not a resource name");
}

}  // namespace

int RunDelete(const GlobalFlags& g, const DeleteFlags& f) {
  // Every name is checked before anything is deleted: a typo in the third name must not leave
  // the first two deleted and the command failed.
  std::vector<Kind> kinds;
  for (const auto& n : f.names) {
    kinds.push_back(KindOf(n));
    if (kinds.back() == Kind::kUnknown)
      return Report(Status::InvalidArgument(
          "delete: '" + n +
          "' is not a tenant, site, device or API key name (tenants/t, tenants/t/sites/s, "
          "tenants/t/sites/s/devices/d, tenants/t/apiKeys/k)"));
  }
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  nlohmann::json deleted = nlohmann::json::array();
  for (size_t i = 0; i < f.names.size(); ++i) {
    const std::string& name = f.names[i];
    if ((kinds[i] == Kind::kTenant || kinds[i] == Kind::kSite) && !f.yes) {
      auto takes = WhatItTakes(c, g, name, kinds[i]);
      if (!takes.ok()) return Report(takes.status());
      const std::string what = "deleting " + name + " also deletes " + *takes;
      if (isatty(STDIN_FILENO) && isatty(STDERR_FILENO) && !g.json) {
        std::cerr << what << ". Type 'yes' to delete: " << std::flush;
        std::string answer;
        std::getline(std::cin, answer);
        if (answer != "yes") {
          std::cerr << "locctl: not deleted\n";
          return 1;
        }
      } else {
        return Report(Status::FailedPrecondition(what + "; nothing was deleted: pass --yes to confirm"));
      }
    }
    Status st = DeleteOne(c, g, name, kinds[i]);
    if (!st.ok()) {
      if (g.json) std::cout << nlohmann::json{{"deleted", deleted}, {"error", st.ToString()}}.dump() << "\n";
      return Report(st);
    }
    deleted.push_back(name);
    if (!g.json) std::cout << "deleted " << name << "\n";
  }
  if (g.json) std::cout << nlohmann::json{{"deleted", deleted}}.dump() << "\n";
  return 0;
}

namespace {

struct TopRow {
  v1::Pose pose;
  double rate = -1;  // applied events per second since the previous refresh (-1: first refresh)
  double age_s = -1;  // since the server updated the estimate
};

int TerminalRows() {
  winsize w{};
  if (ioctl(STDOUT_FILENO, TIOCGWINSZ, &w) == 0 && w.ws_row > 0) return w.ws_row;
  return 0;
}

}  // namespace

int RunTop(const GlobalFlags& g, const TopFlags& f) {
  static const char* kSorts[] = {"name", "rate", "age", "dev", "status"};
  if (std::find(std::begin(kSorts), std::end(kSorts), f.sort) == std::end(kSorts))
    return Report(Status::InvalidArgument("--sort: expected name, rate, age, dev or status, got '" + f.sort + "'"));
  if (!(f.interval_s >= 0.05 && f.interval_s <= 3600))
    return Report(Status::InvalidArgument("--interval: must be in [0.05, 3600] s"));
  auto cc = Connect(g);
  if (!cc.ok()) return Report(cc.status());
  const Connection& c = **cc;
  const bool terminal = !g.json && isatty(STDOUT_FILENO);
  std::map<std::string, std::pair<uint64_t, std::chrono::steady_clock::time_point>> prev;  // device -> (seq, when)
  for (int64_t n = 0; f.count <= 0 || n < f.count; ++n) {
    if (n > 0) std::this_thread::sleep_for(std::chrono::duration<double>(f.interval_s));
    std::vector<TopRow> rows;
    v1::ListPosesRequest req;
    req.set_site(f.site);
    req.set_page_size(1000);
    Status st = Rpc("ListPoses " + f.site, client::ForEachPage<v1::ListPosesResponse>(
                                               req,
                                               [&](const v1::ListPosesRequest& r, v1::ListPosesResponse* resp) {
                                                 auto ctx = c.NewContext(f.site, g.timeout_s);
                                                 return c.query().ListPoses(ctx.get(), r, resp);
                                               },
                                               [&](const v1::ListPosesResponse& resp) {
                                                 for (const auto& p : resp.poses()) rows.push_back({p});
                                               }));
    if (!st.ok()) return Report(st);
    const auto now = std::chrono::steady_clock::now();
    const int64_t now_unix_ns = client::NowNanos();
    std::map<std::string, int> by_status;
    double total_rate = 0;
    bool have_rate = false;
    for (TopRow& r : rows) {
      const auto& p = r.pose;
      ++by_status[client::StatusName(p.status())];
      if (p.has_update_time() && p.update_time().seconds() > 0)
        r.age_s = std::max(0.0, static_cast<double>(now_unix_ns - convert::TimestampNanos(p.update_time())) * 1e-9);
      auto it = prev.find(p.device());
      if (it != prev.end()) {
        const double dt = std::chrono::duration<double>(now - it->second.second).count();
        if (dt > 0) r.rate = static_cast<double>(p.seq() >= it->second.first ? p.seq() - it->second.first : 0) / dt;
        total_rate += std::max(0.0, r.rate);
        have_rate = true;
      }
    }
    prev.clear();
    for (const TopRow& r : rows) prev[r.pose.device()] = {r.pose.seq(), now};
    auto dev = [](const TopRow& r) {
      return r.pose.status() == v1::TRACK_STATUS_TRACKING ? r.pose.vda5050().deviation_range() : -1.0;
    };
    std::stable_sort(rows.begin(), rows.end(), [&](const TopRow& a, const TopRow& b) {
      if (f.sort == "rate") return a.rate > b.rate;
      if (f.sort == "age") return a.age_s > b.age_s;
      if (f.sort == "dev") return dev(a) > dev(b);
      if (f.sort == "status") return a.pose.status() > b.pose.status();
      return a.pose.device() < b.pose.device();
    });
    if (g.json) {
      nlohmann::ordered_json j;
      j["site"] = f.site;
      j["refresh"] = n + 1;
      j["devices"] = rows.size();
      j["by_status"] = by_status;
      j["events_per_s"] = have_rate ? nlohmann::json(total_rate) : nlohmann::json(nullptr);
      nlohmann::ordered_json arr = nlohmann::ordered_json::array();
      for (const TopRow& r : rows) {
        const auto& p = r.pose;
        nlohmann::ordered_json o;
        o["device"] = Short(p.device());
        o["status"] = client::StatusName(p.status());
        o["x"] = p.x();
        o["y"] = p.y();
        o["theta"] = p.theta();
        o["deviation_range"] = p.vda5050().deviation_range();
        o["seq"] = p.seq();
        o["events_per_s"] = r.rate >= 0 ? nlohmann::json(r.rate) : nlohmann::json(nullptr);
        o["age_s"] = r.age_s >= 0 ? nlohmann::json(r.age_s) : nlohmann::json(nullptr);
        o["zones"] = p.zones();
        arr.push_back(o);
      }
      j["rows"] = arr;
      std::cout << j.dump() << "\n" << std::flush;
      continue;
    }
    std::string out;
    if (terminal) out += "\x1b[H\x1b[2J";
    char buf[512];
    std::string statuses;
    for (const auto& [s, k] : by_status) statuses += (statuses.empty() ? "" : ", ") + std::to_string(k) + " " + s;
    std::snprintf(buf, sizeof buf, "top %s  %zu devices (%s)  %s events/s applied  refresh %.1f s%s\n", f.site.c_str(),
                  rows.size(), statuses.empty() ? "none" : statuses.c_str(),
                  have_rate ? std::to_string(static_cast<long long>(std::lround(total_rate))).c_str() : "-",
                  f.interval_s, terminal ? "  (Ctrl-C to stop)" : "");
    out += buf;
    std::snprintf(buf, sizeof buf, "%-16s %-12s %9s %9s %7s %8s %9s %7s  %s\n", "DEVICE", "STATUS", "X(m)", "Y(m)",
                  "θ(deg)", "DEV(m)", "EV/S", "AGE(s)", "ZONES");
    out += buf;
    size_t limit = rows.size();
    const int term_rows = terminal ? TerminalRows() : 0;
    if (f.rows > 0) limit = std::min<size_t>(limit, static_cast<size_t>(f.rows));
    else if (term_rows > 3) limit = std::min<size_t>(limit, static_cast<size_t>(term_rows - 3));
    for (size_t i = 0; i < limit; ++i) {
      const TopRow& r = rows[i];
      const auto& p = r.pose;
      const bool tracking = p.status() == v1::TRACK_STATUS_TRACKING;
      char rate[32] = "-", age[32] = "-", x[32] = "-", y[32] = "-", th[32] = "-", dv[32] = "-";
      if (r.rate >= 0) std::snprintf(rate, sizeof rate, "%.1f", r.rate);
      if (r.age_s >= 0) std::snprintf(age, sizeof age, "%.2f", r.age_s);
      if (tracking) {
        std::snprintf(x, sizeof x, "%.3f", p.x());
        std::snprintf(y, sizeof y, "%.3f", p.y());
        std::snprintf(th, sizeof th, "%.1f", p.theta() * 180 / std::numbers::pi);
        std::snprintf(dv, sizeof dv, "%.3f", p.vda5050().deviation_range());
      }
      std::snprintf(buf, sizeof buf, "%-16s %-12s %9s %9s %7s %8s %9s %7s  %s\n", Short(p.device()).c_str(),
                    client::StatusName(p.status()).c_str(), x, y, th, dv, rate, age, Zones(p).c_str());
      out += buf;
    }
    if (limit < rows.size()) out += "... " + std::to_string(rows.size() - limit) + " more (--rows N, --sort)\n";
    if (!terminal) out += "\n";
    std::cout << out << std::flush;
  }
  return 0;
}

}  // namespace locd::locctl
