#include "server/ingest.h"

#include <unordered_map>

#include "core/common/text.h"
#include "locd/store/v1/store.pb.h"
#include "proto/convert/convert.h"
#include "server/catalog.h"
#include "server/device.h"
#include "server/ordering.h"

namespace locd::server {

Status CheckBatchSize(size_t events, size_t max) {
  if (events > max)
    return Status::ResourceExhausted("events: batch of " + std::to_string(events) + " events exceeds the limit of " +
                                     std::to_string(max) + " (--max-batch-events); split it");
  return Status::Ok();
}

StatusOr<std::shared_ptr<ValidatedBatch>> ValidateBatch(IngestBatch&& b, const Site& site,
                                                        const IngestLimits& limits) {
  LOCD_RETURN_IF_ERROR(CheckBatchSize(b.events.size(), limits.max_batch_events));
  const int64_t newest_allowed = limits.now_ns == 0 || limits.now_ns > INT64_MAX - limits.max_clock_skew_ns
                                     ? INT64_MAX
                                     : limits.now_ns + limits.max_clock_skew_ns;
  auto out = std::make_shared<ValidatedBatch>();
  out->site_name = site.name;
  out->usage = site.usage;
  out->batch_id = b.batch_id;
  out->flush = b.flush;

  // Distinct devices in first-seen order.
  std::vector<std::string> ids;
  std::unordered_map<std::string, uint32_t> index;
  std::vector<uint32_t> dev_of(b.events.size());
  for (size_t i = 0; i < b.events.size(); ++i) {
    const std::string& d = b.events[i].device;
    if (d.empty()) return Status::InvalidArgument("events[" + std::to_string(i) + "].device: required");
    auto [it, inserted] = index.emplace(d, static_cast<uint32_t>(ids.size()));
    if (inserted) ids.push_back(d);
    dev_of[i] = it->second;
  }
  MapInfo map;
  if (b.events.empty() && b.flush) {
    map = site.map();
    out->devices = site.Devices();
  } else {
    map = site.Lookup(ids, &out->devices);
    for (size_t k = 0; k < ids.size(); ++k) {
      if (out->devices[k]) continue;
      size_t first = 0;
      while (b.events[first].device != ids[k]) ++first;
      return Status::NotFound("events[" + std::to_string(first) + "].device: device '" + EscapeForMessage(ids[k]) +
                              "' not found in site '" + site.name + "'");
    }
  }
  out->map = map.map;
  out->map_revision = map.revision;

  // The worker's policy on the state each device last published.
  std::vector<OrderingPolicy> run;
  std::vector<std::shared_ptr<const std::string>> quarantined;
  run.reserve(out->devices.size());
  for (const auto& d : out->devices) {
    run.emplace_back(limits.reorder_window_ns, d->published_ordering());
    quarantined.push_back(d->quarantine());
  }

  out->events.reserve(b.events.size());
  for (size_t i = 0; i < b.events.size(); ++i) {
    IngestEvent& e = b.events[i];
    const uint32_t k = dev_of[i];
    // Built only on an error path (this loop runs for every event).
    auto field = [&] {
      return "events[" + std::to_string(i) + "] (device '" + EscapeForMessage(e.device) + "', seq " +
             std::to_string(e.seq) + ")";
    };
    Device& dev = *out->devices[k];
    if (e.seq == 0) {
      dev.refused_invalid.fetch_add(1, std::memory_order_relaxed);
      return Status::InvalidArgument(field() + ": seq: must be >= 1");
    }
    if (quarantined[k]) {
      dev.refused_invalid.fetch_add(1, std::memory_order_relaxed);
      return Status::FailedPrecondition(field() + ": the device is quarantined (" + *quarantined[k] +
                                        "); ResetDevice releases it");
    }
    OrderingPolicy& r = run[k];
    const uint64_t accepted = r.state().accepted_seq;
    if (e.seq > accepted && e.seq - accepted > limits.max_seq_gap) {
      dev.refused_invalid.fetch_add(1, std::memory_order_relaxed);
      return Status::InvalidArgument(field() + ": seq: jumps more than " + std::to_string(limits.max_seq_gap) +
                                     " (--max-seq-gap) past the device's accepted seq " + std::to_string(accepted) +
                                     "; a device that restarts its sequence is reset with ResetDevice");
    }
    if (r.Classify(e.seq, e.t_ns) == OrderingPolicy::Verdict::kDuplicate) {
      // A resent event: dropped without looking at it further.
      ++out->pre_duplicates;
      dev.pre_duplicates.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    if (!e.error.ok()) {
      dev.refused_invalid.fetch_add(1, std::memory_order_relaxed);
      return e.error.WithPrefix(field());
    }
    if (e.t_ns > newest_allowed) {
      dev.refused_invalid.fetch_add(1, std::memory_order_relaxed);
      return Status::InvalidArgument(field() + ": time: " + FormatUtc(e.t_ns) + " is more than " +
                                     FormatEventTime(limits.max_clock_skew_ns) +
                                     " (--max-clock-skew) ahead of the server clock (" + FormatUtc(limits.now_ns) + ")");
    }
    auto resolved = Resolve(e.ev, *map.map);
    if (!resolved.ok()) {
      dev.refused_invalid.fetch_add(1, std::memory_order_relaxed);
      return resolved.status().WithPrefix(field());
    }
    if (r.Offer(e.seq, e.t_ns) == OrderingPolicy::Verdict::kLate) {
      dev.refused_late.fetch_add(1, std::memory_order_relaxed);
      return r.LateError(field(), e.t_ns);
    }
    ValidatedEvent ve;
    ve.device = k;
    ve.index = static_cast<uint32_t>(i);
    ve.seq = e.seq;
    ve.t_ns = e.t_ns;
    ve.ev = std::move(resolved).value();
    ve.raw = std::move(e.ev);
    out->events.push_back(std::move(ve));
  }
  return out;
}

void ToRecord(const ValidatedBatch& b, store::v1::IngestRecord* out) {
  out->set_site(b.site_name);
  out->set_map_revision(b.map_revision);
  out->set_flush(b.flush);
  out->set_batch_id(b.batch_id);
  for (const auto& d : b.devices) out->add_devices(d->id);
  out->mutable_events()->Reserve(static_cast<int>(b.events.size()));
  for (const auto& e : b.events) {
    v1::Event* pe = out->add_events();
    // The exact device time (a double of seconds cannot hold every nanosecond of a unix time).
    convert::EventToProto(e.raw, e.t_ns, b.devices[e.device]->id, e.seq, pe);
  }
}

}  // namespace locd::server
