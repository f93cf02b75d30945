#include "server/device_pipeline.h"

#include <algorithm>
#include <chrono>

#include "locd/store/v1/store.pb.h"
#include "proto/convert/convert.h"
#include "server/metrics.h"
#include "server/watch_hub.h"
#include "server/quota.h"

namespace locd::server {

void DeviceBatchOutcome::Reject(const std::string& device, uint64_t seq, Status st) {
  ++rejected;
  if (rejected_list.size() < IngestResult::kMaxRejectedListed)
    rejected_list.push_back({device, seq, std::move(st)});
}

DeviceSink::~DeviceSink() {
  if (buffered_total_ != nullptr) buffered_total_->fetch_sub(buffered_, std::memory_order_relaxed);
  if (device_->usage) device_->usage->queued_events.fetch_sub(buffered_, std::memory_order_relaxed);
}

void DeviceSink::Publish(PipelineOutput&& out) {
  if (out.buffered != buffered_) {
    const int64_t delta = static_cast<int64_t>(out.buffered) - buffered_;
    if (buffered_total_ != nullptr) buffered_total_->fetch_add(delta, std::memory_order_relaxed);
    if (device_->usage) device_->usage->queued_events.fetch_add(delta, std::memory_order_relaxed);
    buffered_ = out.buffered;
  }
  std::shared_ptr<const PoseSnapshot> latest = out.latest;
  device_->Apply(out, capacity_);
  if (hub_ == nullptr) return;
  // Zone events also go to the zone listener (webhooks), with or without Watch subscribers.
  for (const auto& z : out.zone_events) hub_->PublishZoneEvent(device_->site_name, z);
  if (latest && hub_->HasSubscribers(device_->site_name)) hub_->PublishPose(device_->site_name, latest);
}

Event Unresolve(const ResolvedEvent& e, const SiteMap& map) {
  if (const auto* r = std::get_if<RfidScan>(&e.payload)) {
    RfidScanEvent raw;
    raw.tag_ids.reserve(r->tags.size());
    for (TagIndex i : r->tags) raw.tag_ids.push_back(map.tag(i).id);
    return Event{e.t, std::move(raw)};
  }
  if (const auto* w = std::get_if<WifiScan>(&e.payload)) {
    WifiScanEvent raw;
    raw.readings.reserve(w->readings.size());
    for (const auto& rd : w->readings) raw.readings.push_back({map.access_point(rd.ap).id, rd.rssi_dbm});
    return Event{e.t, std::move(raw)};
  }
  if (const auto* o = std::get_if<OdometryIncrement>(&e.payload)) return Event{e.t, *o};
  if (const auto* f = std::get_if<PoseFix>(&e.payload)) return Event{e.t, *f};
  return Event{e.t, std::get<ImuIncrement>(e.payload)};
}

StatusOr<ResolvedEvent> ReResolve(const ResolvedEvent& e, const SiteMap& from, const SiteMap& to) {
  if (std::holds_alternative<RfidScan>(e.payload) || std::holds_alternative<WifiScan>(e.payload))
    return Resolve(Unresolve(e, from), to);
  return e;
}

DevicePipeline::DevicePipeline(DeviceIdentity identity, DeviceSpec spec, std::unique_ptr<Estimator> estimator,
                               std::shared_ptr<const SiteMap> map, int64_t map_revision,
                               const PipelineOptions& options, PipelineSink* sink)
    : id_(std::move(identity)),
      options_(options),
      sink_(sink),
      spec_(std::move(spec)),
      est_(std::move(estimator)),
      map_(std::move(map)),
      map_revision_(map_revision),
      order_(options.reorder_window_ns, OrderingState{}) {}

std::string DevicePipeline::EventName(uint64_t seq) const {
  return "device '" + id_.id + "' seq " + std::to_string(seq);
}

void DevicePipeline::Offer(uint64_t seq, int64_t t_ns, const ResolvedEvent& ev, const SiteMap& batch_map,
                           int64_t batch_revision, int64_t now_ns, DeviceBatchOutcome* out) {
  now_ns_ = now_ns;
  switch (order_.Offer(seq, t_ns)) {
    case OrderingPolicy::Verdict::kDuplicate:
      ++duplicates_;
      ++out->duplicates;
      return;
    case OrderingPolicy::Verdict::kLate:
      ++rejected_late_;
      out->Reject(id_.id, seq, order_.LateError(EventName(seq), t_ns));
      dirty_ = true;
      return;
    case OrderingPolicy::Verdict::kAccept:
      break;
  }
  if (batch_revision != map_revision_) {
    // The readings ignored against the batch's map are gone from the re-resolved event.
    if (const auto* w = std::get_if<WifiScan>(&ev.payload)) wifi_ignored_ += w->ignored_readings;
    auto rr = ReResolve(ev, batch_map, *map_);
    if (!rr.ok()) {
      ++rejected_invalid_;
      out->Reject(id_.id, seq, rr.status().WithPrefix(EventName(seq) + ": after a map replacement"));
      dirty_ = true;
      return;
    }
    Admit(seq, t_ns, std::move(rr).value(), out);
    return;
  }
  Admit(seq, t_ns, ev, out);
}

void DevicePipeline::OfferRaw(uint64_t seq, int64_t t_ns, const Event& ev, int64_t now_ns, DeviceBatchOutcome* out) {
  now_ns_ = now_ns;
  switch (order_.Offer(seq, t_ns)) {
    case OrderingPolicy::Verdict::kDuplicate:
      ++duplicates_;
      ++out->duplicates;
      return;
    case OrderingPolicy::Verdict::kLate:
      ++rejected_late_;
      out->Reject(id_.id, seq, order_.LateError(EventName(seq), t_ns));
      dirty_ = true;
      return;
    case OrderingPolicy::Verdict::kAccept:
      break;
  }
  auto rr = Resolve(ev, *map_);
  if (!rr.ok()) {
    // Validated against an older map when it was logged (see Offer).
    ++rejected_invalid_;
    out->Reject(id_.id, seq, rr.status().WithPrefix(EventName(seq) + ": after a map replacement"));
    dirty_ = true;
    return;
  }
  Admit(seq, t_ns, std::move(rr).value(), out);
}

void DevicePipeline::Admit(uint64_t seq, int64_t t_ns, ResolvedEvent ev, DeviceBatchOutcome* out) {
  ++out->accepted;
  if (const auto* w = std::get_if<WifiScan>(&ev.payload)) wifi_ignored_ += w->ignored_readings;
  Buffered b{seq, t_ns, std::move(ev)};
  // Insert keeping (t, seq) order; appending is the common case.
  auto pos = buffer_.end();
  while (pos != buffer_.begin()) {
    auto prev = std::prev(pos);
    if (prev->t_ns < b.t_ns || (prev->t_ns == b.t_ns && prev->seq < b.seq)) break;
    pos = prev;
  }
  buffer_.insert(pos, std::move(b));
  if (buffer_.size() > options_.max_buffered) {
    // Full: the oldest event goes now, and nothing older than it is accepted any more.
    ++buffer_overflows_;
    order_.PoseAt(buffer_.front().t_ns);
  }
  ReleaseUpTo(order_.state().watermark_ns, out);
  dirty_ = true;
}

void DevicePipeline::ReleaseUpTo(int64_t t_ns, DeviceBatchOutcome* out) {
  size_t n = 0;
  while (n < buffer_.size() && buffer_[n].t_ns <= t_ns) ++n;
  if (n == 0) return;
  for (size_t i = 0; i < n; ++i) ApplyOne(std::move(buffer_[i]), out);
  buffer_.erase(buffer_.begin(), buffer_.begin() + static_cast<std::ptrdiff_t>(n));
}

void DevicePipeline::FlushAll(int64_t now_ns, DeviceBatchOutcome* out) {
  now_ns_ = now_ns;
  order_.Flush();
  if (buffer_.empty()) return;
  DeviceBatchOutcome scratch;
  if (out == nullptr) out = &scratch;
  for (auto& b : buffer_) ApplyOne(std::move(b), out);
  buffer_.clear();
  dirty_ = true;
}

void DevicePipeline::ApplyOne(Buffered&& b, DeviceBatchOutcome* out) {
  if (quarantine_) {
    ++rejected_by_filter_;
    out->Reject(id_.id, b.seq, QuarantineError(EventName(b.seq)));
    return;
  }
  Status st;
  const uint64_t gated_before = est_->gated_readings();
  if (options_.filter_timing != nullptr && events_applied_ % FilterTiming::kSampleEvery == 0) {
    const auto t0 = std::chrono::steady_clock::now();
    st = est_->Apply(b.ev);
    options_.filter_timing->ForKind(est_->kind())
        .ObserveNs(std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - t0).count());
  } else {
    st = est_->Apply(b.ev);
  }
  // The estimator's count restarts with it (a rebuild, a reset, ekf_wifi after a restart: its
  // snapshot does not hold it); the pipeline's counter, in the device snapshot, keeps the total.
  const uint64_t gated_after = est_->gated_readings();
  wifi_gated_ += gated_after >= gated_before ? gated_after - gated_before : gated_after;
  if (st.code() == StatusCode::kResourceExhausted) Quarantine(EventName(b.seq) + ": " + st.message());
  if (!st.ok()) {
    ++rejected_by_filter_;
    out->Reject(id_.id, b.seq, st.WithPrefix(EventName(b.seq)));
    // A numerical failure turns the estimator diverged: record that state change.
    AfterStateChange(b.t_ns, false);
    return;
  }
  ++events_applied_;
  last_applied_seq_ = b.seq;
  last_applied_ns_ = b.t_ns;
  AfterStateChange(b.t_ns, false);
}

void DevicePipeline::AddHistory(int64_t t_ns, const Estimate& e) {
  pending_.new_history.push_back(MakeHistoryEntry(t_ns, e, last_applied_seq_, now_ns_, InternReason(e.reason)));
  ++history_end_;
  last_history_ns_ = t_ns;
  last_history_status_ = e.status;
}

void DevicePipeline::AfterStateChange(int64_t t_ns, bool force_history) {
  const bool has_zones = !map_->zones().empty();
  const bool history_due = force_history || last_history_ns_ == kNever ||
                           t_ns - last_history_ns_ >= options_.history_interval_ns;
  if (!has_zones && !history_due) {
    // Cheap path; the status might still have changed (diverged), which we catch at the next
    // sample or at Publish.
    return;
  }
  const Estimate e = est_->estimate();
  if (has_zones) UpdateZones(t_ns, e);
  if (history_due || e.status != last_history_status_) AddHistory(t_ns, e);
}

void DevicePipeline::UpdateZones(int64_t t_ns, const Estimate& e) {
  if (e.status != TrackStatus::kTracking) return;  // membership is frozen while not tracking
  zones_scratch_.clear();
  map_->ZonesContaining(e.pose.head<2>(), &zones_scratch_);
  std::sort(zones_scratch_.begin(), zones_scratch_.end());
  if (zones_scratch_ == zones_in_) return;
  const auto& zones = map_->zones();
  for (size_t z : zones_in_)
    if (!std::binary_search(zones_scratch_.begin(), zones_scratch_.end(), z))
      pending_.zone_events.push_back({id_.name, id_.id, zones[z].id, false, t_ns, e.pose.x(), e.pose.y()});
  for (size_t z : zones_scratch_)
    if (!std::binary_search(zones_in_.begin(), zones_in_.end(), z))
      pending_.zone_events.push_back({id_.name, id_.id, zones[z].id, true, t_ns, e.pose.x(), e.pose.y()});
  zones_in_ = zones_scratch_;
  dirty_ = true;
}

void DevicePipeline::ExitAllZones(int64_t t_ns) {
  const Estimate e = est_->estimate();
  for (size_t z : zones_in_)
    pending_.zone_events.push_back({id_.name, id_.id, map_->zones()[z].id, false, t_ns, e.pose.x(), e.pose.y()});
  zones_in_.clear();
}

Status DevicePipeline::SetPose(std::optional<int64_t> t_ns, const Vec3& pose, const Mat3& cov, int64_t now_ns) {
  FlushAll(now_ns, nullptr);
  if (quarantine_) return QuarantineError("SetPose");
  const double last = est_->last_time();
  int64_t t = 0;
  if (t_ns) {
    t = *t_ns;
    if (std::isfinite(last) && SecondsFromNanos(t) < last)
      return Status::FailedPrecondition("time: " + FormatEventTime(t) +
                                        " is before the device's latest applied event (" +
                                        FormatEventTime(NanosFromSeconds(last)) + ")");
  } else {
    const int64_t latest = order_.state().latest_ns;
    t = std::isfinite(last) ? NanosFromSeconds(last) : std::max<int64_t>(0, latest == kNever ? 0 : latest);
  }
  LOCD_RETURN_IF_ERROR(est_->SetPose(SecondsFromNanos(t), pose, cov));
  order_.PoseAt(t);
  last_applied_ns_ = std::max(last_applied_ns_, t);
  AfterStateChange(t, true);
  dirty_ = true;
  return Status::Ok();
}

void DevicePipeline::Reset(int64_t now_ns, const ResetOptions& opts) {
  now_ns_ = now_ns;
  const Estimate kept = est_->estimate();
  const int64_t t = last_applied_ns_ == kNever ? 0 : last_applied_ns_;
  ExitAllZones(t);
  buffer_.clear();
  est_->Reset();
  order_.ResetTimes();
  last_applied_ns_ = kNever;
  last_history_ns_ = kNever;
  pending_.new_history.clear();
  pending_.history_cleared = true;
  history_begin_ = history_end_;
  quarantine_.reset();
  if (opts.reset_sequence) order_.ResetSequence();
  if (opts.keep_pose && kept.status == TrackStatus::kTracking && est_->SetPose(SecondsFromNanos(opts.pose_t_ns),
                                                                                 kept.pose, kept.cov).ok()) {
    order_.PoseAt(opts.pose_t_ns);
    last_applied_ns_ = opts.pose_t_ns;
    AfterStateChange(opts.pose_t_ns, true);
  }
  dirty_ = true;
}

void DevicePipeline::Rebind(DeviceSpec spec, std::unique_ptr<Estimator> estimator, std::shared_ptr<const SiteMap> map,
                            int64_t map_revision, bool keep_pose, int64_t now_ns) {
  FlushAll(now_ns, nullptr);
  const Estimate old = est_->estimate();
  const double old_t = est_->last_time();
  // Zone membership by id, translated to the new map; vanished zones are exited.
  std::vector<size_t> new_in;
  for (size_t z : zones_in_) {
    const std::string& zid = map_->zones()[z].id;
    bool found = false;
    for (size_t j = 0; j < map->zones().size(); ++j)
      if (map->zones()[j].id == zid) {
        new_in.push_back(j);
        found = true;
      }
    if (!found) {
      const int64_t t = last_applied_ns_ == kNever ? 0 : last_applied_ns_;
      pending_.zone_events.push_back({id_.name, id_.id, zid, false, t, old.pose.x(), old.pose.y()});
    }
  }
  std::sort(new_in.begin(), new_in.end());
  zones_in_ = std::move(new_in);
  spec_ = std::move(spec);
  est_ = std::move(estimator);
  quarantine_.reset();
  map_ = std::move(map);
  map_revision_ = map_revision;
  if (keep_pose && old.status == TrackStatus::kTracking && std::isfinite(old_t)) {
    // The old covariance may be singular for the new filter; it then starts initializing.
    (void)est_->SetPose(old_t, old.pose, old.cov);
  }
  const int64_t t = last_applied_ns_ == kNever ? 0 : last_applied_ns_;
  AfterStateChange(t, true);
  dirty_ = true;
}

void DevicePipeline::Quarantine(const std::string& why) {
  quarantine_ = std::make_shared<const std::string>(why);  // buffered events are refused as released
  dirty_ = true;
}

Status DevicePipeline::QuarantineError(const std::string& what) const {
  return Status::FailedPrecondition(what + ": device '" + id_.id + "' is quarantined (" + *quarantine_ +
                                    "); ResetDevice releases it");
}

std::shared_ptr<const std::string> DevicePipeline::InternReason(const std::string& r) {
  if (!reason_ || *reason_ != r) reason_ = std::make_shared<const std::string>(r);
  return reason_;
}

uint64_t DevicePipeline::applied_seq() const {
  const uint64_t accepted = order_.state().accepted_seq;
  if (buffer_.empty()) return accepted;
  uint64_t min_seq = buffer_.front().seq;
  for (const auto& b : buffer_) min_seq = std::min(min_seq, b.seq);
  return min_seq - 1;
}

DeviceAckRecord DevicePipeline::Ack() const {
  DeviceAckRecord a;
  a.device = id_.id;
  a.accepted_seq = order_.state().accepted_seq;
  a.applied_seq = applied_seq();
  a.buffered = static_cast<uint32_t>(buffer_.size());
  return a;
}

DeviceStatsSnapshot DevicePipeline::MakeStats() const {
  DeviceStatsSnapshot s;
  s.accepted_seq = order_.state().accepted_seq;
  s.applied_seq = applied_seq();
  s.events_applied = events_applied_;
  s.duplicates_dropped = duplicates_;
  s.rejected_late = rejected_late_;
  s.buffer_overflows = buffer_overflows_;
  s.rejected_invalid = rejected_invalid_;
  s.rejected_by_filter = rejected_by_filter_;
  s.wifi_readings_ignored = wifi_ignored_;
  s.wifi_readings_gated = wifi_gated_;
  s.buffered = static_cast<uint32_t>(buffer_.size());
  s.latest_event_ns = order_.state().latest_ns;
  s.watermark_ns = order_.state().watermark_ns;
  s.estimator_bytes = est_->MemoryBytes();
  return s;
}

void DevicePipeline::Publish() {
  PipelineOutput& out = pending_;
  out.stats = MakeStats();
  out.ordering = order_.state();
  out.history_end = history_end_;
  out.buffered = static_cast<uint32_t>(buffer_.size());
  out.quarantine = quarantine_;
  if (dirty_) {
    dirty_ = false;
    auto snap = std::make_shared<PoseSnapshot>();
    snap->device_name = id_.name;
    snap->device_id = id_.id;
    snap->site_name = id_.site_name;
    snap->kind = spec_.kind;
    snap->filter = std::string(est_->kind());
    snap->est = est_->estimate();
    if (quarantine_) {
      snap->est.status = TrackStatus::kDiverged;
      snap->est.reason = "quarantined: " + *quarantine_ + " (ResetDevice releases it)";
    }
    snap->t_ns = last_applied_ns_ == kNever ? 0 : last_applied_ns_;
    snap->seq = last_applied_seq_;
    snap->update_ns = now_ns_;
    last_update_ns_ = now_ns_;
    if (snap->est.status == TrackStatus::kTracking) {
      zones_scratch_.clear();
      map_->ZonesContaining(snap->est.pose.head<2>(), &zones_scratch_);
      std::sort(zones_scratch_.begin(), zones_scratch_.end());
      for (size_t z : zones_scratch_) snap->zones.push_back(map_->zones()[z].id);
    }
    if (snap->est.status != last_history_status_ && last_applied_ns_ != kNever)
      AddHistory(snap->t_ns, snap->est);
    out.latest = std::move(snap);
  }
  PipelineOutput sent = std::move(out);
  out = PipelineOutput{};
  if (sink_ != nullptr) sink_->Publish(std::move(sent));
}

// --- snapshots --------------------------------------------------------------------------------

void DevicePipeline::Save(store::v1::DeviceSnapshot* s) const {
  s->set_device(id_.name);
  convert::DeviceSpecToProto(spec_, s->mutable_spec());
  s->set_map_revision(map_revision_);
  est_->SaveState(s->mutable_estimator());
  s->set_kind(static_cast<int32_t>(spec_.kind));
  const OrderingState& o = order_.state();
  s->set_accepted_seq(o.accepted_seq);
  s->set_latest_ns(o.latest_ns);
  s->set_watermark_ns(o.watermark_ns);
  s->set_last_applied_seq(last_applied_seq_);
  s->set_last_applied_ns(last_applied_ns_);
  for (const auto& b : buffer_) {
    v1::Event* pe = s->add_buffer();
    convert::EventToProto(Unresolve(b.ev, *map_), b.t_ns, id_.id, b.seq, pe);
  }
  for (size_t z : zones_in_) s->add_zones_in(map_->zones()[z].id);
  s->set_last_history_ns(last_history_ns_);
  s->set_last_history_status(static_cast<int32_t>(last_history_status_));
  s->set_events_applied(events_applied_);
  s->set_duplicates(duplicates_);
  s->set_rejected_late(rejected_late_);
  s->set_buffer_overflows(buffer_overflows_);
  if (quarantine_) s->set_quarantine(*quarantine_);
  s->set_rejected_invalid(rejected_invalid_);
  s->set_rejected_by_filter(rejected_by_filter_);
  s->set_wifi_readings_ignored(wifi_ignored_);
  s->set_wifi_readings_gated(wifi_gated_);
  s->set_history_begin(history_begin_);
  s->set_history_end(history_end_);
  s->set_last_update_ns(last_update_ns_);
}

Status DevicePipeline::Load(const store::v1::DeviceSnapshot& s) {
  // Decode everything first; commit only if all of it is consistent.
  std::vector<Buffered> buffer;
  buffer.reserve(static_cast<size_t>(s.buffer_size()));
  for (int i = 0; i < s.buffer_size(); ++i) {
    int64_t t_ns = 0;
    auto ev = convert::EventFromProto(s.buffer(i), &t_ns);
    if (!ev.ok()) return ev.status().WithPrefix("snapshot buffer[" + std::to_string(i) + "]");
    auto rr = Resolve(*ev, *map_);
    if (!rr.ok()) return rr.status().WithPrefix("snapshot buffer[" + std::to_string(i) + "]");
    buffer.push_back({s.buffer(i).seq(), t_ns, std::move(rr).value()});
  }
  std::vector<size_t> zones;
  for (const auto& zid : s.zones_in()) {
    bool found = false;
    for (size_t j = 0; j < map_->zones().size(); ++j)
      if (map_->zones()[j].id == zid) {
        zones.push_back(j);
        found = true;
      }
    if (!found) return Status::InvalidArgument("snapshot zones_in: zone '" + zid + "' is not in the map");
  }
  std::sort(zones.begin(), zones.end());
  if (s.last_history_status() < 0 || s.last_history_status() > static_cast<int>(TrackStatus::kDiverged))
    return Status::InvalidArgument("snapshot last_history_status: out of range");
  LOCD_RETURN_IF_ERROR(est_->LoadState(s.estimator()).WithPrefix("snapshot estimator"));
  order_ = OrderingPolicy(options_.reorder_window_ns, OrderingState{s.accepted_seq(), s.latest_ns(), s.watermark_ns()});
  last_applied_seq_ = s.last_applied_seq();
  last_applied_ns_ = s.last_applied_ns();
  buffer_ = std::move(buffer);
  zones_in_ = std::move(zones);
  last_history_ns_ = s.last_history_ns();
  last_history_status_ = static_cast<TrackStatus>(s.last_history_status());
  events_applied_ = s.events_applied();
  duplicates_ = s.duplicates();
  rejected_late_ = s.rejected_late();
  buffer_overflows_ = s.buffer_overflows();
  if (s.has_quarantine()) quarantine_ = std::make_shared<const std::string>(s.quarantine());
  rejected_invalid_ = s.rejected_invalid();
  rejected_by_filter_ = s.rejected_by_filter();
  wifi_ignored_ = s.wifi_readings_ignored();
  wifi_gated_ = s.wifi_readings_gated();
  history_end_ = s.history_end();
  history_begin_ = s.history_begin();
  last_update_ns_ = s.last_update_ns();
  now_ns_ = last_update_ns_;
  pending_ = PipelineOutput{};
  dirty_ = true;
  return Status::Ok();
}

}  // namespace locd::server
