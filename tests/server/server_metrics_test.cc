// /metrics end to end: the real `locd` with --http-listen on a free loopback port, scraped with
// curl (a real HTTP client), fed by the real `locctl simulate`; the counters must move. Also the
// flags of the HTTP server and of the admin key file (ParseConfig and the real binary).
#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "server/config.h"
#include "tests/clients/locd_harness.h"

namespace locd::testing {
namespace {

// GET url with curl: returns the HTTP status code and fills *body (bounded: 10 s).
int CurlGet(const std::string& url, std::string* body, const std::string& method = "GET") {
  const std::string out = TempPath("curl.body");
  std::string code_text;
  const int rc = RunProgram({"/usr/bin/curl", "-sS", "--max-time", "10", "-X", method, "-o", out, "-w",
                             "%{http_code}", url},
                            TempPath("curl.log"), &code_text, 20);
  if (rc != 0) return -rc;
  std::ifstream in(out);
  std::stringstream ss;
  ss << in.rdbuf();
  *body = ss.str();
  std::remove(out.c_str());
  return std::atoi(code_text.c_str());
}

// The samples of a Prometheus text exposition: "name{labels}" -> value.
std::map<std::string, double> ParseSamples(const std::string& text) {
  std::map<std::string, double> m;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    const size_t sp = line.rfind(' ');
    if (sp == std::string::npos) continue;
    m[line.substr(0, sp)] = std::stod(line.substr(sp + 1));
  }
  return m;
}

double Get(const std::map<std::string, double>& m, const std::string& key) {
  auto it = m.find(key);
  return it == m.end() ? -1 : it->second;
}

// Sum of the samples whose key starts with `prefix`.
double Sum(const std::map<std::string, double>& m, const std::string& prefix) {
  double s = 0;
  for (const auto& [k, v] : m)
    if (k.rfind(prefix, 0) == 0) s += v;
  return s;
}

class MetricsE2eTest : public ::testing::Test {
 protected:
  void SetUp() override {
    http_port_ = FreePort();
    locd_ = std::make_unique<LocdProcess>(
        std::vector<std::string>{"--insecure-dev", "--http-listen", "127.0.0.1:" + std::to_string(http_port_)},
        "metrics_locd");
    ASSERT_TRUE(locd_->WaitReady()) << locd_->Output();
  }

  std::map<std::string, double> Scrape() {
    std::string body;
    const int code = CurlGet(Url("/metrics"), &body);
    EXPECT_EQ(code, 200) << body;
    return ParseSamples(body);
  }
  std::string Url(const std::string& path) const { return "http://127.0.0.1:" + std::to_string(http_port_) + path; }

  int Simulate(const std::vector<std::string>& extra) {
    std::vector<std::string> argv = {LOCCTL_BIN, "--server", locd_->address(), "--json", "simulate",
                                     "--vehicles", "3", "--duration", "1", "--keep", "--site", kSite};
    argv.insert(argv.end(), extra.begin(), extra.end());
    std::string out;
    const int rc = RunProgram(argv, TempPath("metrics_sim.out"), &out, 120);
    EXPECT_EQ(rc, 0) << out;
    return rc;
  }

  static constexpr const char* kSite = "tenants/acme/sites/hall";
  int http_port_ = 0;
  std::unique_ptr<LocdProcess> locd_;
};

TEST_F(MetricsE2eTest, CountersMoveWithIngestAndLabelsStayBounded) {
  auto before = Scrape();
  EXPECT_EQ(Get(before, "locd_ready"), 1);
  EXPECT_GT(Get(before, "process_resident_memory_bytes"), 0);
  EXPECT_GT(Get(before, "process_open_fds"), 0);
  EXPECT_EQ(Get(before, "locd_tenants"), 0);
  EXPECT_EQ(Get(before, "locd_events_applied_total{tenant=\"acme\"}"), -1);  // no such tenant yet

  Simulate({});
  auto first = Scrape();
  const double batches = Get(first, "locd_ingest_batches_total{tenant=\"acme\"}");
  const double accepted = Get(first, "locd_events_accepted_total{tenant=\"acme\"}");
  const double applied = Get(first, "locd_events_applied_total{tenant=\"acme\"}");
  EXPECT_GT(batches, 0);
  EXPECT_GT(accepted, 100);  // 3 vehicles x 383 events/s x 1 s
  EXPECT_GT(applied, 0);
  EXPECT_LE(applied, accepted);
  EXPECT_EQ(Get(first, "locd_tenants"), 1);
  EXPECT_EQ(Get(first, "locd_sites{tenant=\"acme\"}"), 1);
  EXPECT_EQ(Sum(first, "locd_devices{tenant=\"acme\""), 3);
  EXPECT_GT(Get(first, "locd_history_entries{tenant=\"acme\"}"), 0);
  // locctl sends x-tenant on every call, so the RPCs are counted under the tenant.
  EXPECT_GE(Get(first, "locd_rpcs_total{tenant=\"acme\",method=\"/locd.v1.Ingest/StreamEvents\",code=\"0\"}"), 1);
  EXPECT_GE(Get(first, "locd_rpcs_total{tenant=\"acme\",method=\"/locd.v1.Admin/CreateDevice\",code=\"0\"}"), 3);
  EXPECT_GE(Get(first, "locd_ingest_apply_seconds_count"), batches);
  EXPECT_GE(Get(first, "locd_ingest_ack_seconds_count"), batches);
  // The vehicles' default filter (server/device.cc) is timed under its own kind.
  EXPECT_GT(Get(first, "locd_filter_update_seconds_count{filter=\"cekf_mh\"}"), 0);
  EXPECT_EQ(Get(first, "locd_filter_update_seconds_count{filter=\"cekf\"}"), 0);
  EXPECT_EQ(Get(first, "locd_filter_update_seconds_count{filter=\"pf\"}"), 0);
  EXPECT_EQ(Get(first, "locd_ingest_apply_seconds_bucket{le=\"+Inf\"}"), Get(first, "locd_ingest_apply_seconds_count"));
  // Exported per tenant (vehicles only here: no Wi-Fi readings; the counting is tested in
  // server_durability_test's RadioMapAndWifiCountersSurviveARestart).
  EXPECT_EQ(Get(first, "locd_wifi_readings_ignored_total{tenant=\"acme\"}"), 0);
  EXPECT_EQ(Get(first, "locd_wifi_readings_gated_total{tenant=\"acme\"}"), 0);

  // The same devices again from seq 1: the daemon drops what it has as duplicates.
  Simulate({"--no-provision"});
  auto second = Scrape();
  EXPECT_GT(Get(second, "locd_ingest_batches_total{tenant=\"acme\"}"), batches);
  EXPECT_GT(Get(second, "locd_events_duplicate_total{tenant=\"acme\"}"),
            std::max(0.0, Get(first, "locd_events_duplicate_total{tenant=\"acme\"}")));
  EXPECT_GE(Get(second, "locd_events_applied_total{tenant=\"acme\"}"), applied);
  EXPECT_GT(Get(second, "process_cpu_seconds_total"), 0);

  // No label carries a device or a site.
  std::string text;
  ASSERT_EQ(CurlGet(Url("/metrics"), &text), 200);
  EXPECT_EQ(text.find("device=\""), std::string::npos);
  EXPECT_EQ(text.find("veh-0001"), std::string::npos);  // locctl simulate's device ids
  EXPECT_EQ(text.find("hall"), std::string::npos);
  EXPECT_NE(text.find("# TYPE locd_ingest_apply_seconds histogram"), std::string::npos);
}

// Every metric the Grafana dashboard (deploy/grafana/locd-dashboard.json) queries is exported.
TEST_F(MetricsE2eTest, TheDashboardQueriesOnlyExportedMetrics) {
  Simulate({});  // so that the per-tenant families have samples
  std::string text;
  ASSERT_EQ(CurlGet(Url("/metrics"), &text), 200);
  std::set<std::string> families;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (line.rfind("# TYPE ", 0) == 0) families.insert(line.substr(7, line.find(' ', 7) - 7));
  std::ifstream f(std::string(LOCD_SOURCE_DIR) + "/deploy/grafana/locd-dashboard.json");
  ASSERT_TRUE(f) << "deploy/grafana/locd-dashboard.json";
  const nlohmann::json dash = nlohmann::json::parse(f);
  const std::regex name(R"(\b((?:locd|process)_[a-z_]+))");
  int queried = 0;
  for (const auto& panel : dash.at("panels"))
    for (const auto& target : panel.at("targets")) {
      const std::string expr = target.at("expr");
      for (std::sregex_iterator it(expr.begin(), expr.end(), name), end; it != end; ++it) {
        std::string metric = (*it)[1];
        for (const char* suffix : {"_bucket", "_count", "_sum"})
          if (metric.size() > strlen(suffix) && metric.compare(metric.size() - strlen(suffix), std::string::npos, suffix) == 0 &&
              families.count(metric.substr(0, metric.size() - strlen(suffix))))
            metric = metric.substr(0, metric.size() - strlen(suffix));
        EXPECT_TRUE(families.count(metric)) << panel.at("title") << ": " << metric << " is not exported";
        ++queried;
      }
    }
  EXPECT_GT(queried, 20);
}

TEST_F(MetricsE2eTest, UnknownPathsAndMethodsAreRefused) {
  std::string body;
  EXPECT_EQ(CurlGet(Url("/nope"), &body), 404);
  EXPECT_NE(body.find("/metrics"), std::string::npos) << body;  // names what is served
  EXPECT_EQ(CurlGet(Url("/metrics"), &body, "POST"), 405);
  EXPECT_NE(body.find("POST"), std::string::npos) << body;
}

TEST(MetricsE2eStartTest, HttpPortInUseFailsTheStart) {
  // The first daemon's gRPC port is taken: the second daemon's HTTP server cannot bind it.
  LocdProcess first({"--insecure-dev", "--ephemeral"}, "metrics_first");
  ASSERT_TRUE(first.WaitReady()) << first.Output();
  const std::string taken = first.address();
  std::string out;
  const int rc = RunProgram({LOCD_BIN, "--insecure-dev", "--ephemeral", "--listen", "127.0.0.1:0", "--http-listen", taken},
                            TempPath("metrics_second.log"), &out, 60);
  EXPECT_EQ(rc, 1) << out;
  EXPECT_NE(out.find("--http-listen '" + taken + "'"), std::string::npos) << out;
}

// --- flags ---------------------------------------------------------------------------------

int Parse(std::vector<std::string> args, server::LocdConfig* cfg, std::string* message) {
  std::vector<const char*> argv = {"locd"};
  for (auto& a : args) argv.push_back(a.c_str());
  return server::ParseConfig(static_cast<int>(argv.size()), argv.data(), {}, cfg, message);
}

TEST(HttpListenConfigTest, BadAddressesAndNonLoopbackAreConfigErrors) {
  server::LocdConfig cfg;
  std::string m;
  EXPECT_EQ(Parse({"--insecure-dev", "--http-listen", "127.0.0.1:9464"}, &cfg, &m), -1) << m;
  EXPECT_EQ(cfg.server.http_listen, "127.0.0.1:9464");
  for (const char* bad : {"9464", "127.0.0.1", "127.0.0.1:99999", ":9464", "127.0.0.1:x", "::1:9464"}) {
    server::LocdConfig c;
    EXPECT_EQ(Parse({"--insecure-dev", "--http-listen", bad}, &c, &m), 2) << bad;
    EXPECT_NE(m.find("--http-listen '" + std::string(bad) + "'"), std::string::npos) << m;
  }
  server::LocdConfig c2;
  EXPECT_EQ(Parse({"--admin-key", "0123456789abcdef0123", "--http-listen", "0.0.0.0:9464"}, &c2, &m), 2);
  EXPECT_NE(m.find("--allow-plaintext"), std::string::npos) << m;
  server::LocdConfig c3;
  EXPECT_EQ(Parse({"--admin-key", "0123456789abcdef0123", "--http-listen", "0.0.0.0:9464", "--allow-plaintext"}, &c3, &m),
            -1)
      << m;
  // From the environment like every flag.
  server::LocdConfig c4;
  const char* argv[] = {"locd", "--insecure-dev"};
  ASSERT_EQ(server::ParseConfig(2, argv, {{"LOCD_HTTP_LISTEN", "[::1]:9464"}}, &c4, &m), -1) << m;
  EXPECT_EQ(c4.server.http_listen, "[::1]:9464");
}

TEST(AdminKeyFileConfigTest, KeyIsReadFromTheFileWithoutItsNewline) {
  const std::string path = TempPath("admin.key");
  {
    std::ofstream f(path);
    f << "file-admin-key-0123456789\n";
  }
  server::LocdConfig cfg;
  std::string m;
  ASSERT_EQ(Parse({"--admin-key-file", path}, &cfg, &m), -1) << m;
  EXPECT_EQ(cfg.server.admin_key, "file-admin-key-0123456789");

  server::LocdConfig c2;
  EXPECT_EQ(Parse({"--admin-key-file", path, "--admin-key", "0123456789abcdef0123"}, &c2, &m), 2);
  EXPECT_NE(m.find("exclude each other"), std::string::npos) << m;
  server::LocdConfig c3;
  EXPECT_EQ(Parse({"--admin-key-file", path + ".missing"}, &c3, &m), 2);
  EXPECT_NE(m.find("--admin-key-file: cannot open '" + path + ".missing'"), std::string::npos) << m;
  {
    std::ofstream f(path);
    f << "short\n";
  }
  server::LocdConfig c4;
  EXPECT_EQ(Parse({"--admin-key-file", path}, &c4, &m), 2);
  EXPECT_NE(m.find("at least 16"), std::string::npos) << m;
  {
    std::ofstream f(path);
    f << "\n\n";
  }
  server::LocdConfig c5;
  EXPECT_EQ(Parse({"--admin-key-file", path}, &c5, &m), 2);
  EXPECT_NE(m.find("is empty"), std::string::npos) << m;
  std::remove(path.c_str());
}

TEST(AdminKeyFileE2eTest, TheDaemonAcceptsTheKeyFromTheFile) {
  const std::string path = TempPath("admin_e2e.key");
  {
    std::ofstream f(path);
    f << "file-admin-key-abcdef0123456789\n";
  }
  LocdProcess locd({"--ephemeral", "--admin-key-file", path}, "keyfile_locd");
  ASSERT_TRUE(locd.WaitReady("file-admin-key-abcdef0123456789")) << locd.Output();
  v1::ListTenantsRequest req;
  v1::ListTenantsResponse resp;
  auto good = locd.Connect("file-admin-key-abcdef0123456789");
  auto ctx = good->NewContext("", 5);
  EXPECT_TRUE(good->admin().ListTenants(ctx.get(), req, &resp).ok());
  auto bad = locd.Connect("file-admin-key-abcdef012345678X");
  auto ctx2 = bad->NewContext("", 5);
  EXPECT_EQ(bad->admin().ListTenants(ctx2.get(), req, &resp).error_code(), grpc::StatusCode::UNAUTHENTICATED);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace locd::testing
