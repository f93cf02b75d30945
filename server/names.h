// Resource names of the locd API (Google AIP-122):
//   tenants/{tenant}
//   tenants/{tenant}/sites/{site}
//   tenants/{tenant}/sites/{site}/map
//   tenants/{tenant}/sites/{site}/devices/{device}
//   tenants/{tenant}/apiKeys/{key}
//   tenants/{tenant}/sites/{site}/webhooks/{webhook}
// An id is 1..63 characters of [a-z0-9-_.], starting with a letter or a digit.
//
// Parse* functions return INVALID_ARGUMENT naming the request field, e.g.
// "name: 'tenants/a/site/b' is not a site name (expected tenants/{tenant}/sites/{site})".
//
// Thread safety: free functions over values; thread-safe.
#pragma once

#include <string>
#include <string_view>

#include "core/common/status.h"

namespace locd::server {

// Returns OK iff `id` is a valid resource id; otherwise INVALID_ARGUMENT naming `field`.
Status ValidateId(std::string_view id, std::string_view field);

struct SiteName {
  std::string tenant;
  std::string site;
};
struct DeviceName {
  std::string tenant;
  std::string site;
  std::string device;
};
struct ApiKeyName {
  std::string tenant;
  std::string key;
};
struct WebhookName {
  std::string tenant;
  std::string site;
  std::string webhook;
};

StatusOr<std::string> ParseTenantName(std::string_view name, std::string_view field);
StatusOr<SiteName> ParseSiteName(std::string_view name, std::string_view field);
StatusOr<SiteName> ParseSiteMapName(std::string_view name, std::string_view field);
StatusOr<DeviceName> ParseDeviceName(std::string_view name, std::string_view field);
StatusOr<ApiKeyName> ParseApiKeyName(std::string_view name, std::string_view field);
StatusOr<WebhookName> ParseWebhookName(std::string_view name, std::string_view field);

std::string TenantResource(std::string_view tenant);
std::string SiteResource(std::string_view tenant, std::string_view site);
std::string SiteMapResource(std::string_view tenant, std::string_view site);
std::string DeviceResource(std::string_view tenant, std::string_view site, std::string_view device);
std::string ApiKeyResource(std::string_view tenant, std::string_view key);

}  // namespace locd::server
