#include "core/sim/json_schema.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <string>

#include <yaml-cpp/yaml.h>

namespace locd::sim {

const char* JsonTypeName(const nlohmann::json& j) {
  switch (j.type()) {
    case nlohmann::json::value_t::null: return "null";
    case nlohmann::json::value_t::object: return "object";
    case nlohmann::json::value_t::array: return "array";
    case nlohmann::json::value_t::string: return "string";
    case nlohmann::json::value_t::boolean: return "boolean";
    case nlohmann::json::value_t::number_integer:
    case nlohmann::json::value_t::number_unsigned:
    case nlohmann::json::value_t::number_float: return "number";
    default: return "value";
  }
}

void JsonNode::Fail(std::string_view what) const {
  throw SchemaError{where() + ": " + std::string(what)};
}

bool JsonNode::Has(std::string_view key) const {
  return j_->is_object() && j_->find(key) != j_->end();
}

JsonNode JsonNode::Get(std::string_view key) const {
  if (!j_->is_object()) Fail(std::string("expected an object, got ") + JsonTypeName(*j_));
  auto it = j_->find(key);
  std::string child = path_.empty() ? std::string(key) : path_ + "." + std::string(key);
  if (it == j_->end()) throw SchemaError{child + ": missing required field"};
  return JsonNode(*it, std::move(child));
}

std::optional<JsonNode> JsonNode::Find(std::string_view key) const {
  if (!Has(key)) {
    if (!j_->is_object() && !j_->is_null())
      Fail(std::string("expected an object, got ") + JsonTypeName(*j_));
    return std::nullopt;
  }
  return Get(key);
}

void JsonNode::CheckKeys(std::initializer_list<std::string_view> allowed) const {
  if (!j_->is_object()) Fail(std::string("expected an object, got ") + JsonTypeName(*j_));
  for (auto it = j_->begin(); it != j_->end(); ++it) {
    bool ok = false;
    for (std::string_view a : allowed) ok = ok || it.key() == a;
    if (!ok) {
      std::string child = path_.empty() ? it.key() : path_ + "." + it.key();
      throw SchemaError{child + ": unknown field"};
    }
  }
}

size_t JsonNode::size() const {
  if (!j_->is_array()) Fail(std::string("expected an array, got ") + JsonTypeName(*j_));
  return j_->size();
}

JsonNode JsonNode::At(size_t i) const {
  if (i >= size()) Fail("index " + std::to_string(i) + " out of range");
  return JsonNode((*j_)[i], path_ + "[" + std::to_string(i) + "]");
}

double JsonNode::Number() const {
  if (!j_->is_number()) Fail(std::string("expected a number, got ") + JsonTypeName(*j_));
  const double v = j_->get<double>();
  if (!std::isfinite(v)) Fail("expected a finite number");
  return v;
}

int64_t JsonNode::Int() const {
  if (j_->is_number_integer() || j_->is_number_unsigned()) {
    if (j_->is_number_unsigned() && j_->get<uint64_t>() > static_cast<uint64_t>(INT64_MAX))
      Fail("integer out of range");
    return j_->get<int64_t>();
  }
  if (j_->is_number_float()) {
    const double v = j_->get<double>();
    if (std::isfinite(v) && v == std::floor(v) && std::fabs(v) < 9e15) return static_cast<int64_t>(v);
  }
  Fail(std::string("expected an integer, got ") + (j_->is_number() ? "a fraction" : JsonTypeName(*j_)));
}

bool JsonNode::Bool() const {
  if (!j_->is_boolean()) Fail(std::string("expected true or false, got ") + JsonTypeName(*j_));
  return j_->get<bool>();
}

std::string JsonNode::String() const {
  if (!j_->is_string()) Fail(std::string("expected a string, got ") + JsonTypeName(*j_));
  return j_->get<std::string>();
}

Vec2 JsonNode::Point() const {
  if (!j_->is_array() || j_->size() != 2) Fail("expected a point [x, y]");
  return {At(0).Number(), At(1).Number()};
}

double JsonNode::NumberOr(std::string_view key, double def) const {
  auto n = Find(key);
  return n ? n->Number() : def;
}
int64_t JsonNode::IntOr(std::string_view key, int64_t def) const {
  auto n = Find(key);
  return n ? n->Int() : def;
}
bool JsonNode::BoolOr(std::string_view key, bool def) const {
  auto n = Find(key);
  return n ? n->Bool() : def;
}
std::string JsonNode::StringOr(std::string_view key, std::string def) const {
  auto n = Find(key);
  return n ? n->String() : def;
}

TextPosition PositionAt(std::string_view text, size_t offset) {
  TextPosition p;
  const size_t end = std::min(offset, text.size());
  for (size_t i = 0; i < end; ++i) {
    if (text[i] == '\n') {
      ++p.line;
      p.column = 1;
    } else {
      ++p.column;
    }
  }
  return p;
}

namespace {

StatusOr<nlohmann::json> Parse(std::string_view text, std::string_view name, int line_base) {
  try {
    return nlohmann::json::parse(text.begin(), text.end());
  } catch (const nlohmann::json::parse_error& e) {
    // e.byte is the 1-based index of the last character read, i.e. where parsing stopped.
    const size_t offset = e.byte > 0 ? e.byte - 1 : 0;
    TextPosition p = PositionAt(text, offset);
    p.line += line_base;
    // Drop nlohmann's "[json.exception.parse_error.101] parse error at line L, column C: ".
    std::string what = e.what();
    const size_t colon = what.find(": ");
    if (colon != std::string::npos && what.rfind("[json.exception", 0) == 0) what = what.substr(colon + 2);
    return Status::InvalidArgument(std::string(name) + ":" + std::to_string(p.line) + ":" +
                                   std::to_string(p.column) + ": " + what);
  } catch (const nlohmann::json::exception& e) {
    // Not a syntax error but a value nlohmann cannot hold, e.g. out_of_range.406 "number
    // overflow parsing '1e999'" (found by tests/fuzz/event_log_fuzzer). Positioned at the
    // quoted token when the text has it; the echoed token is cut short.
    std::string what = e.what();
    const size_t colon = what.find("] ");
    if (colon != std::string::npos && what.rfind("[json.exception", 0) == 0) what = what.substr(colon + 2);
    std::string where(name);
    const size_t q0 = what.find('\''), q1 = what.rfind('\'');
    const size_t at = q0 < q1 ? text.find(std::string_view(what).substr(q0 + 1, q1 - q0 - 1)) : std::string_view::npos;
    if (at != std::string_view::npos) {
      TextPosition p = PositionAt(text, at);
      where += ":" + std::to_string(p.line + line_base) + ":" + std::to_string(p.column);
    }
    if (what.size() > 120) what = what.substr(0, 120) + "...";
    return Status::InvalidArgument(where + ": " + what);
  }
}

}  // namespace

StatusOr<nlohmann::json> ParseJsonText(std::string_view text, std::string_view name) {
  return Parse(text, name, 0);
}

StatusOr<nlohmann::json> ParseJsonLine(std::string_view text, std::string_view name, int line) {
  return Parse(text, name, line - 1);
}

namespace {

nlohmann::json YamlNodeToJson(const YAML::Node& n) {
  switch (n.Type()) {
    case YAML::NodeType::Null:
    case YAML::NodeType::Undefined: return nullptr;
    case YAML::NodeType::Sequence: {
      nlohmann::json a = nlohmann::json::array();
      for (const auto& c : n) a.push_back(YamlNodeToJson(c));
      return a;
    }
    case YAML::NodeType::Map: {
      nlohmann::json o = nlohmann::json::object();
      for (const auto& kv : n) o[kv.first.Scalar()] = YamlNodeToJson(kv.second);
      return o;
    }
    case YAML::NodeType::Scalar: break;
  }
  const std::string& s = n.Scalar();
  if (n.Tag() != "?") return s;  // quoted or explicitly tagged: a string
  if (s == "~" || s == "null" || s == "Null" || s == "NULL") return nullptr;
  if (s == "true" || s == "True" || s == "TRUE") return true;
  if (s == "false" || s == "False" || s == "FALSE") return false;
  if (!s.empty()) {
    const char* b = s.c_str();
    char* end = nullptr;
    errno = 0;
    const long long i = std::strtoll(b, &end, 10);
    if (errno == 0 && end && *end == '\0') return static_cast<int64_t>(i);
    errno = 0;
    const double d = std::strtod(b, &end);
    if (errno == 0 && end && *end == '\0') return d;
  }
  return s;
}

}  // namespace

StatusOr<nlohmann::json> ParseYamlText(std::string_view text, std::string_view name) {
  try {
    const YAML::Node root = YAML::Load(std::string(text));
    return YamlNodeToJson(root);
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(std::string(name) + ":" + std::to_string(e.mark.line + 1) + ":" +
                                   std::to_string(e.mark.column + 1) + ": " + e.msg);
  }
}

}  // namespace locd::sim
