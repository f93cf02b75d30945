#include "server/ordering.h"

#include <cstdio>

#include "core/events/events.h"

namespace locd::server {

std::string FormatEventTime(int64_t ns) {
  if (ns == OrderingState::kNever) return "-inf";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9f s", SecondsFromNanos(ns));
  return buf;
}

Status OrderingPolicy::LateError(const std::string& what, int64_t t_ns) const {
  return Status::FailedPrecondition(what + ": time " + FormatEventTime(t_ns) +
                                    " is older than the device's reorder window allows (watermark " +
                                    FormatEventTime(s_.watermark_ns) + ", window " +
                                    std::to_string(window_ns_ / 1'000'000) + " ms)");
}

}  // namespace locd::server
