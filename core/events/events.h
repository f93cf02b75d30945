// Sensor events, as devices send them (paper 1 u_k and tag detections; paper 2 u_k and
// RSSI scans). Field names match proto/locd/v1 and the JSON Lines event log.
//
// Two forms: "raw" events carry ids as strings (wire, log); "resolved" scans carry
// indices into a SiteMap and are what filters consume. Resolve() is the single place
// where strings become indices, so unknown ids never reach a filter.
#pragma once

#include <cmath>
#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "core/common/status.h"
#include "core/events/pose_fix.h"
#include "core/map/site_map.h"

namespace locd {

// Odometry increment in the vehicle frame between two odometry samples (paper 1, eq. 19):
// u_k = (dx_R, dy_R, dtheta_R, dphi_e). Metres and radians.
struct OdometryIncrement {
  double dx = 0, dy = 0, dtheta = 0;
  double dphi_e = 0;  // change of the coupling error (paper 1, eq. 18); 0 if unknown
};

// IMU increment in the device frame (paper 2, eq. 1): velocity increments in m/s along the
// device axes and heading increment in rad, accumulated since the previous IMU sample.
struct ImuIncrement {
  double dvx = 0, dvy = 0, dtheta = 0;
};

// One RFID read cycle: the tags seen, possibly none ("seen nothing" drives CEKF case 3).
struct RfidScanEvent {
  std::vector<std::string> tag_ids;
};

struct WifiReadingEvent {
  std::string ap_id;  // BSSID
  double rssi_dbm = 0;
};
// One Wi-Fi scan: (AP, RSSI) pairs; APs not heard are absent (paper 2, gamma_k = 0).
struct WifiScanEvent {
  std::vector<WifiReadingEvent> readings;
};

// The sensors. A sensor is registered by appending its payload to both variants (the raw one
// as devices send it, the resolved one as filters take it; the same type if it names nothing
// of the map) and a SensorTraits entry below; the order is the sensors' index, which snapshots
// and logs never store (they name sensors).
using EventPayload = std::variant<OdometryIncrement, ImuIncrement, RfidScanEvent, WifiScanEvent, PoseFix>;

// A raw event: device timestamp t (seconds, device clock) and payload.
struct Event {
  double t = 0;
  EventPayload payload;
};

// Resolved scans.
struct RfidScan {
  std::vector<TagIndex> tags;
};
struct WifiReading {
  ApIndex ap = 0;
  double rssi_dbm = 0;
};
struct WifiScan {
  std::vector<WifiReading> readings;
  // Readings of access points that are not in the map (foreign networks, an AP not yet
  // surveyed): dropped by Resolve() and counted here. Not seen by the filters.
  uint32_t ignored_readings = 0;
};

using ResolvedPayload = std::variant<OdometryIncrement, ImuIncrement, RfidScan, WifiScan, PoseFix>;
inline constexpr size_t kSensorCount = std::variant_size_v<ResolvedPayload>;
static_assert(std::variant_size_v<EventPayload> == kSensorCount);

// Per sensor: its name (wire, logs, messages) and whether it is a motion increment (an
// increment needs a positive time step since the previous sample of the same sensor).
template <typename T>
struct SensorTraits;
template <>
struct SensorTraits<OdometryIncrement> {
  static constexpr const char* kName = "odometry";
  static constexpr bool kMotion = true;
};
template <>
struct SensorTraits<ImuIncrement> {
  static constexpr const char* kName = "imu";
  static constexpr bool kMotion = true;
};
template <>
struct SensorTraits<RfidScan> {
  static constexpr const char* kName = "rfid";
  static constexpr bool kMotion = false;
};
template <>
struct SensorTraits<RfidScanEvent> : SensorTraits<RfidScan> {};
template <>
struct SensorTraits<WifiScan> {
  static constexpr const char* kName = "wifi";
  static constexpr bool kMotion = false;
};
template <>
struct SensorTraits<WifiScanEvent> : SensorTraits<WifiScan> {};
template <>
struct SensorTraits<PoseFix> {
  static constexpr const char* kName = "pose_fix";
  static constexpr bool kMotion = false;
};
struct ResolvedEvent {
  double t = 0;
  ResolvedPayload payload;
};

// A floor reader sees a handful of tags and a Wi-Fi scan lists tens of access points; these
// caps bound the work and memory of one event.
inline constexpr size_t kMaxTagsPerScan = 1024;
inline constexpr size_t kMaxReadingsPerScan = 1024;

// Validates what an event can be checked for without a map: finite numbers, non-negative
// finite time, plausible magnitudes, RSSI within [-150, 30] dBm, at most kMaxTagsPerScan tags
// / kMaxReadingsPerScan readings. Errors name the field, e.g. "odometry.dx: not finite".
// Every wire conversion (proto/convert EventFromProto) applies it.
Status ValidateEvent(const Event& e);

// ValidateEvent, then resolves ids against `map`. RFID: every tag id must be known and appear
// once; errors name the field, e.g. "rfid.tag_ids[1]: unknown RFID tag id 'T9-9'". Wi-Fi:
// readings of unknown access points are dropped and counted in WifiScan::ignored_readings (a
// scan may end up empty); a known access point must appear once.
StatusOr<ResolvedEvent> Resolve(const Event& e, const SiteMap& map);

// Device time is carried as integer nanoseconds on the wire (google.protobuf.Timestamp) and
// as double seconds inside filters. Every path into a filter (daemon, locsim replay) rounds
// through nanoseconds with these two functions, so both see bit-identical times.
inline int64_t NanosFromSeconds(double t) { return static_cast<int64_t>(std::llround(t * 1e9)); }
inline double SecondsFromNanos(int64_t ns) {
  return static_cast<double>(ns / 1'000'000'000) + static_cast<double>(ns % 1'000'000'000) * 1e-9;
}
inline double QuantizeTime(double t) { return SecondsFromNanos(NanosFromSeconds(t)); }

// The sensor's name: "odometry", "imu", "rfid", "wifi", "pose_fix".
const char* PayloadName(const EventPayload& p);
const char* PayloadName(const ResolvedPayload& p);
// True for motion increments (odometry, imu).
bool IsMotion(const ResolvedPayload& p);

}  // namespace locd
