#include "server/json.h"

#include <google/protobuf/descriptor.h>
#include <google/protobuf/descriptor.pb.h>
#include <google/protobuf/duration.pb.h>
#include <google/protobuf/timestamp.pb.h>
#include <google/protobuf/util/json_util.h>
#include <google/protobuf/util/time_util.h>

#include <charconv>
#include <cmath>
#include <cstdint>

namespace locd::server {
namespace {

using google::protobuf::Descriptor;
using google::protobuf::FieldDescriptor;
using google::protobuf::Message;
using google::protobuf::Reflection;


void AppendDouble(double v, std::string* out) {
  if (std::isnan(v)) {
    *out += "\"NaN\"";
  } else if (std::isinf(v)) {
    *out += v > 0 ? "\"Infinity\"" : "\"-Infinity\"";
  } else {
    char buf[32];
    auto r = std::to_chars(buf, buf + sizeof buf, v);  // shortest that round-trips
    out->append(buf, r.ptr);
  }
}

template <class T>
void AppendInt(T v, bool quoted, std::string* out) {
  char buf[24];
  auto r = std::to_chars(buf, buf + sizeof buf, v);
  if (quoted) out->push_back('"');
  out->append(buf, r.ptr);
  if (quoted) out->push_back('"');
}

void AppendBase64(const std::string& s, std::string* out) {
  static const char kB64[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  out->push_back('"');
  size_t i = 0;
  for (; i + 2 < s.size(); i += 3) {
    const uint32_t n = (uint8_t(s[i]) << 16) | (uint8_t(s[i + 1]) << 8) | uint8_t(s[i + 2]);
    for (int k = 18; k >= 0; k -= 6) out->push_back(kB64[(n >> k) & 63]);
  }
  if (i + 1 == s.size()) {
    const uint32_t n = uint8_t(s[i]) << 16;
    *out += {kB64[(n >> 18) & 63], kB64[(n >> 12) & 63], '=', '='};
  } else if (i + 2 == s.size()) {
    const uint32_t n = (uint8_t(s[i]) << 16) | (uint8_t(s[i + 1]) << 8);
    *out += {kB64[(n >> 18) & 63], kB64[(n >> 12) & 63], kB64[(n >> 6) & 63], '='};
  }
  out->push_back('"');
}

void AppendMessage(const Message& m, std::string* out);

// One value of `f` (element `index` if repeated, else -1).
void AppendValue(const Message& m, const Reflection* r, const FieldDescriptor* f, int index, std::string* out) {
  const bool rep = index >= 0;
  switch (f->cpp_type()) {
    case FieldDescriptor::CPPTYPE_INT32:
      AppendInt(rep ? r->GetRepeatedInt32(m, f, index) : r->GetInt32(m, f), false, out);
      break;
    case FieldDescriptor::CPPTYPE_UINT32:
      AppendInt(rep ? r->GetRepeatedUInt32(m, f, index) : r->GetUInt32(m, f), false, out);
      break;
    case FieldDescriptor::CPPTYPE_INT64:
      AppendInt(rep ? r->GetRepeatedInt64(m, f, index) : r->GetInt64(m, f), true, out);
      break;
    case FieldDescriptor::CPPTYPE_UINT64:
      AppendInt(rep ? r->GetRepeatedUInt64(m, f, index) : r->GetUInt64(m, f), true, out);
      break;
    case FieldDescriptor::CPPTYPE_DOUBLE:
      AppendDouble(rep ? r->GetRepeatedDouble(m, f, index) : r->GetDouble(m, f), out);
      break;
    case FieldDescriptor::CPPTYPE_FLOAT: {
      // As protobuf: the shortest decimal that round-trips the float.
      const float v = rep ? r->GetRepeatedFloat(m, f, index) : r->GetFloat(m, f);
      if (std::isnan(v) || std::isinf(v)) {
        AppendDouble(v, out);
      } else {
        char buf[32];
        auto res = std::to_chars(buf, buf + sizeof buf, v);
        out->append(buf, res.ptr);
      }
      break;
    }
    case FieldDescriptor::CPPTYPE_BOOL:
      *out += (rep ? r->GetRepeatedBool(m, f, index) : r->GetBool(m, f)) ? "true" : "false";
      break;
    case FieldDescriptor::CPPTYPE_ENUM: {
      const int v = rep ? r->GetRepeatedEnumValue(m, f, index) : r->GetEnumValue(m, f);
      const auto* ev = f->enum_type()->FindValueByNumber(v);
      if (ev != nullptr) AppendJsonString(ev->name(), out);
      else AppendInt(v, false, out);
      break;
    }
    case FieldDescriptor::CPPTYPE_STRING: {
      std::string scratch;
      const std::string& v = rep ? r->GetRepeatedStringReference(m, f, index, &scratch)
                                 : r->GetStringReference(m, f, &scratch);
      if (f->type() == FieldDescriptor::TYPE_BYTES) AppendBase64(v, out);
      else AppendJsonString(v, out);
      break;
    }
    case FieldDescriptor::CPPTYPE_MESSAGE:
      AppendMessage(rep ? r->GetRepeatedMessage(m, f, index) : r->GetMessage(m, f), out);
      break;
  }
}

void AppendMessage(const Message& m, std::string* out) {
  const Descriptor* d = m.GetDescriptor();
  if (d->full_name() == "google.protobuf.Timestamp") {
    AppendJsonString(google::protobuf::util::TimeUtil::ToString(static_cast<const google::protobuf::Timestamp&>(m)), out);
    return;
  }
  if (d->full_name() == "google.protobuf.Duration") {
    AppendJsonString(google::protobuf::util::TimeUtil::ToString(static_cast<const google::protobuf::Duration&>(m)), out);
    return;
  }
  if (d->file()->name().rfind("google/protobuf/", 0) == 0 || d->options().map_entry()) {
    google::protobuf::util::JsonPrintOptions o;  // other well-known types: the library
    o.always_print_primitive_fields = true;
    std::string s;
    if (!google::protobuf::util::MessageToJsonString(m, &s, o).ok()) s = "{}";
    *out += s;
    return;
  }
  const Reflection* r = m.GetReflection();
  out->push_back('{');
  bool first = true;
  for (int i = 0; i < d->field_count(); ++i) {
    const FieldDescriptor* f = d->field(i);
    if (f->is_map()) {
      // map<K, V>: an object keyed by the key's text.
      if (!first) out->push_back(',');
      first = false;
      AppendJsonString(f->json_name(), out);
      out->push_back(':');
      out->push_back('{');
      const int n = r->FieldSize(m, f);
      for (int k = 0; k < n; ++k) {
        const Message& e = r->GetRepeatedMessage(m, f, k);
        const FieldDescriptor* kf = e.GetDescriptor()->field(0);
        const FieldDescriptor* vf = e.GetDescriptor()->field(1);
        if (k) out->push_back(',');
        std::string key;
        AppendValue(e, e.GetReflection(), kf, -1, &key);
        if (key.front() != '"') key = "\"" + key + "\"";
        *out += key;
        out->push_back(':');
        AppendValue(e, e.GetReflection(), vf, -1, out);
      }
      out->push_back('}');
      continue;
    }
    if (f->is_repeated()) {
      if (!first) out->push_back(',');
      first = false;
      AppendJsonString(f->json_name(), out);
      out->push_back(':');
      out->push_back('[');
      const int n = r->FieldSize(m, f);
      for (int k = 0; k < n; ++k) {
        if (k) out->push_back(',');
        AppendValue(m, r, f, k, out);
      }
      out->push_back(']');
      continue;
    }
    if (f->has_presence() && !r->HasField(m, f)) continue;  // messages, optional, oneof members
    if (!first) out->push_back(',');
    first = false;
    AppendJsonString(f->json_name(), out);
    out->push_back(':');
    AppendValue(m, r, f, -1, out);
  }
  out->push_back('}');
}

}  // namespace

void AppendProtoJson(const Message& m, std::string* out) { AppendMessage(m, out); }

std::string ProtoJson(const Message& m) {
  std::string out;
  out.reserve(m.ByteSizeLong() * 5 / 2 + 64);  // JSON is ~2.3x the wire size: no regrowth
  AppendMessage(m, &out);
  return out;
}

void AppendJsonString(std::string_view s, std::string* out) {
  static const char kHex[] = "0123456789abcdef";
  out->push_back('"');
  for (unsigned char c : s) {
    switch (c) {
      case '"': *out += "\\\""; break;
      case '\\': *out += "\\\\"; break;
      case '\n': *out += "\\n"; break;
      case '\r': *out += "\\r"; break;
      case '\t': *out += "\\t"; break;
      case '\b': *out += "\\b"; break;
      case '\f': *out += "\\f"; break;
      default:
        if (c < 0x20 || c == '<' || c == '>') {  // as protobuf: no "</script>" in a body
          *out += "\\u00";
          out->push_back(kHex[c >> 4]);
          out->push_back(kHex[c & 15]);
        } else {
          out->push_back(static_cast<char>(c));
        }
    }
  }
  out->push_back('"');
}

}  // namespace locd::server
