#include "server/config.h"

#include "server/json.h"

#include <CLI/CLI.hpp>
#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include "server/http_server.h"
#include "server/webhooks.h"

#include <fstream>
#include <set>
#include <sstream>
#include <thread>
#include <vector>

extern char** environ;

namespace locd::server {
namespace {

// The host of HOST:PORT ([v6]:PORT) is a loopback address.
bool IsLoopbackListen(const std::string& listen) {
  std::string host = listen;
  const size_t colon = listen.rfind(':');
  if (colon != std::string::npos) host = listen.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  if (host == "localhost" || host == "::1") return true;
  return host.rfind("127.", 0) == 0 && host.find_first_not_of("0123456789.") == std::string::npos;
}

std::string EnvName(const std::string& flag) {
  std::string e = "LOCD_";
  for (char c : flag) e.push_back(c == '-' ? '_' : static_cast<char>(std::toupper(static_cast<unsigned char>(c))));
  return e;
}

void Flatten(const YAML::Node& node, const std::string& prefix, std::vector<std::pair<std::string, std::string>>* out,
             std::string* error) {
  for (auto it = node.begin(); it != node.end(); ++it) {
    std::string key = it->first.as<std::string>();
    for (char& c : key)
      if (c == '_') c = '-';
    const std::string full = prefix.empty() ? key : prefix + "-" + key;
    if (it->second.IsMap()) {
      Flatten(it->second, full, out, error);
    } else if (it->second.IsScalar()) {
      out->emplace_back(full, it->second.as<std::string>());
    } else if (it->second.IsNull()) {
      continue;
    } else {
      *error = "key '" + full + "': expected a scalar value";
      return;
    }
  }
}

StatusOr<std::string> ReadFile(const std::string& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(what + ": cannot open '" + path + "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// A PEM file given by `flag`: its bytes, or the error naming the flag, the file and what is
// missing. `key` = a private key (-----BEGIN ... PRIVATE KEY-----), else certificates.
StatusOr<std::string> ReadPem(const std::string& path, const std::string& flag, bool key) {
  auto data = ReadFile(path, flag);
  if (!data.ok()) return data;
  const bool ok = key ? data->find("-----BEGIN") != std::string::npos && data->find("PRIVATE KEY-----") != std::string::npos
                      : data->find("-----BEGIN CERTIFICATE-----") != std::string::npos;
  if (!ok)
    return Status::InvalidArgument(flag + " '" + path + "': no PEM " +
                                   (key ? "private key (-----BEGIN ... PRIVATE KEY-----)"
                                        : "certificate (-----BEGIN CERTIFICATE-----)") +
                                   " in it");
  return data;
}

// A message formatter that writes the payload as an escaped JSON string body.
class JsonMessageFlag : public spdlog::custom_flag_formatter {
 public:
  void format(const spdlog::details::log_msg& msg, const std::tm&, spdlog::memory_buf_t& dest) override {
    std::string quoted;
    AppendJsonString(std::string_view(msg.payload.data(), msg.payload.size()), &quoted);
    dest.append(std::string_view(quoted).substr(1, quoted.size() - 2));  // the pattern has the quotes
  }
  std::unique_ptr<custom_flag_formatter> clone() const override { return std::make_unique<JsonMessageFlag>(); }
};

}  // namespace

std::map<std::string, std::string> ProcessEnvironment() {
  std::map<std::string, std::string> env;
  for (char** e = environ; e != nullptr && *e != nullptr; ++e) {
    std::string kv(*e);
    const size_t eq = kv.find('=');
    if (eq != std::string::npos) env[kv.substr(0, eq)] = kv.substr(eq + 1);
  }
  return env;
}

int ParseConfig(int argc, const char* const* argv, const std::map<std::string, std::string>& env, LocdConfig* cfg,
                std::string* message) {
  CLI::App app{"locd — multi-tenant localization daemon for warehouses (gRPC API locd.v1)", "locd"};
  app.option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
  app.set_version_flag("--version", "locd 0.1.0");
  ServerOptions& s = cfg->server;
  std::string tls_cert, tls_key, tls_client_ca;
  int reorder_ms = static_cast<int>(s.engine.pipeline.reorder_window_ns / 1'000'000);
  int idle_ms = static_cast<int>(s.engine.idle_flush.count());
  double history_interval = static_cast<double>(s.engine.pipeline.history_interval_ns) / 1e9;
  int grace_ms = static_cast<int>(s.shutdown_grace.count());
  int clock_skew_s = static_cast<int>(s.max_clock_skew.count() / 1000);
  int stall_ms = static_cast<int>(s.engine.stall_budget.count());
  int stall_exit_ms = static_cast<int>(s.engine.stall_exit.count());
  s.engine.workers = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));

  app.add_option("--listen", s.listen, "HOST:PORT to listen on")->capture_default_str();
  app.add_option("--http-listen", s.http_listen,
                 "HOST:PORT of the HTTP server (/metrics in the Prometheus text format, the JSON API /v1/... and its "
                 "SSE streams); default: none");
  app.add_option("--http-threads", s.http_threads, "HTTP worker threads for requests (/metrics, JSON API)")
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
  app.add_option("--http-max-streams", s.http_max_streams,
                 "concurrent SSE streams (/v1/.../events) of the HTTP server, each holding one more worker thread; "
                 "beyond it a stream is refused with 429 RESOURCE_EXHAUSTED")
      ->check(CLI::Range(0, 4096))
      ->capture_default_str();
  app.add_option("--http-tenant-requests", s.http_tenant_requests,
                 "JSON API requests one tenant (the caller's key; the global admin counts as one) may have in "
                 "progress at a time, each holding an HTTP worker until its response is written; beyond it 429 "
                 "RESOURCE_EXHAUSTED. Default: half of --http-threads (at least 1)")
      ->check(CLI::Range(1, 256));
  app.add_option("--http-tenant-streams", s.http_tenant_streams,
                 "SSE streams one tenant may have open at a time (of --http-max-streams); beyond it 429 "
                 "RESOURCE_EXHAUSTED. Default: a quarter of --http-max-streams (at least 1)")
      ->check(CLI::Range(1, 4096));
  app.add_option("--query-threads", s.query_threads,
                 "threads that run Query calls (GetPose, ListPoses, GetTrajectory, ...), fair between tenants. "
                 "Default: max(4, cores)")
      ->check(CLI::Range(1, 256));
  app.add_option("--query-tenant-calls", s.query_tenant_calls,
                 "Query calls of one tenant (the caller's key; the global admin counts as one) running at a time; "
                 "more wait in the tenant's queue. Default: half of --query-threads (at least 1)")
      ->check(CLI::Range(1, 256));
  bool allow_plaintext = false;
  app.add_flag("--allow-plaintext", allow_plaintext,
               "serve without TLS on a non-loopback --listen or --http-listen (a mesh or ingress terminates TLS, "
               "a network policy keeps /metrics internal)");
  std::string data_dir;
  bool ephemeral = false;
  std::string sync = "always";
  int snapshot_s = static_cast<int>(s.engine.snapshot_interval.count() / 1000);
  app.add_option("--data-dir", data_dir, "durable state directory (default: locd-data; --demo: ephemeral unless given)");
  app.add_flag("--ephemeral", ephemeral, "keep all state in memory only: a restart forgets everything");
  app.add_option("--sync", sync, "when an ingest ack is sent: always (after fsync), interval:MS, none")
      ->capture_default_str();
  app.add_option("--snapshot-interval", snapshot_s, "seconds between device snapshots (0 = only at shutdown)")
      ->check(CLI::Range(0, 86400))
      ->capture_default_str();
  app.add_flag("--demo", cfg->demo, "provision a demo tenant and site and run a simulated fleet");
  app.add_flag("--insecure-dev", s.insecure_dev, "accept calls without an API key (development only)");
  app.add_option("--admin-key", s.admin_key, "bootstrap global admin key (>= 16 characters)");
  std::string admin_key_file;
  app.add_option("--admin-key-file", admin_key_file,
                 "file holding the bootstrap global admin key (a secret mount; trailing newline ignored)");
  app.add_option("--config", cfg->config_file, "YAML or JSON configuration file");
  app.add_option("--log-format", cfg->log_format, "text or json")
      ->check(CLI::IsMember({"text", "json"}))
      ->capture_default_str();
  app.add_option("--log-level", cfg->log_level, "trace, debug, info, warn, error, critical or off")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "critical", "off"}))
      ->capture_default_str();
  app.add_option("--tls-cert", tls_cert, "PEM server certificate chain file (enables TLS)");
  app.add_option("--tls-key", tls_key, "PEM private key file of --tls-cert");
  app.add_option("--tls-client-ca", tls_client_ca, "PEM CA bundle: require client certificates signed by it");
  app.add_option("--workers", s.engine.workers, "filter worker threads (devices are sharded over them)")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  app.add_option("--reorder-window-ms", reorder_ms, "per-device reorder window W for out-of-order events, ms")
      ->check(CLI::Range(0, 600000))
      ->capture_default_str();
  app.add_option("--idle-flush-ms", idle_ms, "apply a device's buffered events after this much idle wall time, ms")
      ->check(CLI::Range(1, 600000))
      ->capture_default_str();
  app.add_option("--history-size", s.engine.pipeline.history_capacity, "history entries kept per device")
      ->check(CLI::Range(1, 10'000'000))
      ->capture_default_str();
  app.add_option("--history-interval", history_interval, "minimum device time between history entries, s (0 = every event)")
      ->check(CLI::Range(0.0, 3600.0))
      ->capture_default_str();
  app.add_option("--max-batch-events", s.max_batch_events, "largest accepted EventBatch (more: RESOURCE_EXHAUSTED)")
      ->check(CLI::Range(1, 1'000'000))
      ->capture_default_str();
  app.add_option("--max-clock-skew", clock_skew_s,
                 "refuse device times (events, SetPose) more than this ahead of the server clock, s")
      ->check(CLI::Range(1, 10 * 365 * 86400))
      ->capture_default_str();
  app.add_option("--max-seq-gap", s.max_seq_gap, "refuse an event whose seq is more than this past the device's accepted seq")
      ->check(CLI::Range(uint64_t{1}, uint64_t{1} << 62))
      ->capture_default_str();
  app.add_option("--max-inflight-batches", s.max_inflight_batches, "batches an ingest stream may have unacknowledged")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  app.add_option("--stall-budget-ms", stall_ms,
                 "a worker running one task longer is reported stalled (log, health of locd.v1.Ingest)")
      ->check(CLI::Range(100, 600000))
      ->capture_default_str();
  auto* stall_exit_opt =
      app.add_option("--stall-exit-ms", stall_exit_ms,
                     "a worker stuck in one task this long ends the process (exit code 70) for its supervisor to "
                     "restart it; the restart skips the stuck event and quarantines its device (needs --data-dir); "
                     "0 = never; default 60000, or twice --stall-budget-ms when that is 30000 or more")
          ->check(CLI::Range(0, 3'600'000))
          ->capture_default_str();
  app.add_option("--max-buffered-per-device", s.engine.pipeline.max_buffered,
                 "events one device's reorder buffer holds; past it the oldest is applied at once")
      ->check(CLI::Range(1, 1'000'000))
      ->capture_default_str();
  app.add_option("--max-queued-events", s.engine.max_queued_events,
                 "events queued over all shards and held in reorder buffers before RESOURCE_EXHAUSTED")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40))
      ->capture_default_str();
  app.add_option("--watch-max-zone-events", s.watch_max_zone_events, "zone events queued per watch subscriber")
      ->check(CLI::Range(1, 1'000'000))
      ->capture_default_str();
  int webhook_timeout_ms = static_cast<int>(s.webhook_timeout.count());
  int webhook_connect_ms = static_cast<int>(s.webhook_connect_timeout.count());
  int webhook_retry_max_ms = static_cast<int>(s.webhook_retry_max.count());
  app.add_option("--webhook-allow", s.webhook_allow,
                 "hosts and CIDRs webhooks may call, comma-separated (host, *.domain, IPv4/IPv6 address or CIDR); "
                 "default: none");
  app.add_option("--webhook-ca-file", s.webhook_ca_file,
                 "PEM CA bundle that https:// webhook targets are verified against (default: the system's roots)");
  app.add_option("--webhook-queue", s.webhook_queue, "zone events queued per webhook (beyond: the oldest is dropped)")
      ->check(CLI::Range(1, 1'000'000))
      ->capture_default_str();
  app.add_option("--webhook-timeout-ms", webhook_timeout_ms, "send and response timeout of one webhook POST, ms")
      ->check(CLI::Range(10, 600000))
      ->capture_default_str();
  app.add_option("--webhook-connect-timeout-ms", webhook_connect_ms, "connect timeout of one webhook POST, ms")
      ->check(CLI::Range(10, 600000))
      ->capture_default_str();
  app.add_option("--webhook-retry-max-ms", webhook_retry_max_ms,
                 "longest delay between retries of a failed webhook POST (exponential backoff from 500 ms), ms")
      ->check(CLI::Range(10, 3'600'000))
      ->capture_default_str();
  app.add_option("--shutdown-grace-ms", grace_ms, "on SIGTERM, wait this long for calls to end before cancelling")
      ->check(CLI::Range(0, 600000))
      ->capture_default_str();
  app.add_option("--demo-vehicles", cfg->demo_options.vehicles, "--demo: number of vehicles")
      ->check(CLI::Range(0, 10000))
      ->capture_default_str();
  app.add_option("--demo-handhelds", cfg->demo_options.handhelds, "--demo: number of handhelds")
      ->check(CLI::Range(0, 10000))
      ->capture_default_str();
  app.add_option("--demo-key", cfg->demo_options.key, "--demo: the demo tenant's key (default: random)");

  std::set<std::string> names;
  for (const CLI::Option* o : app.get_options()) {
    for (const auto& ln : o->get_lnames()) names.insert(ln);
  }
  names.erase("help");
  names.erase("version");

  // 1. The config file named on the command line or in the environment.
  std::string config_path;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc) config_path = argv[i + 1];
    if (a.rfind("--config=", 0) == 0) config_path = a.substr(9);
  }
  if (config_path.empty() && env.count("LOCD_CONFIG")) config_path = env.at("LOCD_CONFIG");
  std::vector<std::string> args = {argv[0]};
  if (!config_path.empty()) {
    std::vector<std::pair<std::string, std::string>> kv;
    std::string error;
    try {
      YAML::Node root = YAML::LoadFile(config_path);
      if (!root.IsMap() && !root.IsNull()) error = "expected a map of settings at the top level";
      else if (root.IsMap()) Flatten(root, "", &kv, &error);
    } catch (const std::exception& e) {
      error = e.what();
    }
    if (!error.empty()) {
      *message = "locd: config file '" + config_path + "': " + error;
      return 2;
    }
    for (const auto& [k, v] : kv) {
      if (!names.count(k) || k == "config") {
        *message = "locd: config file '" + config_path + "': unknown setting '" + k + "'";
        return 2;
      }
      args.push_back("--" + k + "=" + v);
    }
  }
  // 2. LOCD_* environment variables.
  for (const auto& n : names) {
    if (n == "config") continue;
    auto it = env.find(EnvName(n));
    if (it != env.end()) args.push_back("--" + n + "=" + it->second);
  }
  // 3. The command line (last wins).
  for (int i = 1; i < argc; ++i) args.push_back(argv[i]);

  try {
    std::vector<std::string> rev(args.rbegin(), args.rend());
    rev.pop_back();  // program name
    app.parse(rev);
  } catch (const CLI::CallForHelp&) {
    *message = app.help();
    return 0;
  } catch (const CLI::CallForVersion&) {
    *message = "locd 0.1.0";
    return 0;
  } catch (const CLI::ParseError& e) {
    *message = std::string("locd: ") + e.what() + "\nRun with --help for more information.";
    return 2;
  }
  s.engine.pipeline.reorder_window_ns = static_cast<int64_t>(reorder_ms) * 1'000'000;
  s.engine.idle_flush = std::chrono::milliseconds(idle_ms);
  s.engine.pipeline.history_interval_ns = static_cast<int64_t>(history_interval * 1e9);
  s.shutdown_grace = std::chrono::milliseconds(grace_ms);
  s.webhook_timeout = std::chrono::milliseconds(webhook_timeout_ms);
  s.webhook_connect_timeout = std::chrono::milliseconds(webhook_connect_ms);
  s.webhook_retry_max = std::chrono::milliseconds(webhook_retry_max_ms);
  s.webhook_retry_min = std::min(s.webhook_retry_min, s.webhook_retry_max);
  if (!s.webhook_ca_file.empty()) {
    if (auto ca = ReadPem(s.webhook_ca_file, "--webhook-ca-file", false); !ca.ok()) {
      *message = "locd: " + ca.status().message();
      return 2;
    }
  }
  if (auto allow = WebhookAllowList::Parse(s.webhook_allow); !allow.ok()) {
    *message = "locd: " + allow.status().message();
    return 2;
  }
  s.max_clock_skew = std::chrono::milliseconds(int64_t{clock_skew_s} * 1000);
  s.engine.stall_budget = std::chrono::milliseconds(stall_ms);
  // Not given: the default follows a long stall budget, so raising --stall-budget-ms alone never
  // turns into a configuration error.
  if (stall_exit_opt->count() == 0 && stall_exit_ms != 0 && stall_exit_ms <= 2 * stall_ms)
    stall_exit_ms = std::min(2 * stall_ms, 3'600'000);
  s.engine.stall_exit = std::chrono::milliseconds(stall_exit_ms);
  if (stall_exit_ms != 0 && stall_exit_ms <= stall_ms) {
    *message = "locd: --stall-exit-ms (" + std::to_string(stall_exit_ms) + ") must be 0 or more than --stall-budget-ms (" +
               std::to_string(stall_ms) + ")";
    return 2;
  }
  s.engine.snapshot_interval = std::chrono::milliseconds(int64_t{snapshot_s} * 1000);
  if (sync == "always") {
    s.sync = SyncMode::kAlways;
  } else if (sync == "none") {
    s.sync = SyncMode::kNone;
  } else if (sync.rfind("interval:", 0) == 0) {
    char* end = nullptr;
    const long ms = std::strtol(sync.c_str() + 9, &end, 10);
    if (end == sync.c_str() + 9 || *end != '\0' || ms < 1 || ms > 600000) {
      *message = "locd: --sync interval:MS needs MS in 1..600000, got '" + sync + "'";
      return 2;
    }
    s.sync = SyncMode::kInterval;
    s.sync_interval = std::chrono::milliseconds(ms);
  } else {
    *message = "locd: --sync must be always, interval:MS or none, got '" + sync + "'";
    return 2;
  }
  if (ephemeral && !data_dir.empty()) {
    *message = "locd: --ephemeral and --data-dir exclude each other";
    return 2;
  }
  if (ephemeral || (cfg->demo && data_dir.empty())) {
    s.data_dir.clear();
    cfg->ephemeral = true;
  } else {
    s.data_dir = data_dir.empty() ? "locd-data" : data_dir;
  }
  if (!tls_cert.empty() || !tls_key.empty() || !tls_client_ca.empty()) {
    if (tls_cert.empty() || tls_key.empty()) {
      *message = "locd: --tls-cert and --tls-key go together";
      return 2;
    }
    auto c = ReadPem(tls_cert, "--tls-cert", false);
    auto k = ReadPem(tls_key, "--tls-key", true);
    if (!c.ok() || !k.ok()) {
      *message = "locd: " + (!c.ok() ? c.status() : k.status()).message();
      return 2;
    }
    s.tls_cert_pem = *c;
    s.tls_key_pem = *k;
    if (!tls_client_ca.empty()) {
      auto ca = ReadPem(tls_client_ca, "--tls-client-ca", false);
      if (!ca.ok()) {
        *message = "locd: " + ca.status().message();
        return 2;
      }
      s.tls_client_ca_pem = *ca;
    }
  }
  // Safe defaults: keyless or plaintext service only where nobody else can reach it.
  const bool loopback = IsLoopbackListen(s.listen);
  if (s.insecure_dev && !loopback) {
    *message = "locd: --insecure-dev serves a keyless global admin: only on a loopback --listen (127.0.0.1, [::1], "
               "localhost), not '" + s.listen + "'";
    return 2;
  }
  if (!loopback && s.tls_cert_pem.empty() && !allow_plaintext) {
    *message = "locd: --listen '" + s.listen +
               "' is not a loopback address: give --tls-cert and --tls-key, or --allow-plaintext where a mesh or "
               "ingress terminates TLS";
    return 2;
  }
  if (!s.http_listen.empty()) {
    Status st = CheckHostPort(s.http_listen, "--http-listen");
    if (!st.ok()) {
      *message = "locd: " + st.message();
      return 2;
    }
    if (!IsLoopbackListen(s.http_listen) && !allow_plaintext) {
      *message = "locd: --http-listen '" + s.http_listen +
                 "' is not a loopback address, the HTTP server has no TLS and its JSON API carries API keys: add "
                 "--allow-plaintext where a mesh or ingress terminates TLS and a network policy keeps the port internal";
      return 2;
    }
  }
  if (!admin_key_file.empty()) {
    if (!s.admin_key.empty()) {
      *message = "locd: --admin-key and --admin-key-file exclude each other";
      return 2;
    }
    auto k = ReadFile(admin_key_file, "--admin-key-file");
    if (!k.ok()) {
      *message = "locd: " + k.status().message();
      return 2;
    }
    std::string key = *k;
    while (!key.empty() && (key.back() == '\n' || key.back() == '\r' || key.back() == ' ' || key.back() == '\t'))
      key.pop_back();
    if (key.empty()) {
      *message = "locd: --admin-key-file '" + admin_key_file + "' is empty";
      return 2;
    }
    if (key.find_first_of("\r\n") != std::string::npos) {
      *message = "locd: --admin-key-file '" + admin_key_file + "' holds more than one line";
      return 2;
    }
    s.admin_key = key;
  }
  if (!s.admin_key.empty() && s.admin_key.size() < 16) {
    *message = std::string("locd: ") + (admin_key_file.empty() ? "--admin-key" : "the key in --admin-key-file") +
               " must be at least 16 characters";
    return 2;
  }
  return -1;
}

void SetupLogging(const std::string& format, const std::string& level) {
  auto logger = spdlog::stderr_logger_mt("locd");
  if (format == "json") {
    auto f = std::make_unique<spdlog::pattern_formatter>(spdlog::pattern_time_type::utc);
    f->add_flag<JsonMessageFlag>('*').set_pattern(
        R"({"time":"%Y-%m-%dT%H:%M:%S.%fZ","level":"%l","logger":"%n","thread":%t,"msg":"%*"})");
    logger->set_formatter(std::move(f));
  } else {
    logger->set_pattern("%Y-%m-%d %H:%M:%S.%e %^%-5l%$ [%t] %v");
  }
  logger->set_level(spdlog::level::from_str(level));
  logger->flush_on(spdlog::level::info);
  spdlog::set_default_logger(logger);
}

}  // namespace locd::server
