#include "clients/client/convert.h"

#include <google/protobuf/util/json_util.h>
#include <google/protobuf/util/time_util.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>

namespace locd::client {

namespace v1 = locd::v1;

int64_t NowNanos() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string FormatTimestamp(const google::protobuf::Timestamp& ts) {
  std::time_t secs = static_cast<std::time_t>(ts.seconds());
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[64];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  char frac[16];
  std::snprintf(frac, sizeof frac, ".%09dZ", ts.nanos());
  return std::string(buf) + frac;
}

StatusOr<google::protobuf::Timestamp> ParseTime(std::string_view text, std::string_view field) {
  std::string s(text);
  auto bad = [&](const std::string& why) {
    return Status::InvalidArgument(std::string(field) + ": '" + s + "' " + why);
  };
  if (s.empty()) return bad("is empty");
  // Plain seconds since the epoch.
  if (std::all_of(s.begin(), s.end(),
                  [](char c) { return std::isdigit(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == '+' || c == 'e' || c == 'E'; })) {
    try {
      size_t used = 0;
      double v = std::stod(s, &used);
      if (used != s.size() || !std::isfinite(v)) return bad("is not a number");
      if (v < 0) return bad("is before 1970");
      return convert::TimestampFromSeconds(v);
    } catch (...) {
      return bad("is not a number");
    }
  }
  google::protobuf::Timestamp ts;
  if (!google::protobuf::util::TimeUtil::FromString(s, &ts))
    return bad("is neither seconds since the epoch nor RFC 3339 (2024-05-01T12:00:00Z)");
  return ts;
}

std::string SiteName(std::string_view tenant, std::string_view site) {
  return "tenants/" + std::string(tenant) + "/sites/" + std::string(site);
}

std::string DeviceName(std::string_view site_name, std::string_view device) {
  return std::string(site_name) + "/devices/" + std::string(device);
}

Status ParseSiteName(std::string_view name, std::string_view field, std::string* tenant,
                     std::string* site) {
  auto bad = [&] {
    return Status::InvalidArgument(std::string(field) + ": '" + std::string(name) +
                                   "' is not a site name (tenants/{tenant}/sites/{site})");
  };
  constexpr std::string_view kT = "tenants/";
  if (name.substr(0, kT.size()) != kT) return bad();
  std::string_view rest = name.substr(kT.size());
  size_t slash = rest.find('/');
  if (slash == std::string_view::npos || slash == 0) return bad();
  std::string_view t = rest.substr(0, slash);
  rest.remove_prefix(slash + 1);
  constexpr std::string_view kS = "sites/";
  if (rest.substr(0, kS.size()) != kS) return bad();
  std::string_view s = rest.substr(kS.size());
  if (s.empty() || s.find('/') != std::string_view::npos) return bad();
  if (tenant) *tenant = std::string(t);
  if (site) *site = std::string(s);
  return Status::Ok();
}

namespace {
std::string Lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}
}  // namespace

std::string KindName(v1::DeviceKind k) {
  switch (k) {
    case v1::DEVICE_KIND_VEHICLE: return "vehicle";
    case v1::DEVICE_KIND_HANDHELD: return "handheld";
    default: return "unspecified";
  }
}

StatusOr<v1::DeviceKind> ParseKind(std::string_view s, std::string_view field) {
  const std::string l = Lower(s);
  if (l == "vehicle" || l == "device_kind_vehicle") return v1::DEVICE_KIND_VEHICLE;
  if (l == "handheld" || l == "device_kind_handheld") return v1::DEVICE_KIND_HANDHELD;
  if (l.empty() || l == "any" || l == "all") return v1::DEVICE_KIND_UNSPECIFIED;
  return Status::InvalidArgument(std::string(field) + ": unknown device kind '" + std::string(s) +
                                 "' (vehicle or handheld)");
}

std::string StatusName(v1::TrackStatus s) {
  switch (s) {
    case v1::TRACK_STATUS_INITIALIZING: return "initializing";
    case v1::TRACK_STATUS_TRACKING: return "tracking";
    case v1::TRACK_STATUS_DIVERGED: return "diverged";
    default: return "unspecified";
  }
}

std::string ToJson(const google::protobuf::Message& m) {
  google::protobuf::util::JsonPrintOptions o;
  o.preserve_proto_field_names = true;
  o.always_print_primitive_fields = true;
  std::string out;
  (void)google::protobuf::util::MessageToJsonString(m, &out, o);
  return out;
}

}  // namespace locd::client
