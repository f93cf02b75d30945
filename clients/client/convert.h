// CLI helpers of the client library: wall-clock time, parsing and printing of times, resource
// names, enum names, proto -> JSON. The conversions between core types and locd.v1 messages
// (timestamps, events, maps, devices) are in proto/convert/convert.h (namespace locd::convert),
// the same code the server uses.
//
// Thread safety: free functions over values.
#pragma once

#include <google/protobuf/message.h>
#include <google/protobuf/timestamp.pb.h>

#include <cstdint>
#include <string>
#include <string_view>

#include "core/common/status.h"
#include "locd/v1/resources.pb.h"
#include "proto/convert/convert.h"

namespace locd::client {

// Wall clock now, as integer nanoseconds since the epoch.
int64_t NowNanos();
// RFC 3339 with nanoseconds, UTC ("2024-05-01T12:00:00.003Z"); and parsing of it or of plain
// seconds since the epoch ("1714564800.5"). INVALID_ARGUMENT naming `field` on failure.
std::string FormatTimestamp(const google::protobuf::Timestamp& ts);
StatusOr<google::protobuf::Timestamp> ParseTime(std::string_view text, std::string_view field);

// Names.
std::string SiteName(std::string_view tenant, std::string_view site);
std::string DeviceName(std::string_view site_name, std::string_view device);
// Splits "tenants/{t}/sites/{s}" (INVALID_ARGUMENT naming `field` otherwise).
Status ParseSiteName(std::string_view name, std::string_view field, std::string* tenant,
                     std::string* site);

// Enum names: "vehicle" / "handheld", "tracking", ... and back (case-insensitive; accepts the
// proto names too). INVALID_ARGUMENT names `field`.
std::string KindName(locd::v1::DeviceKind k);
StatusOr<locd::v1::DeviceKind> ParseKind(std::string_view s, std::string_view field);
std::string StatusName(locd::v1::TrackStatus s);

// Message -> JSON with the proto field names (snake_case), defaults included, one line.
std::string ToJson(const google::protobuf::Message& m);

}  // namespace locd::client
