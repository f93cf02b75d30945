// OrderingPolicy: the one definition of how a device's events are deduplicated and ordered
// (docs/architecture.md "Ordering and late events"). The shard worker holds the authoritative
// instance in each DevicePipeline; ingest reactions run a copy of the state the worker last
// published to refuse a batch early (all or nothing) with the same decisions.
//
// Policy, with W = reorder window (ns):
//   latest    = the largest event time accepted so far
//   watermark = max(latest - W, time of SetPose), never decreasing (Reset clears it)
//   - seq <= accepted_seq    -> kDuplicate: dropped, counted, not an error
//   - t < watermark          -> kLate: rejected (FAILED_PRECONDITION), counted; the seq is
//                               consumed (never applied later)
//   - otherwise              -> kAccept: buffered; accepted_seq = seq
//   - buffered events with t <= watermark are applied in (t, seq) order
//   - a flush (idle, batch flag, SetPose, shutdown) raises the watermark to latest
//
// Thread safety: a value type; not thread-safe.
#pragma once

#include <algorithm>
#include <cstdint>
#include <limits>
#include <string>

#include "core/common/status.h"

namespace locd::server {

struct OrderingState {
  static constexpr int64_t kNever = std::numeric_limits<int64_t>::min();
  uint64_t accepted_seq = 0;
  int64_t latest_ns = kNever;
  int64_t watermark_ns = kNever;
};

class OrderingPolicy {
 public:
  enum class Verdict { kAccept, kDuplicate, kLate };
  static constexpr int64_t kNever = OrderingState::kNever;

  OrderingPolicy(int64_t window_ns, OrderingState state) : window_ns_(window_ns), s_(state) {}

  // What would happen to (seq, t_ns); does not change the state.
  Verdict Classify(uint64_t seq, int64_t t_ns) const {
    if (seq <= s_.accepted_seq) return Verdict::kDuplicate;
    if (t_ns < s_.watermark_ns) return Verdict::kLate;
    return Verdict::kAccept;
  }
  // Classifies and records the decision: the seq is consumed unless it was a duplicate;
  // an accepted event moves latest and the watermark.
  Verdict Offer(uint64_t seq, int64_t t_ns) {
    const Verdict v = Classify(seq, t_ns);
    if (v == Verdict::kDuplicate) return v;
    s_.accepted_seq = seq;
    if (v == Verdict::kAccept) {
      s_.latest_ns = std::max(s_.latest_ns, t_ns);
      s_.watermark_ns = std::max(s_.watermark_ns, s_.latest_ns - window_ns_);
    }
    return v;
  }
  // Every buffered event may be applied: the watermark reaches latest.
  void Flush() {
    if (s_.latest_ns != kNever) s_.watermark_ns = std::max(s_.watermark_ns, s_.latest_ns);
  }
  // A manual pose at t: nothing before t is accepted any more.
  void PoseAt(int64_t t_ns) {
    s_.latest_ns = std::max(s_.latest_ns, t_ns);
    s_.watermark_ns = std::max(s_.watermark_ns, t_ns);
  }
  // ResetDevice: times are forgotten, the sequence is kept.
  void ResetTimes() { s_.latest_ns = s_.watermark_ns = kNever; }
  // ResetDevice with reset_sequence: any seq >= 1 is new again.
  void ResetSequence() { s_.accepted_seq = 0; }

  // The FAILED_PRECONDITION of a late event, `what` naming it.
  Status LateError(const std::string& what, int64_t t_ns) const;

  const OrderingState& state() const { return s_; }
  int64_t window_ns() const { return window_ns_; }

 private:
  int64_t window_ns_;
  OrderingState s_;
};

// "12.000000001 s" (or "-inf" for kNever).
std::string FormatEventTime(int64_t ns);
// The server's wall clock, unix ns.
int64_t WallNowNs();
// "2026-12-15T09:10:11.123Z" (UTC) of a unix time in ns.
std::string FormatUtc(int64_t ns);

}  // namespace locd::server
