#include "core/filters/innovation_monitor.h"

#include <algorithm>
#include <cstdio>

#include "core/common/byte_io.h"
#include "core/filters/rfid_common.h"
#include "core/filters/state_io.h"

namespace locd {

void InnovationMonitor::Observe(const RfidScan& z, const Vec3& x, const Mat3& P, const SiteMap& map,
                                const DetectionRegion& region, const Mat2& R) {
  if (z.tags.empty()) return;
  for (TagIndex i : z.tags) {
    const Tag& tag = map.tag(i);
    const Vec2 zhat = region.h(x, tag.pos);
    const double g = region.g(zhat);
    double d2 = 0;
    if (g > 0) {
      const RowVec2 V = region.dg_dz(zhat);                  // eq. 16
      const RowVec3 G = V * region.dh_dx(x, tag.pos);        // eq. 15
      const double S = (G * P * G.transpose())(0, 0) + (V * TagNoise(R, tag) * V.transpose())(0, 0);
      d2 = S > 0 ? g * g / S : kMeanThreshold * kWindow;  // no variance at all: as inconsistent as it gets
    }
    d2_[head_] = d2;
    tag_[head_] = i;
    head_ = (head_ + 1) % kWindow;
    n_ = std::min(n_ + 1, kWindow);
  }
  if (inconsistent_ || n_ < kWindow) return;
  bool two_tags = false;
  for (int k = 1; k < n_ && !two_tags; ++k) two_tags = tag_[k] != tag_[0];
  const double m = mean();
  if (two_tags && m > kMeanThreshold) {
    inconsistent_ = true;
    mean_at_detection_ = m;
    ++detections_;
  }
}

std::string InnovationMonitor::reason() const {
  char buf[96];
  std::snprintf(buf, sizeof buf, "%.1f over %d reads > %.0f", mean_at_detection_, kWindow, kMeanThreshold);
  return std::string("diverged: read tags inconsistent with the estimate (windowed NIS mean ") + buf +
         "); re-localizing at the next two-tag fix";
}

std::string InnovationMonitor::StartTracking(const GlobalLocalization::Result& fix, const SiteMap& map,
                                             bool recovered) {
  Reset();
  std::string reason = GlobalLocalization::TrackingReason(fix, map);
  if (recovered) {
    ++recoveries_;
    reason += " (re-localized after the innovations showed a divergence)";
  }
  return reason;
}

void InnovationMonitor::Reset() {
  n_ = 0;
  head_ = 0;
  inconsistent_ = false;
  mean_at_detection_ = 0;
}

double InnovationMonitor::mean() const {
  if (n_ == 0) return 0;
  double s = 0;
  for (int k = 0; k < n_; ++k) s += d2_[k];
  return s / n_;
}

void InnovationMonitor::SaveState(ByteWriter& w) const {
  w.U32(static_cast<uint32_t>(n_));
  w.U32(static_cast<uint32_t>(head_));
  for (int k = 0; k < kWindow; ++k) {
    w.F64(d2_[k]);
    w.U32(tag_[k]);
  }
  w.Bool(inconsistent_);
  w.F64(mean_at_detection_);
  w.I64(detections_);
  w.I64(recoveries_);
}

bool InnovationMonitor::LoadState(ByteReader& r, size_t num_tags) {
  InnovationMonitor next;
  ReadSmallInt(r, kWindow, &next.n_, "innovation window size");
  ReadSmallInt(r, kWindow - 1, &next.head_, "innovation window head");
  for (int k = 0; k < kWindow && r.ok(); ++k) {
    ReadFinite(r, &next.d2_[k], "innovation window value");
    if (r.ok() && next.d2_[k] < 0) r.Fail("innovation window value: negative");
    ReadIndex(r, std::max<size_t>(num_tags, 1), &next.tag_[k], "innovation window tag");
  }
  r.Bool(&next.inconsistent_);
  ReadFinite(r, &next.mean_at_detection_, "innovation mean at detection");
  ReadCounter(r, &next.detections_, "innovation detections");
  ReadCounter(r, &next.recoveries_, "innovation recoveries");
  if (!r.ok()) return false;
  *this = next;
  return true;
}

}  // namespace locd
