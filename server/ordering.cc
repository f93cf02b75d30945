#include "server/ordering.h"

#include <chrono>
#include <cstdio>
#include <ctime>

#include "core/events/events.h"

namespace locd::server {

std::string FormatEventTime(int64_t ns) {
  if (ns == OrderingState::kNever) return "-inf";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9f s", SecondsFromNanos(ns));
  return buf;
}

int64_t WallNowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string FormatUtc(int64_t ns) {
  const int64_t sec = ns >= 0 ? ns / 1'000'000'000 : -((-ns + 999'999'999) / 1'000'000'000);
  const int64_t ms = (ns - sec * 1'000'000'000) / 1'000'000;
  const std::time_t t = static_cast<std::time_t>(sec);
  std::tm tm{};
  if (gmtime_r(&t, &tm) == nullptr) return FormatEventTime(ns);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms));
  return buf;
}

Status OrderingPolicy::LateError(const std::string& what, int64_t t_ns) const {
  return Status::FailedPrecondition(what + ": time " + FormatEventTime(t_ns) +
                                    " is older than the device's reorder window allows (watermark " +
                                    FormatEventTime(s_.watermark_ns) + ", window " +
                                    std::to_string(window_ns_ / 1'000'000) + " ms)");
}

}  // namespace locd::server
