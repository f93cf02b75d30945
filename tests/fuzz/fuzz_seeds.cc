// fuzz_seeds DIR: writes the binary seed corpora of the proto-input fuzzers into
// DIR/ingest_batch, DIR/log_record and DIR/site_map (tests/fuzz/corpus in the repo), made from
// real inputs: batches of the four event kinds for the fixture's devices (tests/fuzz/fuzz_util.h),
// their log records as ValidateBatch + ToRecord make them, the device commands the engine logs,
// and the maps of the shipped scenarios and of deploy/examples/warehouse.yaml.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "clients/client/apply_file.h"
#include "core/sim/scenario.h"
#include "locd/store/v1/store.pb.h"
#include "locd/v1/ingest.pb.h"
#include "proto/convert/convert.h"
#include "server/catalog.h"
#include "server/ingest.h"
#include "tests/fuzz/fuzz_util.h"

namespace locd::fuzz {
namespace {

namespace fs = std::filesystem;

void Write(const fs::path& dir, const std::string& name, const google::protobuf::Message& m) {
  fs::create_directories(dir);
  std::ofstream out(dir / name, std::ios::binary | std::ios::trunc);
  out << m.SerializeAsString();
  if (!out) {
    std::fprintf(stderr, "fuzz_seeds: cannot write %s\n", (dir / name).c_str());
    std::exit(1);
  }
}

constexpr int64_t kT0 = 1'700'000'000'000'000'000;  // 2023-11-14, a unix time in ns

void Add(v1::EventBatch* b, const std::string& device, uint64_t seq, int64_t t_ns, EventPayload p) {
  Event e;
  e.t = SecondsFromNanos(t_ns);
  e.payload = std::move(p);
  convert::EventToProto(e, t_ns, device, seq, b->add_events());
}

std::vector<std::pair<std::string, v1::EventBatch>> Batches(const std::string& site) {
  std::vector<std::pair<std::string, v1::EventBatch>> out;
  auto batch = [&](const std::string& name) -> v1::EventBatch& {
    out.emplace_back(name, v1::EventBatch{});
    out.back().second.set_site(site);
    out.back().second.set_batch_id(out.size());
    return out.back().second;
  };
  {
    auto& b = batch("odometry");
    for (uint64_t s = 1; s <= 5; ++s) Add(&b, "agv-1", s, kT0 + static_cast<int64_t>(s) * 3'000'000, OdometryIncrement{0.0003, 0, 0.0001, 0});
  }
  {
    auto& b = batch("rfid");
    Add(&b, "agv-1", 1, kT0, RfidScanEvent{{"T3-4", "T3-5"}});
    Add(&b, "agv-1", 2, kT0 + 20'000'000, RfidScanEvent{});  // seen nothing
  }
  {
    auto& b = batch("imu_wifi");
    for (uint64_t s = 1; s <= 3; ++s) Add(&b, "hh-1", s, kT0 + static_cast<int64_t>(s) * 100'000'000, ImuIncrement{0.001, -0.0005, 0.0002});
    Add(&b, "hh-1", 4, kT0 + 400'000'000, WifiScanEvent{{{"ap1", -61.5}, {"ap2", -70}, {"ap3", -80.25}}});
  }
  {
    auto& b = batch("two_devices_flush");
    Add(&b, "agv-1", 1, 3'000'000, OdometryIncrement{0.01, 0.001, 0.002, 0.0001});
    Add(&b, "hh-1", 1, 4'000'000, ImuIncrement{0.01, 0, 0});
    Add(&b, "agv-1", 2, 23'000'000, RfidScanEvent{{"T10-10"}});
    b.set_flush(true);
  }
  {
    auto& b = batch("pose_fix");  // a docking station's fix with a heading, a marker's without
    PoseFix with;
    with.x = 1.5;
    with.y = 2.25;
    with.has_theta = true;
    with.theta = 0.5;
    with.cov = {0.0009, 0, 0, 0, 0.0009, 0, 0, 0, 0.0004};
    Add(&b, "agv-1", 1, kT0, with);
    PoseFix without;
    without.x = 1.6;
    without.y = 2.2;
    without.cov = {0.01, 0.002, 0, 0.002, 0.01, 0, 0, 0, 0};
    Add(&b, "hh-1", 1, kT0 + 1'000'000, without);
  }
  batch("flush_only").set_flush(true);
  {
    auto& b = batch("unknown_tag");  // refused: names a tag the map does not have
    Add(&b, "agv-1", 1, kT0, RfidScanEvent{{"T99-99"}});
  }
  return out;
}

store::v1::DeviceCommand* Command(store::v1::LogRecord* r, const std::string& device) {
  auto* c = r->add_commands();
  c->set_device(device);
  return c;
}

void LogRecords(const fs::path& dir, const std::vector<std::pair<std::string, v1::EventBatch>>& batches) {
  const FuzzSite& fx = TheSite();
  for (const auto& [name, pb] : batches) {
    server::IngestBatch in;
    in.site = fx.site->name;
    in.batch_id = pb.batch_id();
    in.flush = pb.flush();
    for (const auto& pe : pb.events()) {
      server::IngestEvent e;
      e.device = pe.device();
      e.seq = pe.seq();
      auto ev = convert::EventFromProto(pe, &e.t_ns);
      if (ev.ok()) e.ev = *ev; else e.error = ev.status();
      in.events.push_back(std::move(e));
    }
    auto vb = server::ValidateBatch(std::move(in), *fx.site, server::IngestLimits{});
    if (!vb.ok()) continue;
    store::v1::LogRecord rec;
    rec.set_server_ns(kT0);
    server::ToRecord(**vb, rec.mutable_batch());
    Write(dir, "batch_" + name + ".pb", rec);
  }
  const std::string agv = fx.site->name + "/devices/agv-1", hh = fx.site->name + "/devices/hh-1";
  struct Spec {
    std::string file, device, filter;
    DeviceKind kind;
  };
  for (const Spec& s : {Spec{"install_cekf", agv, "cekf", DeviceKind::kVehicle},
                        Spec{"install_pf", agv, "pf:200", DeviceKind::kVehicle},
                        Spec{"install_ekf_wifi", hh, "ekf_wifi", DeviceKind::kHandheld}}) {
    DeviceSpec spec;
    spec.kind = s.kind;
    if (!ParseFilterSpec(s.filter, &spec.config.filter).ok()) std::exit(1);
    store::v1::LogRecord rec;
    rec.set_server_ns(kT0);
    auto* in = Command(&rec, s.device)->mutable_install();
    convert::DeviceSpecToProto(spec, in->mutable_spec());
    in->set_map_revision(1);
    Write(dir, s.file + ".pb", rec);
    store::v1::LogRecord rb;
    auto* re = Command(&rb, s.device)->mutable_rebind();
    convert::DeviceSpecToProto(spec, re->mutable_spec());
    re->set_map_revision(2);
    re->set_keep_pose(true);
    Write(dir, "rebind" + s.file.substr(7) + ".pb", rb);  // install_X -> rebind_X
  }
  store::v1::LogRecord cmds;
  cmds.set_server_ns(kT0);
  auto* sp = Command(&cmds, agv)->mutable_set_pose();
  sp->set_has_time(true);
  sp->set_t_ns(kT0);
  for (double v : {1.5, 2.5, 0.3}) sp->add_pose(v);
  for (double v : {0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001}) sp->add_cov(v);
  Command(&cmds, agv)->mutable_reset();
  Command(&cmds, hh)->mutable_flush();
  Command(&cmds, hh)->mutable_remove();
  Write(dir, "commands.pb", cmds);
  store::v1::LogRecord all;
  all.set_server_ns(kT0);
  all.mutable_flush_all();
  Write(dir, "flush_all.pb", all);
}

void SiteMaps(const fs::path& dir) {
  v1::SiteMap m;
  convert::SiteMapSpecToProto(TheSite().map->spec(), &m);
  Write(dir, "fixture.pb", m);
  {
    // The fixture's map with a 3 x 3 radio map (pitch 5 m): some nodes lack an AP (its path-loss
    // model fills in), one reading from a single scan (variance 0).
    SiteMapSpec spec = TheSite().map->spec();
    RadioMapSpec rm;
    rm.pitch = 5;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) {
        RadioMapNode node{Vec2(5.0 * a, 5.0 * b), {}};
        for (const AccessPoint& ap : spec.access_points) {
          if ((a + b + node.readings.size()) % 4 == 3) continue;
          const double d = std::max(1.0, (node.pos - ap.pos).norm());
          node.readings.push_back({ap.id, -40 - 30 * std::log10(d) + a - b, a == 1 && b == 1 ? 0.0 : 4.0 + a, a == 1 && b == 1 ? 1 : 6});
        }
        rm.nodes.push_back(std::move(node));
      }
    spec.radio_map = std::move(rm);
    v1::SiteMap p;
    convert::SiteMapSpecToProto(spec, &p);
    Write(dir, "radio_map.pb", p);
  }
  const fs::path src(LOCD_SOURCE_DIR);
  for (const char* name : {"paper1_reader2", "paper2_warehouse", "labyrinth_rfid"}) {
    auto s = sim::LoadScenarioFile((src / "tests/scenarios" / (std::string(name) + ".json")).string());
    if (!s.ok()) {
      std::fprintf(stderr, "fuzz_seeds: %s\n", s.status().ToString().c_str());
      std::exit(1);
    }
    v1::SiteMap p;
    convert::SiteMapSpecToProto(s->map, &p);
    Write(dir, std::string(name) + ".pb", p);
  }
  auto apply = client::ParseApplyFile((src / "deploy/examples/warehouse.yaml").string());
  if (!apply.ok() || apply->sites.empty() || !apply->sites[0].has_map) {
    std::fprintf(stderr, "fuzz_seeds: deploy/examples/warehouse.yaml: %s\n", apply.status().ToString().c_str());
    std::exit(1);
  }
  Write(dir, "warehouse_yaml.pb", apply->sites[0].map);
}

}  // namespace
}  // namespace locd::fuzz

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: fuzz_seeds CORPUS_DIR\n");
    return 2;
  }
  const std::filesystem::path dir(argv[1]);
  const auto batches = locd::fuzz::Batches(locd::fuzz::TheSite().site->name);
  for (const auto& [name, b] : batches) locd::fuzz::Write(dir / "ingest_batch", name + ".pb", b);
  locd::fuzz::LogRecords(dir / "log_record", batches);
  locd::fuzz::SiteMaps(dir / "site_map");
  return 0;
}
