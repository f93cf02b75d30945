// Fuzzes the decoding of the durable store's event-log records (store.proto LogRecord), as
// recovery decodes the log tail (server/recovery.cc Recover, step 3), without the store:
// - a batch: every event through convert::EventFromProto, then Resolve() against the site's
//   map (what the device pipeline does with a replayed batch);
// - Install / Rebind: convert::DeviceSpecFromProto, the catalog's ValidateServerDeviceConfig and the
//   estimator factory over the map (what recovery builds for the device);
// A record that does not decode must give an error, never a crash.
//
// Properties beyond "no crash": DeviceSpecFromProto(DeviceSpecToProto(d)) == d for every spec
// that decodes (the round trip of proto/convert/convert.h); resolved indices lie in the map.
#include <string>

#include "core/events/events.h"
#include "core/filters/factory.h"
#include "locd/store/v1/store.pb.h"
#include "proto/convert/convert.h"
#include "server/catalog.h"
#include "tests/fuzz/fuzz_proto.h"
#include "tests/fuzz/fuzz_util.h"

namespace locd::fuzz {
namespace {

std::string SpecBytes(const DeviceSpec& s) {
  return BytesOf<v1::Device>([&](v1::Device* p) { convert::DeviceSpecToProto(s, p); });
}

void DecodeSpec(const v1::Device& proto, const std::shared_ptr<const SiteMap>& map) {
  auto spec = convert::DeviceSpecFromProto(proto);
  if (!spec.ok()) return;
  v1::Device again;
  convert::DeviceSpecToProto(*spec, &again);
  auto back = convert::DeviceSpecFromProto(again);
  FUZZ_CHECK(back.ok(), "re-encoded spec does not decode: " + back.status().ToString());
  FUZZ_CHECK(SpecBytes(*back) == SpecBytes(*spec), "spec round trip differs");
  if (!server::ValidateServerDeviceConfig(spec->config).ok()) return;
  if (spec->config.filter.particles > kMaxParticles) return;
  auto est = MakeEstimator(spec->config, map);
  if (est.ok()) FUZZ_CHECK(*est != nullptr, "null estimator");
}

void TestOne(const uint8_t* data, size_t size) {
  store::v1::LogRecord rec;
  if (!ParseInput(data, size, &rec)) return;
  const FuzzSite& fx = TheSite();
  const SiteMap& map = *fx.map;
  if (rec.has_batch()) {
    for (const auto& pe : rec.batch().events()) {
      int64_t t_ns = 0;
      auto ev = convert::EventFromProto(pe, &t_ns);
      if (!ev.ok()) continue;
      FUZZ_CHECK(ev->t == SecondsFromNanos(t_ns), "event time is not its nanoseconds");
      auto r = Resolve(*ev, map);
      if (r.ok()) CheckResolved(*r, map);
    }
  }
  for (const auto& c : rec.commands()) {
    switch (c.command_case()) {
      case store::v1::DeviceCommand::kInstall:
        DecodeSpec(c.install().spec(), fx.map);
        break;
      case store::v1::DeviceCommand::kRebind:
        DecodeSpec(c.rebind().spec(), fx.map);
        break;
      default:
        break;
    }
  }
}

}  // namespace
}  // namespace locd::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  locd::fuzz::TestOne(data, size);
  return 0;
}
