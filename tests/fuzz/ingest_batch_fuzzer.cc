// Fuzzes the ingest path from the wire to the log: EventBatch bytes -> the edge's conversion
// (convert::EventFromProto per event, as server/ingest_service.cc does) -> ValidateBatch
// (server/ingest.h) -> ToRecord -> LogRecord bytes -> the decoding recovery applies to a
// logged batch (server/recovery.cc: EventFromProto, then Resolve() in the device pipeline).
//
// Properties beyond "no crash": a validated event has seq >= 1, a known device and resolved
// indices inside the map; its log record decodes again to the same device, seq, nanosecond
// time and event, bit for bit (otherwise recovery would refuse to start, or replay differently).
#include <cmath>
#include <string>

#include "core/events/events.h"
#include "locd/store/v1/store.pb.h"
#include "locd/v1/ingest.pb.h"
#include "proto/convert/convert.h"
#include "server/catalog.h"
#include "server/ingest.h"
#include "tests/fuzz/fuzz_proto.h"
#include "tests/fuzz/fuzz_util.h"

namespace locd::fuzz {
namespace {

// The wire form of a core event: equal bytes iff equal events.
std::string WireBytes(const Event& e, int64_t t_ns, const std::string& device, uint64_t seq) {
  return BytesOf<v1::Event>([&](v1::Event* p) { convert::EventToProto(e, t_ns, device, seq, p); });
}

void TestOne(const uint8_t* data, size_t size) {
  v1::EventBatch pb;
  if (!ParseInput(data, size, &pb)) return;
  const FuzzSite& fx = TheSite();

  // The edge half (server/ingest_service.cc ValidateProtoBatch, minus names and keys).
  server::IngestBatch in;
  in.site = fx.site->name;
  in.batch_id = pb.batch_id();
  in.flush = pb.flush();
  in.events.resize(static_cast<size_t>(pb.events_size()));
  for (int i = 0; i < pb.events_size(); ++i) {
    server::IngestEvent& e = in.events[static_cast<size_t>(i)];
    e.device = pb.events(i).device();
    e.seq = pb.events(i).seq();
    auto ev = convert::EventFromProto(pb.events(i), &e.t_ns);
    if (ev.ok()) {
      FUZZ_CHECK(std::isfinite(ev->t) && ev->t >= 0, "time " + std::to_string(ev->t));
      e.ev = std::move(ev).value();
    } else {
      FUZZ_CHECK(ev.status().code() == StatusCode::kInvalidArgument, ev.status().ToString());
      e.error = ev.status();
    }
  }
  auto vb = server::ValidateBatch(std::move(in), *fx.site, server::IngestLimits{});
  if (!vb.ok()) {
    FUZZ_CHECK(!vb.status().message().empty(), "empty error message");
    return;
  }
  const server::ValidatedBatch& b = **vb;
  for (const auto& e : b.events) {
    FUZZ_CHECK(e.seq >= 1, "seq 0 validated");
    FUZZ_CHECK(e.device < b.devices.size(), "device index");
    FUZZ_CHECK(e.index < static_cast<uint32_t>(pb.events_size()), "event index");
    CheckResolved(e.ev, *b.map);
  }

  // What the log holds, and what recovery reads back.
  store::v1::LogRecord rec;
  server::ToRecord(b, rec.mutable_batch());
  store::v1::LogRecord back;
  FUZZ_CHECK(back.ParseFromString(rec.SerializeAsString()), "record does not parse");
  const auto& rb = back.batch();
  FUZZ_CHECK(rb.site() == fx.site->name && rb.events_size() == static_cast<int>(b.events.size()), "record shape");
  for (int i = 0; i < rb.events_size(); ++i) {
    const server::ValidatedEvent& ve = b.events[static_cast<size_t>(i)];
    const std::string& device = b.devices[ve.device]->id;
    int64_t t_ns = 0;
    auto ev = convert::EventFromProto(rb.events(i), &t_ns);
    FUZZ_CHECK(ev.ok(), "logged event " + std::to_string(i) + " does not decode: " + ev.status().ToString());
    FUZZ_CHECK(rb.events(i).device() == device && rb.events(i).seq() == ve.seq && t_ns == ve.t_ns,
               "logged event " + std::to_string(i) + ": device, seq or time changed");
    FUZZ_CHECK(WireBytes(*ev, t_ns, device, ve.seq) == WireBytes(ve.raw, ve.t_ns, device, ve.seq),
               "logged event " + std::to_string(i) + " differs from the validated one");
    auto resolved = Resolve(*ev, *b.map);
    FUZZ_CHECK(resolved.ok(), "logged event " + std::to_string(i) + " no longer resolves: " + resolved.status().ToString());
  }
}

}  // namespace
}  // namespace locd::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  locd::fuzz::TestOne(data, size);
  return 0;
}
