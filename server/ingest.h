// Ingest without gRPC: a batch of named core events in, a validated batch out, and the
// validated batch's record form for the event log (store.proto IngestRecord) and back.
//
// This is the one seam where a client's batch becomes a log record (docs/architecture.md
// "Durability"): the gRPC edge converts its messages to an IngestBatch, ValidateBatch checks
// it all or nothing against the site and the devices' published ordering state, the Engine
// appends the record to the log and only then hands the batch to the shards.
//
// Thread safety: free functions over values; ValidateBatch takes the site's lock briefly.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/common/status.h"
#include "core/events/events.h"
#include "core/map/site_map.h"

namespace locd::store::v1 {
class IngestRecord;
}

namespace locd::server {

class Device;
class Site;
class TenantUsage;

// One event as a device sent it: names, not map indices.
struct IngestEvent {
  std::string device;  // id within the site
  uint64_t seq = 0;
  int64_t t_ns = 0;  // device time, integer nanoseconds (ev.t == SecondsFromNanos(t_ns))
  Event ev;
  Status error;  // the event could not be decoded (the edge's conversion); ev is unset
};

struct IngestBatch {
  std::string site;  // tenants/t/sites/s (already parsed and authorized by the caller)
  uint64_t batch_id = 0;
  bool flush = false;
  std::vector<IngestEvent> events;
};

// One event that passed validation.
struct ValidatedEvent {
  uint32_t device = 0;  // index into ValidatedBatch::devices
  uint32_t index = 0;   // position in the client's batch
  uint64_t seq = 0;
  int64_t t_ns = 0;
  ResolvedEvent ev;  // resolved against ValidatedBatch::map
  Event raw;         // as sent (for the log record)
};

// A batch after validation: what the shards apply. Holds device pointers and map indices,
// so it is not itself a record; ToRecord() is.
struct ValidatedBatch {
  std::string site_name;
  uint64_t batch_id = 0;
  bool flush = false;
  std::shared_ptr<const SiteMap> map;  // the map the events were resolved against
  int64_t map_revision = 0;
  std::vector<std::shared_ptr<Device>> devices;  // distinct devices, in first-seen order
  std::vector<ValidatedEvent> events;            // client order, duplicates dropped
  uint32_t pre_duplicates = 0;                   // dropped by the seq pre-check
  std::shared_ptr<TenantUsage> usage;            // the site's tenant (quotas); may be null in tools
};

struct IngestLimits {
  size_t max_batch_events = 10000;
  int64_t reorder_window_ns = 50'000'000;
  // Device times further ahead of now_ns (the server's wall clock at receipt) are refused:
  // one event dated 2200 would make every later event late (--max-clock-skew). 0 = no clock
  // check (offline tools and benchmarks that replay recorded times).
  int64_t now_ns = 0;
  int64_t max_clock_skew_ns = 300'000'000'000;
  // A seq more than this ahead of the device's accepted seq is refused: one event with seq
  // 2^63 would make every later event a duplicate (--max-seq-gap).
  uint64_t max_seq_gap = 1'000'000;
};

// RESOURCE_EXHAUSTED for a batch of more than `max` events (the edge checks before decoding).
Status CheckBatchSize(size_t events, size_t max);

// Validates `b` against `site`: size, devices, every event through core Resolve(), device
// time within the clock skew, seq within the gap, and the ordering pre-check (OrderingPolicy
// on each device's published state). All or nothing: the
// first bad event fails the batch with a status naming "events[i] (device 'd', seq n)".
// Counts refusals on the devices' read-side counters.
StatusOr<std::shared_ptr<ValidatedBatch>> ValidateBatch(IngestBatch&& b, const Site& site,
                                                        const IngestLimits& limits);

// The log record of a validated batch (events as sent, in client order).
void ToRecord(const ValidatedBatch& b, store::v1::IngestRecord* out);

struct RejectedRecord {
  std::string device;  // id within the site
  uint64_t seq = 0;
  Status status;
};

struct DeviceAckRecord {
  std::string device;  // id within the site
  uint64_t accepted_seq = 0;
  uint64_t applied_seq = 0;
  uint32_t buffered = 0;
};

// The outcome of one batch, sent back as an IngestAck.
struct IngestResult {
  Status status;  // not OK: the batch was not taken (nothing logged, nothing applied)
  uint64_t batch_id = 0;
  std::vector<DeviceAckRecord> devices;  // sorted by device id
  uint32_t accepted = 0;
  uint32_t duplicates = 0;
  uint32_t rejected = 0;
  std::vector<RejectedRecord> rejected_list;  // at most kMaxRejectedListed
  static constexpr size_t kMaxRejectedListed = 100;
};

using IngestDone = std::function<void(IngestResult)>;

}  // namespace locd::server
