#include "core/events/events.h"

#include <cmath>
#include <string_view>
#include <type_traits>
#include <unordered_set>

#include "core/common/text.h"

namespace locd {
namespace {

Status CheckFinite(double v, std::string_view field) {
  if (!std::isfinite(v)) return Status::InvalidArgument(std::string(field) + ": not finite");
  return Status::Ok();
}

// Bounds that no real sensor sample exceeds; they keep absurd values out of the filters.
constexpr double kMaxOdometryStep = 10.0;  // m per sample
constexpr double kMaxAngleStep = 10.0;     // rad per sample
constexpr double kMaxVelocityStep = 50.0;  // m/s per sample
constexpr double kMinRssi = -150.0, kMaxRssi = 30.0;

Status CheckBound(double v, double bound, std::string_view field) {
  LOCD_RETURN_IF_ERROR(CheckFinite(v, field));
  if (std::fabs(v) > bound)
    return Status::InvalidArgument(std::string(field) + ": |value| " + FormatNumber(v) + " exceeds " +
                                   FormatNumber(bound));
  return Status::Ok();
}

}  // namespace

const char* PayloadName(const EventPayload& p) {
  return std::visit([](const auto& v) { return SensorTraits<std::decay_t<decltype(v)>>::kName; }, p);
}
const char* PayloadName(const ResolvedPayload& p) {
  return std::visit([](const auto& v) { return SensorTraits<std::decay_t<decltype(v)>>::kName; }, p);
}
bool IsMotion(const ResolvedPayload& p) {
  return std::visit([](const auto& v) { return SensorTraits<std::decay_t<decltype(v)>>::kMotion; }, p);
}

Status ValidateEvent(const Event& e) {
  if (!std::isfinite(e.t)) return Status::InvalidArgument("t: not finite");
  if (e.t < 0) return Status::InvalidArgument("t: negative timestamp");
  if (const auto* o = std::get_if<OdometryIncrement>(&e.payload)) {
    LOCD_RETURN_IF_ERROR(CheckBound(o->dx, kMaxOdometryStep, "odometry.dx"));
    LOCD_RETURN_IF_ERROR(CheckBound(o->dy, kMaxOdometryStep, "odometry.dy"));
    LOCD_RETURN_IF_ERROR(CheckBound(o->dtheta, kMaxAngleStep, "odometry.dtheta"));
    LOCD_RETURN_IF_ERROR(CheckBound(o->dphi_e, kMaxAngleStep, "odometry.dphi_e"));
  } else if (const auto* u = std::get_if<ImuIncrement>(&e.payload)) {
    LOCD_RETURN_IF_ERROR(CheckBound(u->dvx, kMaxVelocityStep, "imu.dvx"));
    LOCD_RETURN_IF_ERROR(CheckBound(u->dvy, kMaxVelocityStep, "imu.dvy"));
    LOCD_RETURN_IF_ERROR(CheckBound(u->dtheta, kMaxAngleStep, "imu.dtheta"));
  } else if (const auto* r = std::get_if<RfidScanEvent>(&e.payload)) {
    if (r->tag_ids.size() > kMaxTagsPerScan)
      return Status::InvalidArgument("rfid.tag_ids: " + std::to_string(r->tag_ids.size()) + " tags, at most " +
                                     std::to_string(kMaxTagsPerScan) + " per scan");
  } else if (const auto* w = std::get_if<WifiScanEvent>(&e.payload)) {
    if (w->readings.size() > kMaxReadingsPerScan)
      return Status::InvalidArgument("wifi.readings: " + std::to_string(w->readings.size()) + " readings, at most " +
                                     std::to_string(kMaxReadingsPerScan) + " per scan");
    for (size_t i = 0; i < w->readings.size(); ++i) {
      const double rssi = w->readings[i].rssi_dbm;
      if (std::isfinite(rssi) && rssi >= kMinRssi && rssi <= kMaxRssi) continue;
      const std::string field = "wifi.readings[" + std::to_string(i) + "].rssi_dbm";
      LOCD_RETURN_IF_ERROR(CheckFinite(rssi, field));
      return Status::InvalidArgument(field + ": " + FormatNumber(rssi) + " outside [-150, 30] dBm");
    }
  } else if (const auto* f = std::get_if<PoseFix>(&e.payload)) {
    LOCD_RETURN_IF_ERROR(ValidatePoseFix(*f));
  }
  return Status::Ok();
}

StatusOr<ResolvedEvent> Resolve(const Event& e, const SiteMap& map) {
  LOCD_RETURN_IF_ERROR(ValidateEvent(e));
  ResolvedEvent out;
  out.t = e.t;
  if (const auto* o = std::get_if<OdometryIncrement>(&e.payload)) {
    out.payload = *o;
  } else if (const auto* u = std::get_if<ImuIncrement>(&e.payload)) {
    out.payload = *u;
  } else if (const auto* r = std::get_if<RfidScanEvent>(&e.payload)) {
    RfidScan s;
    s.tags.reserve(r->tag_ids.size());
    std::unordered_set<TagIndex> seen(r->tag_ids.size());
    for (size_t i = 0; i < r->tag_ids.size(); ++i) {
      const std::string field = "rfid.tag_ids[" + std::to_string(i) + "]";
      auto idx = map.ResolveTag(r->tag_ids[i]);
      if (!idx.ok()) return idx.status().WithPrefix(field);
      if (!seen.insert(*idx).second)
        return Status::InvalidArgument(field + ": duplicate tag id '" + EscapeForMessage(r->tag_ids[i]) + "'");
      s.tags.push_back(*idx);
    }
    out.payload = std::move(s);
  } else if (const auto* f = std::get_if<PoseFix>(&e.payload)) {
    out.payload = *f;  // names nothing of the map
  } else {
    const auto& w = std::get<WifiScanEvent>(e.payload);
    WifiScan s;
    s.readings.reserve(w.readings.size());
    std::unordered_set<ApIndex> seen(w.readings.size());
    for (size_t i = 0; i < w.readings.size(); ++i) {
      const std::string field = "wifi.readings[" + std::to_string(i) + "]";
      auto idx = map.ResolveAp(w.readings[i].ap_id);
      if (!idx.ok()) {  // a foreign access point: in every real scan, not an error
        ++s.ignored_readings;
        continue;
      }
      if (!seen.insert(*idx).second)
        return Status::InvalidArgument(field + ": duplicate access point '" + EscapeForMessage(w.readings[i].ap_id) +
                                       "'");
      s.readings.push_back({*idx, w.readings[i].rssi_dbm});
    }
    out.payload = std::move(s);
  }
  return out;
}

}  // namespace locd
