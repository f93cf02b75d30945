#include "server/names.h"

#include <vector>

#include "core/common/text.h"

namespace locd::server {
namespace {

bool IsIdChar(char c) {
  return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-' || c == '_' || c == '.';
}

std::vector<std::string_view> Split(std::string_view s) {
  std::vector<std::string_view> parts;
  size_t start = 0;
  while (true) {
    const size_t slash = s.find('/', start);
    if (slash == std::string_view::npos) {
      parts.push_back(s.substr(start));
      return parts;
    }
    parts.push_back(s.substr(start, slash - start));
    start = slash + 1;
  }
}

// Returns "" iff id is valid, else what is wrong with it.
std::string IdProblem(std::string_view id) {
  if (id.empty()) return "empty id";
  if (id.size() > 63) return "id longer than 63 characters";
  if (!((id[0] >= 'a' && id[0] <= 'z') || (id[0] >= '0' && id[0] <= '9')))
    return "id '" + EscapeForMessage(id) + "' must start with a lower-case letter or digit";
  for (char c : id)
    if (!IsIdChar(c)) return "id '" + EscapeForMessage(id) + "' may contain only [a-z0-9-_.]";
  return "";
}

Status Malformed(std::string_view name, std::string_view field, std::string_view what,
                 std::string_view pattern) {
  return Status::InvalidArgument(std::string(field) + ": '" + EscapeForMessage(name, 128) + "' is not " +
                                 std::string(what) + " (expected " + std::string(pattern) + ")");
}

// Checks that `name` splits into segments matching `pattern` ("tenants", "*", ...); "*" marks
// an id. Fills `ids` with the id segments.
Status Match(std::string_view name, std::string_view field, std::string_view what,
             std::string_view pattern, std::initializer_list<std::string_view> literals,
             std::vector<std::string>* ids) {
  const auto parts = Split(name);
  if (name.empty()) return Status::InvalidArgument(std::string(field) + ": required (expected " +
                                                   std::string(pattern) + ")");
  if (parts.size() != literals.size()) return Malformed(name, field, what, pattern);
  size_t i = 0;
  for (std::string_view lit : literals) {
    if (lit == "*") {
      const std::string problem = IdProblem(parts[i]);
      if (!problem.empty())
        return Status::InvalidArgument(Malformed(name, field, what, pattern).message() + ": " + problem);
      ids->emplace_back(parts[i]);
    } else if (parts[i] != lit) {
      return Malformed(name, field, what, pattern);
    }
    ++i;
  }
  return Status::Ok();
}

}  // namespace

Status ValidateId(std::string_view id, std::string_view field) {
  if (id.empty()) return Status::InvalidArgument(std::string(field) + ": required");
  const std::string problem = IdProblem(id);
  if (!problem.empty()) return Status::InvalidArgument(std::string(field) + ": " + problem);
  return Status::Ok();
}

StatusOr<std::string> ParseTenantName(std::string_view name, std::string_view field) {
  std::vector<std::string> ids;
  LOCD_RETURN_IF_ERROR(Match(name, field, "a tenant name", "tenants/{tenant}", {"tenants", "*"}, &ids));
  return ids[0];
}

StatusOr<SiteName> ParseSiteName(std::string_view name, std::string_view field) {
  std::vector<std::string> ids;
  LOCD_RETURN_IF_ERROR(Match(name, field, "a site name", "tenants/{tenant}/sites/{site}",
                             {"tenants", "*", "sites", "*"}, &ids));
  return SiteName{ids[0], ids[1]};
}

StatusOr<SiteName> ParseSiteMapName(std::string_view name, std::string_view field) {
  std::vector<std::string> ids;
  LOCD_RETURN_IF_ERROR(Match(name, field, "a site map name", "tenants/{tenant}/sites/{site}/map",
                             {"tenants", "*", "sites", "*", "map"}, &ids));
  return SiteName{ids[0], ids[1]};
}

StatusOr<DeviceName> ParseDeviceName(std::string_view name, std::string_view field) {
  std::vector<std::string> ids;
  LOCD_RETURN_IF_ERROR(Match(name, field, "a device name",
                             "tenants/{tenant}/sites/{site}/devices/{device}",
                             {"tenants", "*", "sites", "*", "devices", "*"}, &ids));
  return DeviceName{ids[0], ids[1], ids[2]};
}

StatusOr<ApiKeyName> ParseApiKeyName(std::string_view name, std::string_view field) {
  std::vector<std::string> ids;
  LOCD_RETURN_IF_ERROR(Match(name, field, "an API key name", "tenants/{tenant}/apiKeys/{key}",
                             {"tenants", "*", "apiKeys", "*"}, &ids));
  return ApiKeyName{ids[0], ids[1]};
}

StatusOr<WebhookName> ParseWebhookName(std::string_view name, std::string_view field) {
  std::vector<std::string> ids;
  LOCD_RETURN_IF_ERROR(Match(name, field, "a webhook name", "tenants/{tenant}/sites/{site}/webhooks/{webhook}",
                             {"tenants", "*", "sites", "*", "webhooks", "*"}, &ids));
  return WebhookName{ids[0], ids[1], ids[2]};
}

std::string TenantResource(std::string_view t) { return "tenants/" + std::string(t); }
std::string SiteResource(std::string_view t, std::string_view s) {
  return TenantResource(t) + "/sites/" + std::string(s);
}
std::string SiteMapResource(std::string_view t, std::string_view s) { return SiteResource(t, s) + "/map"; }
std::string DeviceResource(std::string_view t, std::string_view s, std::string_view d) {
  return SiteResource(t, s) + "/devices/" + std::string(d);
}
std::string ApiKeyResource(std::string_view t, std::string_view k) {
  return TenantResource(t) + "/apiKeys/" + std::string(k);
}

}  // namespace locd::server
