// http_bench: the HTTP/JSON API against its gRPC equivalent in the same run (issue 10 §2,
// docs/performance.md "HTTP/JSON API"). Not a timed test: it prints a Markdown table.
//
//   build/tests/http_bench [--devices 1000] [--seconds 3] [--clients 2] [--watchers 10]
//                          [--rounds-hz 10]
//
// An in-process LocdServer (ephemeral, --http-listen on 127.0.0.1) with one site of N devices
// (filter "odometry"), each with a pose.
//   1. ListPoses of the whole site (pageSize = N): `clients` threads loop over gRPC (one
//      channel, C++ stub) for `seconds`, then over HTTP (cpp-httplib, a new connection per
//      request: the server does not keep connections alive). Requests/s, and the daemon's CPU
//      per request = process CPU − the client threads' own CPU (CLOCK_THREAD_CPUTIME_ID).
//   2. Live delivery: the fleet moves (one odometry event per device per round, `rounds-hz`
//      rounds/s, every round flushed) for `seconds` three times: with no watcher, with
//      `watchers` gRPC Watch streams, with `watchers` SSE streams (/events), all reading
//      everything. Messages delivered and the daemon's CPU per message above the no-watcher run.
#include <grpcpp/grpcpp.h>
#include <pthread.h>
#include <time.h>

#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <atomic>
#include <functional>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "locd/v1/admin.grpc.pb.h"
#include "locd/v1/ingest.grpc.pb.h"
#include "locd/v1/query.grpc.pb.h"
#include "locd/v1/watch.grpc.pb.h"
#include "proto/convert/convert.h"
#include "server/json.h"
#include "server/server.h"
#include "server/watch_hub.h"

// After Eigen (server.h): httplib brings <resolv.h>, whose `_res` macro breaks Eigen.
#include <httplib.h>

namespace {

namespace v1 = locd::v1;
constexpr const char* kKey = "http-bench-admin-key-0001";

double ThreadCpu() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}
double ProcessCpu() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}
// The CPU time of another thread so far.
double CpuOf(std::thread& t) {
  clockid_t id;
  if (pthread_getcpuclockid(t.native_handle(), &id) != 0) return 0;
  timespec ts{};
  clock_gettime(id, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}
double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void Auth(grpc::ClientContext* c) { c->AddMetadata("authorization", std::string("Bearer ") + kKey); }

void Check(const grpc::Status& st, const char* what) {
  if (!st.ok()) {
    std::fprintf(stderr, "http_bench: %s: %s\n", what, st.error_message().c_str());
    std::exit(1);
  }
}

struct Load {
  double seconds = 0;
  uint64_t count = 0;       // requests or messages
  double client_cpu = 0;    // the client threads' CPU
  double process_cpu = 0;   // the whole process
  double daemon_cpu() const { return process_cpu - client_cpu; }
};

// Runs `clients` threads calling `one()` (returns false on an error) for `seconds`.
template <class Fn>
Load Hammer(int clients, double seconds, Fn one) {
  std::atomic<uint64_t> n{0}, errors{0};
  std::atomic<double> client_cpu{0};
  const double p0 = ProcessCpu(), t0 = Now();
  std::vector<std::thread> threads;
  for (int i = 0; i < clients; ++i)
    threads.emplace_back([&] {
      const double c0 = ThreadCpu();
      while (Now() - t0 < seconds) (one() ? n : errors).fetch_add(1);
      double add = ThreadCpu() - c0, cur = client_cpu.load();
      while (!client_cpu.compare_exchange_weak(cur, cur + add)) {
      }
    });
  for (auto& t : threads) t.join();
  if (errors.load() > 0) std::fprintf(stderr, "http_bench: %llu failed requests\n", (unsigned long long)errors.load());
  return Load{Now() - t0, n.load(), client_cpu.load(), ProcessCpu() - p0};
}

// The options every daemon of the bench starts from: ephemeral, loopback, the bench's admin key.
locd::server::ServerOptions BenchOptions() {
  locd::server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.admin_key = kKey;
  o.engine.workers = 2;
  return o;
}

void StartOrExit(locd::server::LocdServer& server) {
  if (auto st = server.Start(); !st.ok()) {
    std::fprintf(stderr, "http_bench: %s\n", st.ToString().c_str());
    std::exit(1);
  }
}

// 3. One tenant's share of the HTTP workers (--http-tenant-requests). A daemon of its own with
// --http-threads 4 and two tenants: "quiet" reads its site (a small body) in a loop, one request
// at a time, while "flood" either does nothing, reads its large map (250,000 tags, ~15 MB of JSON: more than the kernel buffers a non-reading client)
// from 8 threads as fast as it can, or opens 80 connections that ask for the map and never read
// the answer (each blocks a worker writing it until civetweb's 10 s request timeout; the pool is
// --http-threads + --http-max-streams = 68 workers). Quiet's latency per request, flood's answers.
struct ShareRun {
  std::vector<double> quiet_ms;  // latency of each of quiet's requests
  uint64_t quiet_failed = 0;
  uint64_t flood_ok = 0, flood_refused = 0;
  double seconds = 0;
};

// Tenant `t` with site "hall" (`map_tags` explicit tags, or a 10 x 10 grid) and a read key;
// `query_cpu_ms` its max_query_cpu_ms_per_s (0: the default).
std::string CreateTenantWithKey(v1::Admin::Stub* admin, const std::string& t, int map_tags, int64_t query_cpu_ms = 0) {
  {
    grpc::ClientContext c;
    Auth(&c);
    v1::CreateTenantRequest r;
    r.set_tenant_id(t);
    if (query_cpu_ms > 0) r.mutable_tenant()->mutable_quota()->set_max_query_cpu_ms_per_s(query_cpu_ms);
    v1::Tenant out;
    Check(admin->CreateTenant(&c, r, &out), "CreateTenant");
  }
  {
    grpc::ClientContext c;
    Auth(&c);
    v1::CreateSiteRequest r;
    r.set_parent("tenants/" + t);
    r.set_site_id("hall");
    for (int i = 0; i < map_tags; ++i) {
      v1::Tag* tag = r.mutable_map()->add_tags();
      tag->set_id("tag-" + std::to_string(i));
      tag->set_x(0.25 * (i % 400));
      tag->set_y(0.25 * (i / 400));
    }
    if (map_tags == 0) {
      auto* g = r.mutable_map()->add_tag_grids();
      g->set_id_prefix("T");
      g->set_pitch(1);
      g->set_rows(10);
      g->set_cols(10);
    }
    v1::Site out;
    Check(admin->CreateSite(&c, r, &out), "CreateSite");
  }
  grpc::ClientContext c;
  Auth(&c);
  v1::CreateApiKeyRequest r;
  r.set_parent("tenants/" + t);
  r.mutable_api_key()->set_role(v1::ROLE_READ);
  v1::CreateApiKeyResponse out;
  Check(admin->CreateApiKey(&c, r, &out), "CreateApiKey");
  return out.secret();
}

ShareRun TenantShare(int tenant_requests, const std::string& flood, int flood_clients, double seconds) {
  locd::server::ServerOptions o = BenchOptions();
  o.http_listen = "127.0.0.1:0";
  o.http_threads = 4;
  o.http_tenant_requests = tenant_requests;
  locd::server::LocdServer server(o);
  StartOrExit(server);
  auto admin = v1::Admin::NewStub(grpc::CreateChannel(server.loopback_address(), grpc::InsecureChannelCredentials()));
  const std::string quiet_key = CreateTenantWithKey(admin.get(), "quiet", 0);
  // flood's CPU quota for reads off: this section measures the share of the workers alone.
  const std::string flood_key = CreateTenantWithKey(admin.get(), "flood", 250'000, 1'000'000);
  const int port = server.http_port();
  const std::string map_path = "/v1/tenants/flood/sites/hall/map";
  ShareRun out;
  std::atomic<bool> stop{false};
  std::atomic<uint64_t> ok{0}, refused{0};
  std::vector<std::thread> flooders;
  std::vector<int> stalled;
  if (flood == "reads") {
    for (int i = 0; i < flood_clients; ++i)
      flooders.emplace_back([&] {
        while (!stop.load()) {
          httplib::Client cli("127.0.0.1", port);
          cli.set_read_timeout(15, 0);
          auto res = cli.Get(map_path, {{"Authorization", "Bearer " + flood_key}});
          if (res && res->status == 200) ok.fetch_add(1);
          if (res && res->status == 429) refused.fetch_add(1);
        }
      });
  } else if (flood == "stalled") {
    for (int i = 0; i < flood_clients; ++i) {
      const int fd = socket(AF_INET, SOCK_STREAM, 0);
      int small = 2048;
      setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
      sockaddr_in addr{};
      addr.sin_family = AF_INET;
      addr.sin_port = htons(static_cast<uint16_t>(port));
      addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) std::exit(1);
      const std::string req = "GET " + map_path + " HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + flood_key + "\r\n\r\n";
      if (send(fd, req.data(), req.size(), 0) != static_cast<ssize_t>(req.size())) std::exit(1);
      stalled.push_back(fd);
    }
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the flood under way
  const double t0 = Now();
  while (Now() - t0 < seconds) {
    httplib::Client cli("127.0.0.1", port);
    cli.set_read_timeout(15, 0);
    const double r0 = Now();
    auto res = cli.Get("/v1/tenants/quiet/sites/hall", {{"Authorization", "Bearer " + quiet_key}});
    if (res && res->status == 200) {
      out.quiet_ms.push_back(1e3 * (Now() - r0));
    } else {
      ++out.quiet_failed;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  out.seconds = Now() - t0;
  stop.store(true);
  for (auto& t : flooders) t.join();
  for (int fd : stalled) close(fd);
  out.flood_ok = ok.load();
  out.flood_refused = refused.load();
  server.Shutdown();
  return out;
}

// Pins the calling thread to CPU `cpu` (no-op on a 1-core machine).
void PinTo(int cpu) {
  if (std::thread::hardware_concurrency() < 2) return;
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  pthread_setaffinity_np(pthread_self(), sizeof set, &set);
}

// 4. The same question over gRPC Query calls (which run on the query executor: --query-threads
// 4 here, at most `tenant_calls` of a tenant at a time): "quiet" reads one pose (GetPose) in a
// loop, one call at a time with 10 ms between them, while "flood" does nothing or lists the
// poses of its 1000-device site (ListPoses, pageSize 1000: ~7 ms of daemon CPU each) from
// `flood_clients` threads as fast as it can. The daemon (every thread it starts) and quiet run
// on CPU 0, flood's client threads on CPU 1 — their parsing of 370 kB answers would otherwise
// take the daemon's CPU, which remote clients do not.
ShareRun GrpcShare(int tenant_calls, int64_t flood_query_cpu_ms, int flood_clients, double seconds) {
  PinTo(0);
  locd::server::ServerOptions o = BenchOptions();
  o.query_threads = 4;
  o.query_tenant_calls = tenant_calls;
  locd::server::LocdServer server(o);
  StartOrExit(server);
  auto channel = grpc::CreateChannel(server.loopback_address(), grpc::InsecureChannelCredentials());
  auto admin = v1::Admin::NewStub(channel);
  auto ingest = v1::Ingest::NewStub(channel);
  (void)CreateTenantWithKey(admin.get(), "quiet", 0);
  const std::string flood_key = CreateTenantWithKey(admin.get(), "flood", 0, flood_query_cpu_ms);
  auto add_devices = [&](const std::string& t, int n) {
    v1::EventBatch b;
    b.set_site("tenants/" + t + "/sites/hall");
    for (int i = 0; i < n; ++i) {
      grpc::ClientContext c;
      Auth(&c);
      v1::CreateDeviceRequest r;
      r.set_parent("tenants/" + t + "/sites/hall");
      r.set_device_id("d" + std::to_string(i));
      r.mutable_device()->set_kind(v1::DEVICE_KIND_VEHICLE);
      r.mutable_device()->mutable_filter()->set_kind("odometry");
      v1::Device d;
      Check(admin->CreateDevice(&c, r, &d), "CreateDevice");
      auto* e = b.add_events();
      e->set_device("d" + std::to_string(i));
      e->set_seq(1);
      *e->mutable_time() = locd::convert::TimestampFromSeconds(1.0);
      e->mutable_odometry()->set_dx(0.05);
    }
    b.set_flush(true);
    grpc::ClientContext c;
    Auth(&c);
    v1::IngestAck ack;
    Check(ingest->WriteEvents(&c, b, &ack), "WriteEvents");
  };
  add_devices("quiet", 1);
  add_devices("flood", 1000);
  // Each tenant's client on a connection of its own, as remote clients are (channels with the
  // same arguments would share one HTTP/2 connection: quiet's answers queued behind flood's).
  auto own_channel = [&] {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    return grpc::CreateCustomChannel(server.loopback_address(), grpc::InsecureChannelCredentials(), args);
  };
  auto query = v1::Query::NewStub(own_channel());
  // flood from a process of its own on CPU 1 (tests/bench/grpc_flood.py): its gRPC library and
  // its parsing do not share the daemon's threads and core, as a remote client's would not.
  FILE* flood = nullptr;
  if (flood_clients > 0) {
    const std::string pin = std::thread::hardware_concurrency() >= 2 ? "taskset -c 1 " : "";
    const std::string cmd = std::string("PYTHONPATH=") + LOCD_PYTHONPATH + " " + pin + "/usr/bin/python3 " +
                            LOCD_SOURCE_DIR + "/tests/bench/grpc_flood.py " + server.loopback_address() + " " +
                            flood_key + " tenants/flood/sites/hall " + std::to_string(flood_clients) + " " +
                            std::to_string(seconds + 1.0);
    flood = popen(cmd.c_str(), "r");
    if (flood == nullptr) std::exit(1);
    std::this_thread::sleep_for(std::chrono::milliseconds(700));  // python started, the flood under way
  }
  ShareRun out;
  const double t0 = Now();
  while (Now() - t0 < seconds) {
    grpc::ClientContext c;
    Auth(&c);
    v1::GetPoseRequest r;
    r.set_device("tenants/quiet/sites/hall/devices/d0");
    v1::Pose pose;
    const double r0 = Now();
    if (query->GetPose(&c, r, &pose).ok()) {
      out.quiet_ms.push_back(1e3 * (Now() - r0));
    } else {
      ++out.quiet_failed;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  out.seconds = Now() - t0;
  if (flood != nullptr) {
    char line[256] = {0};
    const bool got = std::fgets(line, sizeof line, flood) != nullptr;
    pclose(flood);
    const char* ok_at = got ? std::strstr(line, "\"ok\": ") : nullptr;
    const char* refused_at = got ? std::strstr(line, "\"refused\": ") : nullptr;
    const char* secs_at = got ? std::strstr(line, "\"seconds\": ") : nullptr;
    if (ok_at == nullptr || refused_at == nullptr || secs_at == nullptr) {
      std::fprintf(stderr, "http_bench: grpc_flood.py printed '%s'\n", line);
      std::exit(1);
    }
    const double flood_s = std::atof(secs_at + 11);
    out.flood_ok = static_cast<uint64_t>(std::atof(ok_at + 6) * out.seconds / flood_s);
    out.flood_refused = static_cast<uint64_t>(std::atof(refused_at + 11) * out.seconds / flood_s);
  }
  server.Shutdown();
  cpu_set_t all;
  CPU_ZERO(&all);
  for (unsigned c = 0; c < std::thread::hardware_concurrency(); ++c) CPU_SET(c, &all);
  pthread_setaffinity_np(pthread_self(), sizeof all, &all);
  return out;
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))];
}

}  // namespace

int main(int argc, char** argv) {
  int devices = 1000, clients = 2, watchers = 10;
  double seconds = 3, rounds_hz = 10;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--devices") devices = std::atoi(argv[i + 1]);
    else if (a == "--seconds") seconds = std::atof(argv[i + 1]);
    else if (a == "--clients") clients = std::atoi(argv[i + 1]);
    else if (a == "--watchers") watchers = std::atoi(argv[i + 1]);
    else if (a == "--rounds-hz") rounds_hz = std::atof(argv[i + 1]);
    else {
      std::fprintf(stderr, "http_bench: unknown flag %s\n", a.c_str());
      return 2;
    }
  }
  locd::server::ServerOptions o = BenchOptions();
  o.http_listen = "127.0.0.1:0";
  o.http_max_streams = watchers + 4;
  locd::server::LocdServer server(o);
  StartOrExit(server);
  auto channel = grpc::CreateChannel(server.loopback_address(), grpc::InsecureChannelCredentials());
  auto admin = v1::Admin::NewStub(channel);
  auto query = v1::Query::NewStub(channel);
  auto ingest = v1::Ingest::NewStub(channel);
  auto watch = v1::Watch::NewStub(channel);
  const std::string site = "tenants/bench/sites/hall";
  {
    grpc::ClientContext c;
    Auth(&c);
    v1::CreateTenantRequest r;
    r.set_tenant_id("bench");
    r.mutable_tenant()->mutable_quota()->set_max_watchers(1000);
    r.mutable_tenant()->mutable_quota()->set_max_watch_updates_per_s(100'000'000);
    v1::Tenant t;
    Check(admin->CreateTenant(&c, r, &t), "CreateTenant");
  }
  {
    grpc::ClientContext c;
    Auth(&c);
    v1::CreateSiteRequest r;
    r.set_parent("tenants/bench");
    r.set_site_id("hall");
    auto* g = r.mutable_map()->add_tag_grids();
    g->set_id_prefix("T");
    g->set_pitch(1);
    g->set_rows(40);
    g->set_cols(40);
    v1::Site s;
    Check(admin->CreateSite(&c, r, &s), "CreateSite");
  }
  char id[32];
  for (int i = 0; i < devices; ++i) {
    grpc::ClientContext c;
    Auth(&c);
    v1::CreateDeviceRequest r;
    r.set_parent(site);
    std::snprintf(id, sizeof id, "agv-%04d", i);
    r.set_device_id(id);
    r.mutable_device()->set_kind(v1::DEVICE_KIND_VEHICLE);
    r.mutable_device()->mutable_filter()->set_kind("odometry");
    v1::Device d;
    Check(admin->CreateDevice(&c, r, &d), "CreateDevice");
  }
  uint64_t seq = 0;
  double t_dev = 1.0;
  auto round = [&] {
    v1::EventBatch b;
    b.set_site(site);
    ++seq;
    t_dev += 0.1;
    for (int i = 0; i < devices; ++i) {
      std::snprintf(id, sizeof id, "agv-%04d", i);
      auto* e = b.add_events();
      e->set_device(id);
      e->set_seq(seq);
      *e->mutable_time() = locd::convert::TimestampFromSeconds(t_dev);
      e->mutable_odometry()->set_dx(0.05);
    }
    b.set_flush(true);
    grpc::ClientContext c;
    Auth(&c);
    v1::IngestAck ack;
    Check(ingest->WriteEvents(&c, b, &ack), "WriteEvents");
  };
  round();

  // 1. ListPoses over gRPC and HTTP.
  std::printf("# http_bench: %d devices, %d client threads, %.0f s per run, %u cores\n\n", devices, clients, seconds,
              std::thread::hardware_concurrency());
  size_t grpc_bytes = 0, http_bytes = 0;
  auto list_poses = [&](v1::ListPosesResponse* resp) {
    grpc::ClientContext c;
    Auth(&c);
    v1::ListPosesRequest r;
    r.set_site(site);
    r.set_page_size(devices);
    return query->ListPoses(&c, r, resp);
  };
  Load g = Hammer(clients, seconds, [&] {
    v1::ListPosesResponse resp;
    if (!list_poses(&resp).ok() || resp.poses_size() != std::min(devices, 1000)) return false;
    grpc_bytes = resp.ByteSizeLong();
    return true;
  });
  const std::string path = "/v1/" + site + "/poses?pageSize=" + std::to_string(devices);
  const int http_port = server.http_port();
  Load h = Hammer(clients, seconds, [&] {
    httplib::Client cli("127.0.0.1", http_port);
    auto res = cli.Get(path, {{"Authorization", std::string("Bearer ") + kKey}});
    if (!res || res->status != 200) return false;
    http_bytes = res->body.size();
    return true;
  });
  auto row = [](const char* name, const Load& l, size_t bytes) {
    std::printf("| %s | %.0f | %.2f | %zu |\n", name, static_cast<double>(l.count) / l.seconds,
                1e3 * l.daemon_cpu() / static_cast<double>(l.count), bytes);
  };
  std::printf("| ListPoses of %d poses | requests/s | daemon CPU ms/request | response bytes |\n|---|---|---|---|\n",
              devices);
  row("gRPC (protobuf)", g, grpc_bytes);
  row("HTTP (JSON)", h, http_bytes);
  std::printf("\nHTTP/gRPC: throughput %.2f, daemon CPU per request %.2f\n\n",
              (static_cast<double>(h.count) / h.seconds) / (static_cast<double>(g.count) / g.seconds),
              (h.daemon_cpu() / static_cast<double>(h.count)) / (g.daemon_cpu() / static_cast<double>(g.count)));

  // 1b. The JSON encoding alone, on one ListPoses answer of the site: server/json.h's writer
  // against protobuf's MessageToJsonString with the same options (the reason the writer exists).
  {
    v1::ListPosesResponse resp;
    Check(list_poses(&resp), "ListPoses");
    google::protobuf::util::JsonPrintOptions opts;
    opts.always_print_primitive_fields = true;
    auto time_per = [](const std::function<size_t()>& encode) {
      size_t bytes = 0;
      int n = 0;
      const double t0 = ThreadCpu();
      while (ThreadCpu() - t0 < 1.0) {
        bytes += encode();
        ++n;
      }
      return std::make_pair(1e3 * (ThreadCpu() - t0) / n, bytes / std::max(1, n));
    };
    const auto mine = time_per([&] { return locd::server::ProtoJson(resp).size(); });
    const auto lib = time_per([&] {
      std::string out;
      (void)google::protobuf::util::MessageToJsonString(resp, &out, opts);
      return out.size();
    });
    std::printf("| JSON encoding of %d poses | CPU ms/response | bytes |\n|---|---|---|\n", resp.poses_size());
    std::printf("| server/json.h ProtoJson | %.2f | %zu |\n| protobuf MessageToJsonString | %.2f | %zu |\n", mine.first,
                mine.second, lib.first, lib.second);
    std::printf("\nMessageToJsonString/ProtoJson: CPU per response %.1f\n\n", lib.first / mine.first);
  }

  // 2. Live delivery: none, gRPC Watch, SSE.
  auto drive = [&](double secs) {
    const double t0 = Now();
    int k = 0;
    while (Now() - t0 < secs) {
      round();
      ++k;
      const double next = t0 + k / rounds_hz;
      while (Now() < next) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  };
  struct Run {
    const char* name;
    uint64_t messages = 0;
    double cpu = 0, client_cpu = 0;
  };
  std::vector<Run> runs;
  for (const char* mode : {"none", "grpc", "sse"}) {
    std::atomic<bool> stop{false};
    std::atomic<uint64_t> messages{0};
    std::vector<std::thread> readers;
    std::vector<std::unique_ptr<grpc::ClientContext>> ctxs;
    for (int w = 0; mode != std::string("none") && w < watchers; ++w) {
      if (mode == std::string("grpc")) {
        ctxs.push_back(std::make_unique<grpc::ClientContext>());
        grpc::ClientContext* c = ctxs.back().get();
        Auth(c);
        readers.emplace_back([&, c] {
          v1::WatchRequest r;
          r.set_site(site);
          r.set_send_initial(false);
          auto reader = watch->Watch(c, r);
          v1::WatchResponse resp;
          while (reader->Read(&resp))
            if (resp.has_pose()) messages.fetch_add(1);
          reader->Finish();
        });
      } else {
        readers.emplace_back([&] {
          httplib::Client cli("127.0.0.1", http_port);
          cli.set_read_timeout(60, 0);
          std::string tail;
          cli.Get("/v1/" + site + "/events?sendInitial=false", {{"Authorization", std::string("Bearer ") + kKey}},
                  [&](const char* data, size_t len) {
                    // Count "event: pose" lines; a line may straddle chunks.
                    tail.append(data, len);
                    size_t pos = 0, hit;
                    while ((hit = tail.find("event: pose\n", pos)) != std::string::npos) {
                      messages.fetch_add(1);
                      pos = hit + 12;
                    }
                    tail.erase(0, tail.size() > 11 ? std::max(pos, tail.size() - 11) : 0);
                    return !stop.load();
                  });
        });
      }
    }
    for (int i = 0; i < 200 && server.hub().subscriber_count() < static_cast<size_t>(readers.size()); ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    auto readers_cpu = [&] {
      double sum = 0;
      for (auto& t : readers) sum += CpuOf(t);
      return sum;
    };
    const double p0 = ProcessCpu(), r0 = readers_cpu(), d0 = ThreadCpu();
    messages.store(0);
    drive(seconds);
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the last round delivered
    const uint64_t got = messages.load();
    const double cpu = ProcessCpu() - p0, client_cpu = readers_cpu() - r0 + ThreadCpu() - d0;
    stop.store(true);
    for (auto& c : ctxs) c->TryCancel();
    // SSE readers see `stop` at their next chunk (a keep-alive at the latest); wake them sooner.
    if (mode == std::string("sse")) round();
    for (auto& t : readers) t.join();
    runs.push_back({mode, got, cpu, client_cpu});
  }
  std::printf("| live delivery, %d devices x %.0f Hz, %d watchers | pose messages delivered | daemon CPU s | "
              "daemon CPU µs/message above no watchers |\n|---|---|---|---|\n",
              devices, rounds_hz, watchers);
  for (const auto& r : runs) {
    const double daemon = r.cpu - r.client_cpu;
    const double above = r.messages > 0 ? 1e6 * (daemon - (runs[0].cpu - runs[0].client_cpu)) / r.messages : 0;
    std::printf("| %s | %llu | %.2f | %s |\n", r.name, (unsigned long long)r.messages, daemon,
                r.messages > 0 ? std::to_string(above).substr(0, 5).c_str() : "—");
  }
  if (runs[1].messages > 0 && runs[2].messages > 0) {
    const double base = runs[0].cpu - runs[0].client_cpu;
    std::printf("\nSSE/gRPC Watch: daemon CPU per message %.2f\n",
                ((runs[2].cpu - runs[2].client_cpu - base) / runs[2].messages) /
                    ((runs[1].cpu - runs[1].client_cpu - base) / runs[1].messages));
  }
  server.Shutdown();

  // 3. A tenant's share of the HTTP workers.
  {
    std::printf("\n| tenant share (--http-threads 4), flood | quiet requests | quiet p50 ms | "
                "quiet p99 ms | quiet max ms | quiet failed | flood 200/s | flood 429/s |\n"
                "|---|---|---|---|---|---|---|---|\n");
    std::pair<double, double> base{0, 0};  // quiet p50, p99 without flood
    std::vector<std::pair<std::string, std::pair<double, double>>> ratios;
    for (const char* flood : {"none", "reads", "stalled"})
      for (int share : {256, 0}) {
        if (std::string(flood) == "none" && share == 256) continue;
        const ShareRun r = TenantShare(share, flood, std::string(flood) == "stalled" ? 80 : 8, seconds);
        const double p50 = Percentile(r.quiet_ms, 0.5), p99 = Percentile(r.quiet_ms, 0.99);
        if (std::string(flood) == "none") base = {p50, p99};
        const std::string name = std::string(share == 256 ? "no share (256)" : "share 2 (default)") + ", " +
                                 (std::string(flood) == "none" ? "no flood"
                                  : std::string(flood) == "reads" ? "8 clients read the map"
                                                                  : "80 clients never read the map");
        std::printf("| %s | %zu | %.2f | %.2f | %.1f | %llu | %.1f | %.1f |\n", name.c_str(), r.quiet_ms.size(), p50,
                    p99, r.quiet_ms.empty() ? 0.0 : *std::max_element(r.quiet_ms.begin(), r.quiet_ms.end()),
                    (unsigned long long)r.quiet_failed, r.flood_ok / r.seconds, r.flood_refused / r.seconds);
        if (std::string(flood) != "none") ratios.emplace_back(name, std::make_pair(p50, p99));
      }
    std::printf("\nquiet p50 and p99 under flood / without flood:");
    for (const auto& [name, p] : ratios)
      std::printf(" %s: %.1f, %.1f;", name.c_str(), base.first > 0 ? p.first / base.first : 0,
                  base.second > 0 ? p.second / base.second : 0);
    std::printf("\n");
  }
  // 4. The same over gRPC Query calls.
  {
    std::printf("\n| gRPC Query (--query-threads 4), flood by ListPoses of 1000 poses | quiet GetPose calls | quiet p50 ms | "
                "quiet p99 ms | quiet max ms | quiet failed | flood answered/s | flood refused/s |\n"
                "|---|---|---|---|---|---|---|---|\n");
    std::pair<double, double> base{0, 0};
    struct Config {
      int calls;
      int64_t cpu_ms;  // flood's max_query_cpu_ms_per_s; 0 = the default (500)
      int clients;
    };
    for (const Config& k : {Config{2, 0, 0}, Config{256, 1'000'000, 16}, Config{2, 1'000'000, 16}, Config{2, 0, 16}}) {
      const ShareRun r = GrpcShare(k.calls, k.cpu_ms, k.clients, seconds);
      const double p50 = Percentile(r.quiet_ms, 0.5), p99 = Percentile(r.quiet_ms, 0.99);
      const int clients = k.clients;
      if (clients == 0) base = {p50, p99};
      const std::string name = std::string(k.calls == 256 ? "no share (256)" : "share 2 (default)") + ", " +
                               (k.cpu_ms > 0 ? "no CPU quota" : "CPU quota 500 ms/s (default)") + ", " +
                               std::to_string(clients) + " flood clients";
      std::printf("| %s | %zu | %.2f | %.2f | %.1f | %llu | %.1f | %.1f |\n", name.c_str(), r.quiet_ms.size(), p50,
                  p99, r.quiet_ms.empty() ? 0.0 : *std::max_element(r.quiet_ms.begin(), r.quiet_ms.end()),
                  (unsigned long long)r.quiet_failed, r.flood_ok / r.seconds, r.flood_refused / r.seconds);
      if (clients > 0)
        std::printf("\nquiet p50 and p99, %s / no flood: %.1f, %.1f\n\n", name.c_str(),
                    base.first > 0 ? p50 / base.first : 0, base.second > 0 ? p99 / base.second : 0);
    }
  }
  return 0;
}
