// The `locctl apply` file: tenants, sites with their maps, and devices, in YAML or JSON
// (JSON is read as YAML flow syntax, so both give line numbers). The format is documented in
// docs/clients.md; deploy/examples/warehouse.yaml is a complete example.
//
// Parsing is strict: unknown fields, wrong types and bad enum values are errors that name
// the file, line, column and the field path, e.g.
//   "site.yaml:14:11: sites[0].devices[1].kind: unknown device kind 'truck' (vehicle or handheld)".
//
// Applying is idempotent, like `kubectl apply`: missing tenants and sites are created, an
// existing site's map is replaced (atomically, by the server) — keeping its radio map unless
// the file's map has a radio_map (or `radio_map: none`) — missing devices are created and
// existing ones updated.
//
// Thread safety: value types and free functions.
#pragma once

#include <string>
#include <vector>

#include "clients/client/connection.h"
#include "core/common/status.h"
#include "locd/v1/admin.pb.h"
#include "locd/v1/resources.pb.h"

namespace locd::client {

struct ApplyDevice {
  std::string id;
  locd::v1::Device device;
  int line = 0;
};

struct ApplySite {
  std::string tenant;  // tenant id
  std::string id;      // site id
  locd::v1::Site site;
  bool has_map = false;
  locd::v1::SiteMap map;
  // The map names its radio_map (a radio map, or `none`). If not, replacing the map of an
  // existing site keeps the site's radio map (what `locctl calibrate --apply` stored).
  bool radio_map_declared = false;
  std::vector<ApplyDevice> devices;
  int line = 0;
  std::string name() const { return "tenants/" + tenant + "/sites/" + id; }
};

struct ApplyTenant {
  std::string id;
  locd::v1::Tenant tenant;
  int line = 0;
};

struct ApplySpec {
  std::vector<ApplyTenant> tenants;
  std::vector<ApplySite> sites;
};

// Parses apply-file text; `name` prefixes errors (usually the file name).
StatusOr<ApplySpec> ParseApplyText(const std::string& text, const std::string& name);
// Reads and parses a file (.yaml, .yml or .json).
StatusOr<ApplySpec> ParseApplyFile(const std::string& path);

// One line of what Apply() did, e.g. {"device", "tenants/a/sites/s/devices/agv-1", "created"}.
struct ApplyAction {
  std::string kind;
  std::string name;
  std::string action;  // "created", "updated", "replaced", "unchanged", "would apply"
  std::string detail;
};

// Applies the spec in file order. Stops at the first error, which names the resource.
// dry_run: only lists what would be applied (conn may then be null).
Status Apply(const Connection* conn, const ApplySpec& spec, bool dry_run,
             std::vector<ApplyAction>* actions);

// `locctl apply --prune`: deletes what lies in the file's scope but is not declared in it, so
// that the server matches the file. The scope is what the file declares, nothing wider:
//  - in every site the file declares, the devices the file does not list;
//  - in every tenant of the file's `tenants:` section, the sites the file does not declare (a
//    site deletion takes its devices and ends its streams).
// Tenants and API keys are never pruned. dry_run: lists them as "would delete" (the server is
// still read, so conn is required). Run after Apply. Stops at the first error.
Status Prune(const Connection* conn, const ApplySpec& spec, bool dry_run, std::vector<ApplyAction>* actions);

}  // namespace locd::client
