// Field codecs shared by the filters' state snapshots (Estimator::SaveState / LoadState):
// validated reads on top of ByteReader. Every Read* returns true and stores the value iff
// it was read and is valid; otherwise it fails the reader (the message names `what`) and
// leaves the output unchanged.
//
// Thread safety: free functions without state.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/common/byte_io.h"
#include "core/filters/estimator.h"

namespace locd {

// A finite double.
inline bool ReadFinite(ByteReader& r, double* v, std::string_view what) {
  double x;
  if (!r.F64(&x)) return false;
  if (!std::isfinite(x)) return r.Fail(std::string(what) + ": not finite");
  *v = x;
  return true;
}

// A fixed-size matrix with finite entries.
template <typename Derived>
bool ReadFinite(ByteReader& r, Eigen::PlainObjectBase<Derived>* m, std::string_view what) {
  typename Derived::PlainObject x;
  if (!r.Mat(&x)) return false;
  if (!x.allFinite()) return r.Fail(std::string(what) + ": not finite");
  *m = x;
  return true;
}

// A time: finite, or -infinity for "never".
inline bool ReadTime(ByteReader& r, double* t, std::string_view what) {
  double x;
  if (!r.F64(&x)) return false;
  if (!std::isfinite(x) && x != -std::numeric_limits<double>::infinity())
    return r.Fail(std::string(what) + ": not a time (" + std::to_string(x) + ")");
  *t = x;
  return true;
}

// A non-negative counter (statistics), as i64.
inline bool ReadCounter(ByteReader& r, int64_t* v, std::string_view what) {
  int64_t x;
  if (!r.I64(&x)) return false;
  if (x < 0) return r.Fail(std::string(what) + ": negative");
  *v = x;
  return true;
}

// An int in [0, max], as u32.
inline bool ReadSmallInt(ByteReader& r, int max, int* v, std::string_view what) {
  uint32_t x;
  if (!r.U32(&x)) return false;
  if (x > static_cast<uint32_t>(max))
    return r.Fail(std::string(what) + ": " + std::to_string(x) + " exceeds " + std::to_string(max));
  *v = static_cast<int>(x);
  return true;
}

// An index into a table of n entries (tags, access points), as u32.
inline bool ReadIndex(ByteReader& r, size_t n, uint32_t* i, std::string_view what) {
  uint32_t x;
  if (!r.U32(&x)) return false;
  if (x >= n)
    return r.Fail(std::string(what) + ": index " + std::to_string(x) + " out of range (map has " +
                  std::to_string(n) + ")");
  *i = x;
  return true;
}

// A list of distinct indices into a table of n entries (e.g. the tags of a read cycle):
// u32 count, then the indices.
inline void WriteIndices(ByteWriter& w, const std::vector<uint32_t>& v) {
  w.U32(static_cast<uint32_t>(v.size()));
  for (uint32_t i : v) w.U32(i);
}
inline bool ReadIndices(ByteReader& r, size_t n, std::vector<uint32_t>* v, std::string_view what) {
  uint32_t count;
  const uint32_t max = static_cast<uint32_t>(std::min<size_t>(n, UINT32_MAX));
  if (!r.Count(&count, max, 4, what)) return false;
  std::vector<uint32_t> x(count);
  for (uint32_t k = 0; k < count; ++k)
    if (!ReadIndex(r, n, &x[k], what)) return false;
  *v = std::move(x);
  return true;
}

// A TrackStatus as u8: 0 initializing, 1 tracking, 2 diverged (fixed by the format, not by
// the enum's order).
inline void WriteTrackStatus(ByteWriter& w, TrackStatus s) {
  w.U8(s == TrackStatus::kInitializing ? 0 : s == TrackStatus::kTracking ? 1 : 2);
}
inline bool ReadTrackStatus(ByteReader& r, TrackStatus* s) {
  uint8_t x;
  if (!r.U8(&x)) return false;
  if (x > 2) return r.Fail("status: bad value " + std::to_string(x));
  *s = x == 0 ? TrackStatus::kInitializing : x == 1 ? TrackStatus::kTracking : TrackStatus::kDiverged;
  return true;
}

}  // namespace locd
