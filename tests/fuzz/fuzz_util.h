// Shared helpers of the libFuzzer targets (tests/fuzz/*_fuzzer.cc, docs/testing.md "Fuzzing").
//
// A target fails (libFuzzer saves the input as a crash) on a sanitizer report, an uncaught
// exception, or a FUZZ_CHECK: a property the code promises beyond "does not crash" (a record
// written by the daemon decodes again, a map finds its own tags, ...).
//
// Thread safety: the fixture functions build their objects once (function-local statics).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <string_view>

#include "core/events/events.h"
#include "core/map/site_map.h"

namespace locd::server {
class Site;
}

namespace locd::fuzz {

[[noreturn]] inline void Fail(const char* file, int line, const char* cond, const std::string& detail) {
  std::fprintf(stderr, "%s:%d: FUZZ_CHECK(%s) failed: %s\n", file, line, cond, detail.c_str());
  std::abort();
}

// Aborts with `detail` (a std::string expression, built only on failure) unless `cond`.
#define FUZZ_CHECK(cond, detail)                                            \
  do {                                                                      \
    if (!(cond)) ::locd::fuzz::Fail(__FILE__, __LINE__, #cond, (detail));   \
  } while (0)

inline std::string_view Text(const uint8_t* data, size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

// The bytes of the message that `fill(Message*)` writes. Protobuf's serialization of equal
// messages is equal in one process, so round trips are compared as bytes (bit for bit, -0 too).
template <class Message, class Fill>
std::string BytesOf(Fill fill) {
  Message m;
  fill(&m);
  return m.SerializeAsString();
}

// Checks that the indices of a resolved event lie inside `map`.
inline void CheckResolved(const ResolvedEvent& ev, const SiteMap& map) {
  if (const auto* r = std::get_if<RfidScan>(&ev.payload))
    for (TagIndex t : r->tags) FUZZ_CHECK(t < map.tags().size(), "tag index " + std::to_string(t));
  if (const auto* w = std::get_if<WifiScan>(&ev.payload))
    for (const auto& x : w->readings) FUZZ_CHECK(x.ap < map.access_points().size(), "ap index " + std::to_string(x.ap));
}

// Inputs whose cost is legitimately large are skipped, not fuzzed: maps of more tags than this
// (the per-tenant map quota is issue 7 section 4, not a parser bug) ...
inline constexpr int64_t kMaxTags = 2'000;
// ... and filters of more particles than this.
inline constexpr int kMaxParticles = 5'000;

// The number of tags `spec` asks for before overrides and removals (grids with rows or cols
// <= 0 count 0: Create refuses them).
inline int64_t TagsAskedFor(const SiteMapSpec& spec) {
  int64_t n = static_cast<int64_t>(spec.tags.size());
  for (const auto& g : spec.tag_grids)
    if (g.rows > 0 && g.cols > 0) n += static_cast<int64_t>(g.rows) * g.cols;
  return n;
}

// The site of the ingest and log-record targets, built once without a store: tenant "acme",
// site "dc" (tenants/acme/sites/dc) with an 11 x 11 tag grid (pitch 1 m, ids T<row>-<col>),
// access points ap1..ap3, and devices "agv-1" (vehicle) and "hh-1" (handheld) that have seen
// no event yet (ingest validation is then the same for every input).
struct FuzzSite {
  std::shared_ptr<const SiteMap> map;
  std::shared_ptr<server::Site> site;
};
const FuzzSite& TheSite();

}  // namespace locd::fuzz
