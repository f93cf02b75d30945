// The conversions between core types (core/events, core/map, core/filters) and the locd.v1
// messages, one implementation each, for the daemon (server/) and the client library
// (clients/client/). gRPC-free: it needs only the generated messages and locd_core.
//
// Times: a core event time t (double seconds, device clock) travels as a Timestamp of
// NanosFromSeconds(t) nanoseconds and comes back as SecondsFromNanos(ns) — the rounding of
// core/events/events.h that `locsim replay` uses too, so replays are bit-identical.
//
// Round trips (tests/proto/convert_test.cc):
// - EventFromProto(EventToProto(e)) == e for every valid event, bit for bit, with the time
//   through nanoseconds: QuantizeTime(e.t). For a time of whole nanoseconds below 2^51 ns
//   (~26 days of device clock) that is e.t itself, and wire -> core -> wire is exact too;
//   beyond, a double cannot hold nanoseconds and the wire's integer time (the *t_ns of
//   EventFromProto) is the authoritative one;
// - SiteMapFromProto(SiteMapSpecToProto(s)) == s (a tag grid's empty id_prefix reads back as
//   the default "T", as documented in resources.proto);
// - DeviceSpecFromProto(DeviceSpecToProto(d)) == d.
//
// Errors are INVALID_ARGUMENT naming the field within the message ("time: required",
// "odometry.dx: not finite", "device.kind: required ..."); callers prefix the position.
//
// Thread safety: free functions over values; thread-safe.
#pragma once

#include <google/protobuf/timestamp.pb.h>

#include <cstdint>
#include <string_view>

#include "core/common/status.h"
#include "core/events/events.h"
#include "core/filters/device_config.h"
#include "core/filters/device_spec.h"
#include "core/filters/filter_spec.h"
#include "core/map/site_map.h"
#include "locd/v1/events.pb.h"
#include "locd/v1/resources.pb.h"

namespace locd::convert {

// --- timestamps ---

// Sets *ts to `ns` nanoseconds since the epoch (nanos in [0, 1e9) also for negative ns).
void SetTimestampNanos(int64_t ns, google::protobuf::Timestamp* ts);
// The nanoseconds of a Timestamp from a client or device. INVALID_ARGUMENT naming `field` for
// nanos outside [0, 1e9), a time before 1970 or after the year 2255 (seconds > 9e9).
StatusOr<int64_t> NanosFromTimestamp(const google::protobuf::Timestamp& ts, std::string_view field);
// The nanoseconds of a Timestamp this process trusts (one the server sent), unchecked.
int64_t TimestampNanos(const google::protobuf::Timestamp& ts);
// Core seconds <-> Timestamp, through NanosFromSeconds / SecondsFromNanos (unchecked).
google::protobuf::Timestamp TimestampFromSeconds(double t);
double SecondsFromTimestamp(const google::protobuf::Timestamp& ts);

// --- events ---

// The wire event of core event `e` for `device` with sequence number `seq`; its time is
// NanosFromSeconds(e.t).
void EventToProto(const Event& e, std::string_view device, uint64_t seq, locd::v1::Event* out);
// The same with the exact device time `t_ns` (the *t_ns of EventFromProto) instead of e.t:
// for records of events that came in over the wire (a double of seconds cannot hold every
// nanosecond of a unix time, so NanosFromSeconds(e.t) may differ from t_ns).
void EventToProto(const Event& e, int64_t t_ns, std::string_view device, uint64_t seq, locd::v1::Event* out);
// The core event of a wire event, checked as the server checks it: a valid time
// (NanosFromTimestamp, field "time"), a payload, and ValidateEvent (finite, plausible
// magnitudes, RSSI range). Ids are not resolved (that needs the map: core Resolve()). Sets
// *t_ns (if not null) to the event time in integer nanoseconds.
StatusOr<Event> EventFromProto(const locd::v1::Event& e, int64_t* t_ns);

// --- site maps ---

// The map of a proto SiteMap (ignores the output-only fields). INVALID_ARGUMENT for a
// storage area without constrained axis or a grid of more than 10 million tags; the rest of
// the map is validated by SiteMap::Create.
StatusOr<SiteMapSpec> SiteMapFromProto(const locd::v1::SiteMap& m);
// Replaces the map fields of *out (tags, grids, removed tags, access points, storage areas, zones);
// leaves name, revision, update_time and tag_count alone.
void SiteMapSpecToProto(const SiteMapSpec& spec, locd::v1::SiteMap* out);

// --- devices ---

locd::v1::DeviceKind DeviceKindToProto(DeviceKind k);
// INVALID_ARGUMENT "<field>: required (DEVICE_KIND_VEHICLE or DEVICE_KIND_HANDHELD)".
StatusOr<DeviceKind> DeviceKindFromProto(locd::v1::DeviceKind k, std::string_view field);

// The spec of a proto Device: the fields it sets applied onto the core defaults
// (core/filters/device_config.h); an empty filter kind stays empty (the server then takes the
// kind's default). INVALID_ARGUMENT naming the field ("device.odometry_noise.alpha: expected
// 12 values (3x4 row-major), got 3"). Values are range-checked by the server's catalog.
StatusOr<DeviceSpec> DeviceSpecFromProto(const locd::v1::Device& d);
// Sets display_name, kind and every configuration field of *out explicitly, so that the
// server builds exactly this configuration; leaves the output-only fields alone.
void DeviceSpecToProto(const DeviceSpec& spec, locd::v1::Device* out);
// The same for a bare configuration: kind and every configuration field (no display name).
void DeviceConfigToProto(const DeviceConfig& cfg, locd::v1::DeviceKind kind, locd::v1::Device* out);

// --- filters ---

// Sets kind and only the options the spec gives (particles, speed_constraint), so that the
// server keeps its defaults for the others.
void FilterSpecToProto(const FilterSpec& spec, locd::v1::FilterConfig* out);

}  // namespace locd::convert
