// Fuzzes the `locctl apply` file parser (clients/client/apply_file.h): arbitrary YAML/JSON
// text through ParseApplyText, then what `locctl apply` does with a parsed file before it
// calls the server: each site map through convert::SiteMapFromProto and SiteMap::Create,
// each device through convert::DeviceSpecFromProto, and a dry run of Apply.
//
// Properties beyond "no crash": a parse error names the file ("fuzz.yaml:..."); a dry run
// of a parsed file lists one action per tenant, site and device and fails nothing.
#include <string>
#include <vector>

#include "clients/client/apply_file.h"
#include "proto/convert/convert.h"
#include "tests/fuzz/fuzz_util.h"

namespace locd::fuzz {
namespace {

void TestOne(const uint8_t* data, size_t size) {
  auto spec = client::ParseApplyText(std::string(Text(data, size)), "fuzz.yaml");
  if (!spec.ok()) {
    FUZZ_CHECK(spec.status().message().rfind("fuzz.yaml", 0) == 0, "error without the file name: " + spec.status().ToString());
    return;
  }
  size_t resources = spec->tenants.size();
  for (const auto& s : spec->sites) {
    resources += 1 + s.devices.size();
    if (s.has_map) {
      auto m = convert::SiteMapFromProto(s.map);
      if (m.ok() && TagsAskedFor(*m) <= kMaxTags) (void)SiteMap::Create(*m);
    }
    for (const auto& d : s.devices) (void)convert::DeviceSpecFromProto(d.device);
  }
  std::vector<client::ApplyAction> actions;
  Status st = client::Apply(nullptr, *spec, /*dry_run=*/true, &actions);
  FUZZ_CHECK(st.ok(), "dry run failed: " + st.ToString());
  FUZZ_CHECK(actions.size() >= resources, "dry run listed " + std::to_string(actions.size()) + " actions for " +
                                              std::to_string(resources) + " resources");
}

}  // namespace
}  // namespace locd::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  locd::fuzz::TestOne(data, size);
  return 0;
}
