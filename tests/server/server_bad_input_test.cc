// The bad-input contract (docs/api.md "Bad input"): a table of bad requests over every
// service, sent through a real gRPC client (the generic stub, requests written as proto JSON)
// to a real LocdServer on loopback. Every row asserts the status code and a message naming
// what was wrong; after every row the daemon is still SERVING and the state it answers with
// (tenants, sites, maps, devices, poses, keys, stats) is byte for byte unchanged.
#include <google/protobuf/util/json_util.h>
#include <grpcpp/generic/generic_stub.h>

#include <sstream>

#include "tests/server/test_server.h"

namespace locd::testing {
namespace {

using grpc::StatusCode;

enum class Key { kGlobal, kAdmin, kIngest, kRead, kOtherAdmin, kNone };

struct Row {
  const char* method;  // "locd.v1.Admin/CreateSite"
  Key key;
  std::string json;    // the request, proto JSON
  StatusCode code;
  const char* text;    // a substring of the message (the field or the reason)
  const char* x_tenant = nullptr;
};

std::string Site() { return "tenants/acme/sites/hall"; }
std::string Dev(const std::string& d) { return Site() + "/devices/" + d; }

// One event for acme's hall. Rows use seq 100 for agv-1 (past its 5): not a resend, which is dropped unread.
std::string Batch(const std::string& device, uint64_t seq, const std::string& time, const std::string& payload) {
  std::string e = "{\"device\":\"" + device + "\",\"seq\":\"" + std::to_string(seq) + "\"";
  if (!time.empty()) e += ",\"time\":\"" + time + "\"";
  if (!payload.empty()) e += "," + payload;
  return "{\"site\":\"" + Site() + "\",\"events\":[" + e + "}]}";
}
std::string Odo(const std::string& dx) {
  return Batch("agv-1", 100, "1970-01-01T00:00:01Z", "\"odometry\":{\"dx\":" + dx + "}");
}
std::string Map(const std::string& body) { return "{\"map\":{\"name\":\"" + Site() + "/map\"," + body + "}}"; }
std::string NewSite(const std::string& map_body) {
  return "{\"parent\":\"tenants/acme\",\"site_id\":\"s2\",\"map\":{" + map_body + "}}";
}
std::string NewDevice(const std::string& body, const std::string& kind = "DEVICE_KIND_VEHICLE") {
  return "{\"parent\":\"" + Site() + "\",\"device_id\":\"new-1\",\"device\":{\"kind\":\"" + kind + "\"" +
         (body.empty() ? "" : "," + body) + "}}";
}
std::string Pose(const std::string& extra, const std::string& cov = "[0.01,0,0,0,0.01,0,0,0,0.01]") {
  return "{\"device\":\"" + Dev("agv-1") + "\",\"x\":1,\"y\":1,\"covariance\":" + cov +
         (extra.empty() ? "" : "," + extra) + "}";
}
std::string ManyTags(int n) {
  std::string s = "\"rfid\":{\"tag_ids\":[";
  for (int i = 0; i < n; ++i) s += std::string(i ? "," : "") + "\"T0-0\"";
  return s + "]}";
}
std::string ManyEvents(int n) {
  std::string s = "{\"site\":\"" + Site() + "\",\"events\":[";
  for (int i = 1; i <= n; ++i)
    s += std::string(i > 1 ? "," : "") + "{\"device\":\"agv-1\",\"seq\":\"" + std::to_string(i) +
         "\",\"time\":\"1970-01-01T00:00:01Z\",\"odometry\":{\"dx\":0.1}}";
  return s + "]}";
}

const std::string k2200 = "2200-01-01T00:00:00Z";

std::vector<Row> Rows() {
  const auto A = Key::kAdmin, G = Key::kGlobal, I = Key::kIngest, R = Key::kRead, O = Key::kOtherAdmin,
             N = Key::kNone;
  const auto IA = StatusCode::INVALID_ARGUMENT, NF = StatusCode::NOT_FOUND, PD = StatusCode::PERMISSION_DENIED,
             AE = StatusCode::ALREADY_EXISTS, UA = StatusCode::UNAUTHENTICATED, RE = StatusCode::RESOURCE_EXHAUSTED,
             FP = StatusCode::FAILED_PRECONDITION;
  const std::string grid = "\"tag_grids\":[{\"id_prefix\":\"G\",\"pitch\":1,\"rows\":2,\"cols\":2}]";
  return {
      // ---- Admin: tenants
      {"locd.v1.Admin/CreateTenant", G, R"({"tenant_id":""})", IA, "tenant_id: required"},
      {"locd.v1.Admin/CreateTenant", G, R"({"tenant_id":"Bad"})", IA, "tenant_id: id 'Bad' must start"},
      {"locd.v1.Admin/CreateTenant", G, R"({"tenant_id":"-x"})", IA, "tenant_id: id '-x' must start"},
      {"locd.v1.Admin/CreateTenant", G, R"({"tenant_id":"a/b"})", IA, "may contain only [a-z0-9-_.]"},
      {"locd.v1.Admin/CreateTenant", G, "{\"tenant_id\":\"" + std::string(64, 'a') + "\"}", IA, "longer than 63"},
      {"locd.v1.Admin/CreateTenant", G, R"({"tenant_id":"a\nb"})", IA, "a\\nb"},
      {"locd.v1.Admin/CreateTenant", G, R"({"tenant_id":"acme"})", AE, "tenant 'tenants/acme' already exists"},
      {"locd.v1.Admin/CreateTenant", A, R"({"tenant_id":"new1"})", PD, ""},
      {"locd.v1.Admin/CreateTenant", N, R"({"tenant_id":"new1"})", UA, "authorization"},
      {"locd.v1.Admin/CreateTenant", G, R"({"tenant_id":"q1","tenant":{"quota":{"max_sites":"-1"}}})", IA,
       "tenant: quota.max_sites: must be >= 0"},
      {"locd.v1.Admin/GetTenant", R, R"({"name":"acme"})", IA, "name: 'acme' is not a tenant name"},
      {"locd.v1.Admin/GetTenant", R, R"({"name":"tenants/other"})", PD, ""},
      {"locd.v1.Admin/GetTenant", G, R"({"name":"tenants/nope"})", NF, "tenant 'tenants/nope' not found"},
      {"locd.v1.Admin/GetTenant", R, R"({"name":"tenants/acme/x"})", IA, "name"},
      {"locd.v1.Admin/ListTenants", R, R"({"page_size":-1})", IA, "page_size: must be >= 0"},
      {"locd.v1.Admin/DeleteTenant", A, R"({"name":"tenants/acme"})", PD, ""},
      {"locd.v1.Admin/DeleteTenant", G, R"({"name":"tenants/nope"})", NF, "not found"},
      {"locd.v1.Admin/DeleteTenant", G, R"({"name":""})", IA, "name: required"},
      {"locd.v1.Admin/SetTenantQuota", A, R"({"name":"tenants/acme","quota":{"max_devices":"1"}})", PD, ""},
      {"locd.v1.Admin/SetTenantQuota", G, R"({"name":"tenants/acme","quota":{"max_devices":"-5"}})", IA,
       "quota.max_devices: must be >= 0"},
      {"locd.v1.Admin/SetTenantQuota", G, R"({"name":"tenants/nope","quota":{}})", NF, "not found"},
      // ---- Admin: sites and maps
      {"locd.v1.Admin/CreateSite", A, R"({"parent":"tenants/acme","site_id":""})", IA, "site_id: required"},
      {"locd.v1.Admin/CreateSite", A, R"({"parent":"tenants/acme","site_id":"hall"})", AE, "already exists"},
      {"locd.v1.Admin/CreateSite", A, R"({"parent":"tenants/other","site_id":"s2"})", PD, ""},
      {"locd.v1.Admin/CreateSite", A, R"({"parent":"acme","site_id":"s2"})", IA, "parent"},
      {"locd.v1.Admin/CreateSite", I, R"({"parent":"tenants/acme","site_id":"s2"})", PD, ""},
      {"locd.v1.Admin/CreateSite", R, R"({"parent":"tenants/acme","site_id":"s2"})", PD, ""},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("tag_grids":[{"pitch":0,"rows":1,"cols":1}])"), IA,
       "tag_grids[0]"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("tag_grids":[{"pitch":1,"rows":-1,"cols":1}])"), IA,
       "rows and cols must be > 0"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("tags":[{"id":"","x":0,"y":0}])"), IA, "id must not be empty"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("tags":[{"id":"t","x":1e300,"y":0}])"), IA,
       "position must be finite and within +-1e6 m"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("tags":[{"id":"t","x":0,"y":0},{"id":"t","x":1,"y":0}])"), IA,
       "duplicate tag id"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("access_points":[{"id":"a","x":0,"y":0,"a_dbm":-40,"n":0,"r_db2":1}])"),
       IA, "n must be > 0"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("access_points":[{"id":"a","x":0,"y":0,"a_dbm":-40,"n":2,"r_db2":0}])"),
       IA, "r_db2 must be > 0"},
      {"locd.v1.Admin/CreateSite", A,
       NewSite(R"("access_points":[{"id":"a","n":2,"r_db2":1},{"id":"a","n":2,"r_db2":1}])"), IA,
       "duplicate access point id"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("storage_areas":[{"id":"s","xmin":2,"xmax":1,"ymin":0,"ymax":1,"sigma":1,"constrained":"CONSTRAINED_AXIS_VX"}])"),
       IA, "need xmin < xmax"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("storage_areas":[{"id":"s","xmin":0,"xmax":1,"ymin":0,"ymax":1,"sigma":0,"constrained":"CONSTRAINED_AXIS_VY"}])"),
       IA, "sigma must be > 0"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("storage_areas":[{"id":"s","xmin":0,"xmax":1,"ymin":0,"ymax":1,"sigma":1}])"),
       IA, "storage_areas[0] (id 's').constrained: required"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("zones":[{"id":"z","polygon":[{"x":0,"y":0},{"x":1,"y":0}]}])"), IA,
       "3 vertices"},
      {"locd.v1.Admin/CreateSite", A,
       NewSite(R"("zones":[{"id":"z","polygon":[{"x":0,"y":0},{"x":1,"y":0},{"x":0,"y":1},{"x":1,"y":1}]}])"), IA,
       "self-intersecting"},
      {"locd.v1.Admin/CreateSite", A,
       NewSite(R"("zones":[{"id":"z","polygon":[{"x":0,"y":0},{"x":1,"y":0},{"x":2,"y":0}]}])"), IA, "no area"},
      {"locd.v1.Admin/CreateSite", A,
       NewSite(R"("zones":[{"id":"","polygon":[{"x":0,"y":0},{"x":1,"y":0},{"x":0,"y":1}]}])"), IA,
       "id must not be empty"},
      {"locd.v1.Admin/CreateSite", A,
       NewSite(R"("zones":[{"id":"z","polygon":[{"x":0,"y":0},{"x":1,"y":0},{"x":0,"y":1}]},{"id":"z","polygon":[{"x":0,"y":0},{"x":1,"y":0},{"x":0,"y":1}]}])"),
       IA, "duplicate zone id"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("tag_grids":[{"pitch":0.1,"rows":2000,"cols":2000}])"), RE,
       "quota max_map_tags (2000000) exceeded"},
      {"locd.v1.Admin/CreateSite", A, NewSite(R"("tag_grids":[{"pitch":0.1,"rows":5000,"cols":5000}])"), RE,
       "map.tag_grids[0]: more than 10 million tags"},
      {"locd.v1.Admin/GetSite", R, R"({"name":"tenants/acme/sites/nope"})", NF, "not found"},
      {"locd.v1.Admin/GetSite", R, R"({"name":"tenants/acme/sites/"})", IA, "name"},
      {"locd.v1.Admin/ListSites", R, R"({"parent":"tenants/other"})", PD, ""},
      {"locd.v1.Admin/ListSites", R, R"({"parent":"tenants/acme","page_size":-3})", IA, "page_size"},
      {"locd.v1.Admin/DeleteSite", A, R"({"name":"tenants/acme/sites/nope"})", NF, "not found"},
      {"locd.v1.Admin/DeleteSite", R, "{\"name\":\"" + Site() + "\"}", PD, ""},
      {"locd.v1.Admin/GetSiteMap", R, R"({"name":"tenants/acme/sites/nope/map"})", NF, "not found"},
      {"locd.v1.Admin/GetSiteMap", R, R"({"name":"tenants/acme"})", IA, "name"},
      {"locd.v1.Admin/ReplaceSiteMap", A, R"({"map":{"name":""}})", IA, "map.name: required"},
      {"locd.v1.Admin/ReplaceSiteMap", A, Map(R"("tag_grids":[{"pitch":-1,"rows":1,"cols":1}])"), IA,
       "pitch must be > 0"},
      {"locd.v1.Admin/ReplaceSiteMap", A, R"({"map":{"name":"tenants/other/sites/hall/map"}})", PD, ""},
      {"locd.v1.Admin/ReplaceSiteMap", A, Map(R"("tags":[{"id":"t","x":"NaN","y":0}])"), IA, "position"},
      {"locd.v1.Admin/ReplaceSiteMap", I, Map(grid), PD, ""},
      // ---- Admin: devices
      {"locd.v1.Admin/CreateDevice", A, NewDevice("", "DEVICE_KIND_UNSPECIFIED"), IA, "device.kind: required"},
      {"locd.v1.Admin/CreateDevice", A,
       "{\"parent\":\"" + Site() + "\",\"device_id\":\"Agv\",\"device\":{\"kind\":\"DEVICE_KIND_VEHICLE\"}}", IA,
       "device_id"},
      {"locd.v1.Admin/CreateDevice", A,
       "{\"parent\":\"" + Site() + "\",\"device_id\":\"agv-1\",\"device\":{\"kind\":\"DEVICE_KIND_VEHICLE\"}}", AE,
       "already exists"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("filter":{"kind":"nope"})"), IA, "nope"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("rfid_reader":{"radius":-1})"), IA,
       "rfid_reader.radius: must be finite and > 0"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("rfid_reader":{"radius":1e5})"), IA,
       "rfid_reader.radius: must be <= 10"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("rfid_reader":{"shape":"DETECTION_SHAPE_RECTANGLE","width":0,"height":1})"),
       IA, "rfid_reader.width"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("rfid_reader":{"shape":99})"), IA,
       "rfid_reader.shape: unknown value 99"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("rfid_reader":{"measurement_covariance":[1,0,0]})"), IA,
       "expected 4 values"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("rfid_reader":{"measurement_covariance":[1,0,0,-1]})"), IA,
       "measurement_covariance: not positive definite"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("rfid_reader":{"antenna_x":1000})"), IA,
       "rfid_reader.antenna: offset"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("odometry_noise":{"alpha":[1,2,3,4,5]})"), IA,
       "expected 12 values"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("odometry_noise":{"alpha":[-1,0,0,0,0,0,0,0,0,0,0,0]})"), IA,
       "odometry_noise.alpha[0]: must be finite and >= 0"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("odometry_noise":{"alpha":[1e9,0,0,0,0,0,0,0,0,0,0,0]})"), IA,
       "odometry_noise.alpha[0]: must be <= 1e+06"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("imu_noise":{"p_diag":[1,1]})"), IA, "expected 3 values"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("imu_noise":{"sigma0_diag":[0,1,1,1,1]})"), IA,
       "imu_noise.sigma0_diag[0]"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("imu_noise":{"nominal_dt":100})"), IA,
       "imu_noise.nominal_dt: must be <= 10"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("filter":{"kind":"pf","particles":0})"), IA,
       "filter.particles: must be in [1, "},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("filter":{"kind":"pf","particles":50000})"), RE,
       "quota max_particles (10000) exceeded"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("filter":{"kind":"pf","particles":1000000})"), IA,
       "filter.particles: must be <= 100000"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("filter":{"kind":"pf_wifi","particles":50000})"), RE,
       "quota max_particles (10000) exceeded"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("filter":{"kind":"cekf","miss_reads":0})"), IA,
       "filter.miss_reads"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("filter":{"kind":"ekf_wifi_bias","wifi_bias_fraction":1.2})"), IA,
       "filter.wifi_bias_fraction: must be in [0, 1)"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("filter":{"kind":"ekf_wifi_bias","wifi_bias_corr_m":-1})"), IA,
       "filter.wifi_bias_corr_m"},
      {"locd.v1.Admin/CreateDevice", A, NewDevice(R"("filter":{"kind":"ekf_wifi","wifi_gate_chi2":-3})"), IA,
       "filter.wifi_gate_chi2"},
      {"locd.v1.Admin/CreateDevice", A,
       R"({"parent":"tenants/other/sites/hall","device_id":"x","device":{"kind":"DEVICE_KIND_VEHICLE"}})", PD, ""},
      {"locd.v1.Admin/CreateDevice", A,
       R"({"parent":"tenants/acme/sites/nope","device_id":"x","device":{"kind":"DEVICE_KIND_VEHICLE"}})", NF,
       "not found"},
      {"locd.v1.Admin/CreateDevice", I, NewDevice(""), PD, ""},
      {"locd.v1.Admin/GetDevice", R, "{\"name\":\"" + Dev("nope") + "\"}", NF, "not found"},
      {"locd.v1.Admin/GetDevice", R, R"({"name":"tenants/acme/devices/agv-1"})", IA, "name"},
      {"locd.v1.Admin/ListDevices", R, R"({"parent":"tenants/other/sites/hall"})", PD, ""},
      {"locd.v1.Admin/UpdateDevice", A, "{\"device\":{\"name\":\"" + Dev("nope") + "\",\"kind\":\"DEVICE_KIND_VEHICLE\"}}",
       NF, "not found"},
      {"locd.v1.Admin/UpdateDevice", A,
       "{\"device\":{\"name\":\"" + Dev("agv-1") + "\",\"kind\":\"DEVICE_KIND_VEHICLE\",\"rfid_reader\":{\"radius\":-2}}}",
       IA, "rfid_reader.radius"},
      {"locd.v1.Admin/UpdateDevice", A,
       "{\"device\":{\"name\":\"" + Dev("agv-1") + "\"},\"update_mask\":\"no_such_field\"}", IA, "update_mask"},
      {"locd.v1.Admin/DeleteDevice", A, "{\"name\":\"" + Dev("nope") + "\"}", NF, "not found"},
      {"locd.v1.Admin/DeleteDevice", R, "{\"name\":\"" + Dev("agv-1") + "\"}", PD, ""},
      // ---- Admin: poses
      {"locd.v1.Admin/SetPose", A, Pose("", "[1,0,0,0,1,0,0,0]"), IA, "covariance: expected 9 values"},
      {"locd.v1.Admin/SetPose", A, Pose("", "[\"NaN\",0,0,0,1,0,0,0,1]"), IA, "covariance[0]: not finite"},
      {"locd.v1.Admin/SetPose", A, Pose("", "[1e12,0,0,0,1e12,0,0,0,1]"), IA, "covariance[0]: must be within +-1e6"},
      {"locd.v1.Admin/SetPose", A, Pose("", "[1,0,0,0,-1,0,0,0,1]"), IA, "positive definite"},
      {"locd.v1.Admin/SetPose", A, Pose("\"theta\":\"NaN\""), IA, "theta: not finite"},
      {"locd.v1.Admin/SetPose", A,
       "{\"device\":\"" + Dev("agv-1") + "\",\"x\":1e7,\"y\":1,\"covariance\":[1,0,0,0,1,0,0,0,1]}", IA, "x, y"},
      {"locd.v1.Admin/SetPose", A, Pose("\"time\":\"" + k2200 + "\""), IA, "--max-clock-skew"},
      {"locd.v1.Admin/SetPose", A,
       "{\"device\":\"" + Dev("nope") + "\",\"covariance\":[1,0,0,0,1,0,0,0,1]}", NF, "not found"},
      {"locd.v1.Admin/SetPose", I, Pose(""), PD, ""},
      {"locd.v1.Admin/ResetDevice", A, "{\"name\":\"" + Dev("agv-1") + "\",\"keep_pose\":true,\"pose_time\":\"" + k2200 + "\"}",
       IA, "pose_time"},
      {"locd.v1.Admin/ResetDevice", A, "{\"name\":\"" + Dev("nope") + "\"}", NF, "not found"},
      {"locd.v1.Admin/ResetDevice", R, "{\"name\":\"" + Dev("agv-1") + "\"}", PD, ""},
      {"locd.v1.Admin/CalibrateRssi", A, "{\"site\":\"" + Site() + "\"}", IA, "samples"},
      {"locd.v1.Admin/CalibrateRssi", R, "{\"site\":\"" + Site() + "\"}", PD, ""},
      // ---- Admin: keys and backup
      {"locd.v1.Admin/CreateApiKey", A, R"({"parent":"tenants/acme","api_key":{}})", IA, "api_key.role"},
      {"locd.v1.Admin/CreateApiKey", A, R"({"parent":"tenants/other","api_key":{"role":"ROLE_READ"}})", PD, ""},
      {"locd.v1.Admin/CreateApiKey", G, R"({"parent":"tenants/nope","api_key":{"role":"ROLE_READ"}})", NF,
       "not found"},
      {"locd.v1.Admin/ListApiKeys", R, R"({"parent":"tenants/acme"})", PD, ""},
      {"locd.v1.Admin/DeleteApiKey", A, R"({"name":"tenants/acme/apiKeys/nope"})", NF, "not found"},
      {"locd.v1.Admin/DeleteApiKey", A, R"({"name":"keys/x"})", IA, "name"},
      {"locd.v1.Admin/Backup", A, R"({"directory":"/tmp/x"})", PD, ""},
      {"locd.v1.Admin/Backup", G, R"({"directory":"/tmp/locd-bad-input-backup"})", FP, "ephemeral"},
      // ---- Admin: webhooks (this server has no --webhook-allow: every destination is refused)
      {"locd.v1.Admin/CreateWebhook", A, "{\"parent\":\"" + Site() + "\",\"webhook_id\":\"w\",\"webhook\":{}}", IA,
       "webhook.url: required"},
      {"locd.v1.Admin/CreateWebhook", A,
       "{\"parent\":\"" + Site() + "\",\"webhook_id\":\"w\",\"webhook\":{\"url\":\"ftp://h/\"}}", IA,
       "not an http:// or https:// URL"},
      {"locd.v1.Admin/CreateWebhook", A,
       "{\"parent\":\"" + Site() + "\",\"webhook_id\":\"w\",\"webhook\":{\"url\":\"http://u:p@h/\"}}", IA,
       "user info"},
      {"locd.v1.Admin/CreateWebhook", A,
       "{\"parent\":\"" + Site() + "\",\"webhook_id\":\"w\",\"webhook\":{\"url\":\"http://h/\",\"secret\":\"x\"}}",
       IA, "webhook.secret"},
      {"locd.v1.Admin/CreateWebhook", A,
       "{\"parent\":\"" + Site() + "\",\"webhook_id\":\"w\",\"webhook\":{\"url\":\"http://h/\",\"event_types\":[99]}}",
       IA, "webhook.event_types[0]"},
      {"locd.v1.Admin/CreateWebhook", A,
       "{\"parent\":\"" + Site() + "\",\"webhook_id\":\"W W\",\"webhook\":{\"url\":\"http://h/\"}}", IA,
       "webhook_id"},
      {"locd.v1.Admin/CreateWebhook", A,
       "{\"parent\":\"" + Site() + "\",\"webhook_id\":\"w\",\"webhook\":{\"url\":\"http://10.0.0.1/\"}}", PD,
       "--webhook-allow"},
      {"locd.v1.Admin/CreateWebhook", R,
       "{\"parent\":\"" + Site() + "\",\"webhook_id\":\"w\",\"webhook\":{\"url\":\"http://10.0.0.1/\"}}", PD, ""},
      {"locd.v1.Admin/CreateWebhook", A, R"({"parent":"hall","webhook_id":"w","webhook":{"url":"http://h/"}})", IA,
       "parent"},
      {"locd.v1.Admin/GetWebhook", R, "{\"name\":\"" + Site() + "/webhooks/nope\"}", NF, "not found"},
      {"locd.v1.Admin/GetWebhook", R, R"({"name":"tenants/acme/webhooks/x"})", IA, "name"},
      {"locd.v1.Admin/GetWebhook", O, "{\"name\":\"" + Site() + "/webhooks/nope\"}", PD, ""},
      {"locd.v1.Admin/ListWebhooks", R, "{\"parent\":\"" + Site() + "\",\"page_size\":-1}", IA, "page_size"},
      {"locd.v1.Admin/ListWebhooks", R, R"({"parent":"tenants/acme/sites/nope"})", NF, "not found"},
      {"locd.v1.Admin/DeleteWebhook", A, "{\"name\":\"" + Site() + "/webhooks/nope\"}", NF, "not found"},
      {"locd.v1.Admin/DeleteWebhook", R, "{\"name\":\"" + Site() + "/webhooks/nope\"}", PD, ""},
      // ---- Ingest
      {"locd.v1.Ingest/WriteEvents", I, R"({"site":"acme/hall","events":[]})", IA, "site"},
      {"locd.v1.Ingest/WriteEvents", I, R"({"site":"tenants/other/sites/hall","events":[]})", PD, ""},
      {"locd.v1.Ingest/WriteEvents", I, R"({"site":"tenants/acme/sites/nope","events":[]})", NF, "not found"},
      {"locd.v1.Ingest/WriteEvents", I, Batch("", 1, "1970-01-01T00:00:01Z", "\"odometry\":{}"), IA,
       "events[0].device: required"},
      {"locd.v1.Ingest/WriteEvents", I, Batch("zz", 1, "1970-01-01T00:00:01Z", "\"odometry\":{}"), NF,
       "device 'zz' not found"},
      {"locd.v1.Ingest/WriteEvents", I, Batch("agv-1", 0, "1970-01-01T00:00:01Z", "\"odometry\":{}"), IA,
       "seq: must be >= 1"},
      {"locd.v1.Ingest/WriteEvents", I, Batch("agv-1", 100, "1970-01-01T00:00:01Z", ""), IA, "events[0]"},
      {"locd.v1.Ingest/WriteEvents", I, Batch("agv-1", 100, "", "\"odometry\":{}"), IA, "time"},
      {"locd.v1.Ingest/WriteEvents", I, Odo("\"NaN\""), IA, "odometry.dx: not finite"},
      {"locd.v1.Ingest/WriteEvents", I, Odo("100"), IA, "odometry.dx: |value| 100 exceeds 10"},
      {"locd.v1.Ingest/WriteEvents", I, Batch("hh-1", 1, "1970-01-01T00:00:01Z", "\"imu\":{\"dvx\":1000}"), IA,
       "imu.dvx"},
      {"locd.v1.Ingest/WriteEvents", I, Batch("agv-1", 100, "1970-01-01T00:00:01Z", "\"rfid\":{\"tag_ids\":[\"T99-1\"]}"),
       NF, "rfid.tag_ids[0]: unknown RFID tag id 'T99-1'"},
      {"locd.v1.Ingest/WriteEvents", I,
       Batch("agv-1", 100, "1970-01-01T00:00:01Z", "\"rfid\":{\"tag_ids\":[\"T0-0\",\"T0-0\"]}"), IA,
       "duplicate tag id"},
      {"locd.v1.Ingest/WriteEvents", I, Batch("agv-1", 100, "1970-01-01T00:00:01Z", ManyTags(1025)), IA,
       "at most 1024 per scan"},
      {"locd.v1.Ingest/WriteEvents", I,
       Batch("hh-1", 1, "1970-01-01T00:00:01Z", "\"wifi\":{\"readings\":[{\"ap_id\":\"ap1\",\"rssi_dbm\":31}]}"), IA,
       "rssi_dbm: 31 outside [-150, 30] dBm"},
      {"locd.v1.Ingest/WriteEvents", I,
       Batch("hh-1", 1, "1970-01-01T00:00:01Z",
             "\"wifi\":{\"readings\":[{\"ap_id\":\"ap1\",\"rssi_dbm\":-50},{\"ap_id\":\"ap1\",\"rssi_dbm\":-50}]}"),
       IA, "duplicate access point"},
      {"locd.v1.Ingest/WriteEvents", I,
       Batch("agv-1", 100, "1970-01-01T00:00:01Z", "\"pose_fix\":{\"x\":1,\"y\":2,\"covariance\":[0.01,0,0.01]}"),
       IA, "pose_fix.covariance: 3 entries, 4 expected"},
      {"locd.v1.Ingest/WriteEvents", I,
       Batch("agv-1", 100, "1970-01-01T00:00:01Z",
             "\"pose_fix\":{\"x\":1,\"y\":2,\"covariance\":[0.01,0.02,0.02,0.01]}"),
       IA, "pose_fix.covariance: not positive definite"},
      {"locd.v1.Ingest/WriteEvents", I,
       Batch("agv-1", 100, "1970-01-01T00:00:01Z", "\"pose_fix\":{\"x\":1e7,\"y\":2,\"covariance\":[0.01,0,0,0.01]}"),
       IA, "pose_fix.x: |value| 1e+07 exceeds"},
      {"locd.v1.Ingest/WriteEvents", I, Batch("agv-1", 100, k2200, "\"odometry\":{\"dx\":0.1}"), IA,
       "--max-clock-skew"},
      {"locd.v1.Ingest/WriteEvents", I,
       Batch("agv-1", 18446744073709551615ull, "1970-01-01T00:00:01Z", "\"odometry\":{\"dx\":0.1}"), IA,
       "--max-seq-gap"},
      {"locd.v1.Ingest/WriteEvents", I, ManyEvents(1001), RE, "--max-batch-events"},
      {"locd.v1.Ingest/WriteEvents", R, Odo("0.1"), PD, ""},
      {"locd.v1.Ingest/WriteEvents", N, Odo("0.1"), UA, "authorization"},
      {"locd.v1.Ingest/WriteEvents", I, Odo("0.1"), IA, "x-tenant", "other"},
      // ---- Query
      {"locd.v1.Query/GetPose", R, "{\"device\":\"" + Dev("nope") + "\"}", NF, "not found"},
      {"locd.v1.Query/GetPose", R, R"({"device":"agv-1"})", IA, "device"},
      {"locd.v1.Query/GetPose", R, R"({"device":"tenants/other/sites/hall/devices/agv-1"})", PD, ""},
      {"locd.v1.Query/GetPose", N, "{\"device\":\"" + Dev("agv-1") + "\"}", UA, "authorization"},
      {"locd.v1.Query/ListPoses", R, "{\"site\":\"" + Site() + "\",\"zone\":\"nowhere\"}", NF, "nowhere"},
      {"locd.v1.Query/ListPoses", R, "{\"site\":\"" + Site() + "\",\"page_size\":-1}", IA, "page_size"},
      {"locd.v1.Query/ListPoses", R, R"({"site":"tenants/acme/sites/nope"})", NF, "not found"},
      {"locd.v1.Query/GetPoseAt", R, "{\"device\":\"" + Dev("agv-1") + "\"}", IA, "time"},
      {"locd.v1.Query/GetPoseAt", R, "{\"device\":\"" + Dev("nope") + "\",\"time\":\"1970-01-01T00:00:01Z\"}", NF,
       "not found"},
      {"locd.v1.Query/GetTrajectory", R, "{\"device\":\"" + Dev("nope") + "\"}", NF, "not found"},
      {"locd.v1.Query/GetTrajectory", R,
       "{\"device\":\"" + Dev("agv-1") + "\",\"start_time\":\"1970-01-01T00:00:09Z\",\"end_time\":\"1970-01-01T00:00:01Z\"}",
       IA, "start_time"},
      {"locd.v1.Query/GetTrajectory", R, "{\"device\":\"" + Dev("agv-1") + "\",\"max_points\":-1}", IA, "max_points"},
      {"locd.v1.Query/GetDeviceStats", R, "{\"device\":\"" + Dev("nope") + "\"}", NF, "not found"},
      {"locd.v1.Query/GetDeviceStats", O, "{\"device\":\"" + Dev("agv-1") + "\"}", PD, ""},
  };
}

class BadInputTest : public ServerTest {
 protected:
  void SetUp() override {
    ServerTest::SetUp();
    ProvisionTenant("other", &other_);
    // Some state to protect: agv-1 has moved.
    v1::EventBatch b;
    b.set_site(ServerTest::Site());
    for (int i = 1; i <= 5; ++i) *b.add_events() = testing::Odo("agv-1", i, 0.1 * i, 0.2);
    b.set_flush(true);
    v1::IngestAck ack;
    ASSERT_TRUE(Write(b, &ack).ok());
  }

  std::string KeyOf(Key k) const {
    switch (k) {
      case Key::kGlobal: return kGlobalKey;
      case Key::kAdmin: return acme_.admin;
      case Key::kIngest: return acme_.ingest;
      case Key::kRead: return acme_.read;
      case Key::kOtherAdmin: return other_.admin;
      case Key::kNone: return "";
    }
    return "";
  }

  grpc::Status Call(const Row& row) {
    const auto* method = google::protobuf::DescriptorPool::generated_pool()->FindMethodByName(
        std::string(row.method).replace(std::string(row.method).find('/'), 1, "."));
    if (method == nullptr) return grpc::Status(StatusCode::INTERNAL, std::string("no method ") + row.method);
    std::unique_ptr<google::protobuf::Message> req(
        google::protobuf::MessageFactory::generated_factory()->GetPrototype(method->input_type())->New());
    auto parsed = google::protobuf::util::JsonStringToMessage(row.json, req.get());
    if (!parsed.ok()) return grpc::Status(StatusCode::INTERNAL, "bad test JSON: " + parsed.ToString());
    grpc::ByteBuffer out;
    return RawCall(std::string("/") + row.method, req->SerializeAsString(),
                   [&](grpc::ClientContext* ctx) {
                     Auth(ctx, KeyOf(row.key));
                     if (row.x_tenant != nullptr) ctx->AddMetadata("x-tenant", row.x_tenant);
                   },
                   &out);
  }

  // Everything a client can read back, as text.
  std::string Fingerprint() {
    std::ostringstream s;
    auto json = [&](const google::protobuf::Message& m) {
      std::string j;
      (void)google::protobuf::util::MessageToJsonString(m, &j);
      s << j << "\n";
    };
    auto ctx = [](grpc::ClientContext* c) { Auth(c, kGlobalKey); };
    {
      grpc::ClientContext c;
      ctx(&c);
      v1::ListTenantsResponse r;
      EXPECT_TRUE(admin_->ListTenants(&c, v1::ListTenantsRequest(), &r).ok());
      json(r);
    }
    for (const char* t : {"acme", "other"}) {
      grpc::ClientContext c1, c2, c3, c4, c5;
      ctx(&c1), ctx(&c2), ctx(&c3), ctx(&c4), ctx(&c5);
      v1::ListSitesRequest ls;
      ls.set_parent(std::string("tenants/") + t);
      v1::ListSitesResponse sites;
      EXPECT_TRUE(admin_->ListSites(&c1, ls, &sites).ok());
      json(sites);
      v1::ListDevicesRequest ld;
      ld.set_parent(std::string("tenants/") + t + "/sites/hall");
      v1::ListDevicesResponse devs;
      EXPECT_TRUE(admin_->ListDevices(&c2, ld, &devs).ok());
      json(devs);
      v1::GetSiteMapRequest gm;
      gm.set_name(std::string("tenants/") + t + "/sites/hall/map");
      v1::SiteMap map;
      EXPECT_TRUE(admin_->GetSiteMap(&c3, gm, &map).ok());
      s << map.revision() << "\n";
      v1::ListPosesRequest lp;
      lp.set_site(std::string("tenants/") + t + "/sites/hall");
      v1::ListPosesResponse poses;
      EXPECT_TRUE(query_->ListPoses(&c4, lp, &poses).ok());
      json(poses);
      v1::ListApiKeysRequest lk;
      lk.set_parent(std::string("tenants/") + t);
      v1::ListApiKeysResponse keys;
      EXPECT_TRUE(admin_->ListApiKeys(&c5, lk, &keys).ok());
      s << keys.api_keys_size() << "\n";
    }
    for (const char* d : {"agv-1", "agv-2", "hh-1"}) {
      v1::DeviceStats st = Stats(Dev(d));
      // Refusals are counted on purpose (rejected_invalid, rejected_late): the rest must not move.
      st.clear_rejected_invalid();
      st.clear_rejected_late();
      json(st);
    }
    return s.str();
  }

  bool Serving() {
    grpc::ClientContext c;
    Auth(&c, kGlobalKey);
    v1::ListTenantsResponse r;
    return admin_->ListTenants(&c, v1::ListTenantsRequest(), &r).ok();
  }

  TenantKeys other_;
};

TEST_F(BadInputTest, EveryBadRequestIsRefusedClearlyAndChangesNothing) {
  const std::vector<Row> rows = Rows();
  ASSERT_GE(rows.size(), 100u);
  RecordProperty("rows", static_cast<int>(rows.size()));  // the count docs/api.md quotes
  const std::string before = Fingerprint();
  for (size_t i = 0; i < rows.size(); ++i) {
    const Row& row = rows[i];
    SCOPED_TRACE("row " + std::to_string(i) + ": " + row.method + " " + row.json.substr(0, 200));
    grpc::Status st = Call(row);
    EXPECT_EQ(st.error_code(), row.code) << "message: " << st.error_message();
    EXPECT_NE(st.error_message().find(row.text), std::string::npos) << "message: " << st.error_message();
    EXPECT_LT(st.error_message().size(), 2000u);
    ASSERT_TRUE(Serving());
  }
  EXPECT_EQ(Fingerprint(), before);
}

}  // namespace
}  // namespace locd::testing
