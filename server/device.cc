#include "server/device.h"

#include <algorithm>

#include "server/device_pipeline.h"
#include "server/names.h"

namespace locd::server {

const char* DeviceKindName(DeviceKind k) { return k == DeviceKind::kVehicle ? "vehicle" : "handheld"; }
const char* DefaultFilterKind(DeviceKind k) { return k == DeviceKind::kVehicle ? "cekf_mh" : "ekf_wifi"; }

HistoryEntry MakeHistoryEntry(int64_t t_ns, const Estimate& e, uint64_t seq, int64_t update_ns,
                              std::shared_ptr<const std::string> reason) {
  HistoryEntry h;
  h.t_ns = t_ns;
  h.pose = e.pose;
  h.cov[0] = e.cov(0, 0); h.cov[1] = e.cov(0, 1); h.cov[2] = e.cov(0, 2);
  h.cov[3] = e.cov(1, 1); h.cov[4] = e.cov(1, 2); h.cov[5] = e.cov(2, 2);
  h.has_velocity = e.has_velocity;
  h.velocity = e.velocity;
  h.vcov[0] = e.velocity_cov(0, 0); h.vcov[1] = e.velocity_cov(0, 1); h.vcov[2] = e.velocity_cov(1, 1);
  h.seq = seq;
  h.update_ns = update_ns;
  h.status = e.status;
  h.reason = std::move(reason);
  return h;
}

Estimate EstimateFromHistory(const HistoryEntry& h) {
  Estimate e;
  e.t = 0;
  e.pose = h.pose;
  e.cov << h.cov[0], h.cov[1], h.cov[2], h.cov[1], h.cov[3], h.cov[4], h.cov[2], h.cov[4], h.cov[5];
  e.has_velocity = h.has_velocity;
  e.velocity = h.velocity;
  e.velocity_cov << h.vcov[0], h.vcov[1], h.vcov[1], h.vcov[2];
  e.status = h.status;
  if (h.reason) e.reason = *h.reason;
  return e;
}

Device::Device(std::string tenant_, std::string site_, std::string id_, int shard_, DeviceSpec spec,
               int64_t create_ns_)
    : tenant(std::move(tenant_)),
      site(std::move(site_)),
      id(std::move(id_)),
      name(DeviceResource(tenant, site, id)),
      site_name(SiteResource(tenant, site)),
      shard(shard_),
      create_ns(create_ns_),
      spec_(std::move(spec)),
      update_ns_(create_ns_) {
  auto snap = std::make_shared<PoseSnapshot>();
  snap->device_name = name;
  snap->device_id = id;
  snap->site_name = site_name;
  snap->kind = spec_.kind;
  snap->filter = spec_.config.filter.kind;
  snap->est.reason = "no events yet";
  snap->update_ns = create_ns;
  latest_ = std::move(snap);
}

Device::~Device() = default;

DeviceSpec Device::spec() const {
  MutexLock l(&mu_);
  return spec_;
}

int64_t Device::update_ns() const {
  MutexLock l(&mu_);
  return update_ns_;
}

void Device::SetSpec(DeviceSpec spec, int64_t update_ns) {
  MutexLock l(&mu_);
  spec_ = std::move(spec);
  update_ns_ = update_ns;
}

std::shared_ptr<const PoseSnapshot> Device::latest() const {
  MutexLock l(&mu_);
  return latest_;
}

OrderingState Device::published_ordering() const {
  MutexLock l(&mu_);
  return ordering_;
}

DeviceStatsSnapshot Device::stats() const {
  DeviceStatsSnapshot s;
  {
    MutexLock l(&mu_);
    s = stats_;
  }
  s.duplicates_dropped += pre_duplicates.load(std::memory_order_relaxed);
  s.rejected_late += refused_late.load(std::memory_order_relaxed);
  s.rejected_invalid += refused_invalid.load(std::memory_order_relaxed);
  return s;
}

size_t Device::history_size() const {
  MutexLock l(&mu_);
  return history_.size();
}

bool Device::History(int64_t start_ns, int64_t end_ns, size_t max_points, std::vector<HistoryEntry>* out,
                     int64_t* oldest_ns, int64_t* newest_ns) const {
  MutexLock l(&mu_);
  *oldest_ns = history_.empty() ? 0 : history_.front().t_ns;
  *newest_ns = history_.empty() ? 0 : history_.back().t_ns;
  auto it = std::lower_bound(history_.begin(), history_.end(), start_ns,
                             [](const HistoryEntry& h, int64_t t) { return h.t_ns < t; });
  for (; it != history_.end() && it->t_ns <= end_ns; ++it) {
    if (out->size() >= max_points) return true;
    out->push_back(*it);
  }
  return false;
}

bool Device::HistoryAt(int64_t t_ns, HistoryEntry* out, int64_t* oldest_ns) const {
  MutexLock l(&mu_);
  *oldest_ns = history_.empty() ? 0 : history_.front().t_ns;
  auto it = std::upper_bound(history_.begin(), history_.end(), t_ns,
                             [](int64_t t, const HistoryEntry& h) { return t < h.t_ns; });
  if (it == history_.begin()) return false;
  *out = *std::prev(it);
  return true;
}

void Device::Apply(PipelineOutput& out, size_t capacity) {
  MutexLock l(&mu_);
  if (out.latest) latest_ = out.latest;
  if (out.history_cleared) {
    history_.clear();
    history_superseded_ = true;
    history_ready_ = true;
  }
  for (auto& h : out.new_history) history_.push_back(std::move(h));
  out.new_history.clear();
  while (history_.size() > capacity) history_.pop_front();
  history_end_ = out.history_end;
  stats_ = out.stats;
  ordering_ = out.ordering;
  quarantine_ = out.quarantine;
}

std::shared_ptr<const std::string> Device::quarantine() const {
  MutexLock l(&mu_);
  return quarantine_;
}

bool Device::history_ready() const {
  MutexLock l(&mu_);
  return history_ready_;
}

void Device::set_history_ready(bool ready) {
  MutexLock l(&mu_);
  history_ready_ = ready;
}

void Device::LoadHistory(std::vector<HistoryEntry> older, size_t capacity) {
  MutexLock l(&mu_);
  if (!history_superseded_)
    for (auto it = older.rbegin(); it != older.rend() && history_.size() < capacity; ++it)
      history_.push_front(std::move(*it));
  history_ready_ = true;
}

uint64_t Device::history_end() const {
  MutexLock l(&mu_);
  return history_end_;
}

std::vector<HistoryEntry> Device::HistorySince(uint64_t begin_index, uint64_t* end_index) const {
  MutexLock l(&mu_);
  *end_index = history_end_;
  const uint64_t first = history_end_ - history_.size();
  std::vector<HistoryEntry> out;
  for (uint64_t i = std::max(first, begin_index); i < history_end_; ++i) out.push_back(history_[i - first]);
  return out;
}

}  // namespace locd::server
