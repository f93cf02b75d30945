// The proto3 JSON mapping of a message (the HTTP API's bodies, server/http_api.h), written by
// walking the message's descriptor: the output of google::protobuf::util::MessageToJsonString
// with always_print_primitive_fields — lowerCamelCase json names, enums as names, 64-bit
// integers as strings, Timestamp and Duration as strings, bytes as base64, NaN/Infinity as
// strings, fields with presence only when set, repeated fields always (empty: []) — without
// its detour (serialize to binary, re-parse through a type resolver), which costs ~100 µs per
// Pose. tests/server/server_http_api_test.cc checks that both agree on every response type.
// Other well-known types (Any, Struct, wrappers...) fall back to MessageToJsonString.
//
// Thread safety: free functions; thread-safe.
#pragma once

#include <google/protobuf/message.h>

#include <string>
#include <string_view>

namespace locd::server {

void AppendProtoJson(const google::protobuf::Message& m, std::string* out);
// Appends `s` as a JSON string, quotes included, escaped as protobuf's mapping escapes (control
// characters, '"', '\\', and '<' '>' as \u003c \u003e). The one JSON string escaper of the
// server (webhook payloads, JSON log lines).
void AppendJsonString(std::string_view s, std::string* out);
std::string ProtoJson(const google::protobuf::Message& m);

}  // namespace locd::server
