// LocdServer: the daemon in one object — key store, catalog, engine (shard workers), watch
// hub and the gRPC server with the Admin, Ingest, Query and Watch services, grpc.health.v1
// and server reflection. `locd` (server/main.cc) is a thin wrapper around it; tests and the
// demo run it in-process.
//
// Thread safety: Start/Shutdown from one controlling thread; the accessors return thread-safe
// objects.
#pragma once

#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "core/common/status.h"
#include "server/catalog.h"
#include "server/engine.h"
#include "server/recovery.h"

namespace grpc {
class Server;
class Service;
}  // namespace grpc

namespace locd::server {

class KeyStore;
class WatchHub;
class StreamRegistry;
class FairExecutor;
class HttpServer;
class Metrics;
class WebhookDispatcher;

struct ServerOptions {
  std::string listen = "127.0.0.1:50051";  // HOST:PORT; port 0 picks a free port
  // HTTP server for /metrics (server/http_server.h); empty = none, and no metrics recorded.
  std::string http_listen;
  int http_threads = 4;       // HTTP workers for requests (/metrics, JSON API)
  int http_max_streams = 64;  // concurrent SSE streams (each holds one more HTTP worker)
  // Per tenant (the caller's key): JSON API requests running and SSE streams open at a time;
  // 0 = the default, max(1, http_threads / 2) and max(1, http_max_streams / 4).
  int http_tenant_requests = 0;
  int http_tenant_streams = 0;
  // Query calls run on a pool of query_threads (0 = max(4, cores)), at most query_tenant_calls
  // of one tenant at a time (0 = max(1, query_threads / 2)), tenants round robin.
  int query_threads = 0;
  int query_tenant_calls = 0;
  std::chrono::milliseconds http_keepalive{15000};  // SSE keep-alive comment interval
  std::chrono::milliseconds http_stream_write_timeout{10000};  // a stream blocked this long is closed
  bool insecure_dev = false;             // allow calls without a key (as global admin)
  std::string admin_key;                 // bootstrap global admin key (required unless insecure_dev)
  // TLS: all three are PEM file contents (not paths). Empty cert = plaintext.
  std::string tls_cert_pem;
  std::string tls_key_pem;
  std::string tls_client_ca_pem;         // non-empty: require and verify client certificates
  EngineOptions engine;
  // Durability (docs/operations.md "Data dir"). Empty data_dir = ephemeral (memory only).
  std::string data_dir;
  SyncMode sync = SyncMode::kAlways;
  std::chrono::milliseconds sync_interval{100};  // --sync interval:MS
  size_t max_batch_events = 10000;
  int max_inflight_batches = 8;          // per ingest stream
  std::chrono::milliseconds max_clock_skew{300'000};  // device times further ahead of the server clock refused
  uint64_t max_seq_gap = 1'000'000;      // seq jumps beyond this past the accepted seq refused
  size_t watch_max_zone_events = 1024;   // per subscriber
  // Webhooks (server/webhooks.h, docs/operations.md "Webhooks"). webhook_allow: the hosts and
  // CIDRs webhooks may call (comma list); empty = none.
  std::string webhook_allow;
  size_t webhook_queue = 10'000;                          // events queued per webhook
  std::chrono::milliseconds webhook_connect_timeout{2000};
  std::chrono::milliseconds webhook_timeout{5000};        // send / receive of one attempt
  std::chrono::milliseconds webhook_retry_min{500};       // first retry delay (then doubled)
  std::chrono::milliseconds webhook_retry_max{60'000};    // backoff bound
  std::string webhook_ca_file;  // PEM roots that https:// targets are verified against (empty: the system's)
  int max_message_bytes = 16 * 1024 * 1024;
  std::chrono::milliseconds shutdown_grace{5000};  // then open calls are cancelled
  EstimatorFactory estimator_factory;    // empty = core MakeEstimator
  // Called when a worker has been stuck for engine.stall_exit (Engine::set_on_stall_exit);
  // empty = log and std::_Exit(kExitStalled). Tests replace it.
  std::function<void(const std::string&)> on_stall_exit;
};

// The daemon's exit code when a stuck worker ended it (EX_SOFTWARE): restart it.
inline constexpr int kExitStalled = 70;

// The default estimator factory: core MakeEstimator (core/filters/factory.h).
EstimatorFactory DefaultEstimatorFactory();
// Filter kinds the default factory knows.
std::vector<std::string> AvailableFilterKinds();

class LocdServer {
 public:
  explicit LocdServer(ServerOptions options);
  ~LocdServer();  // Shutdown()
  LocdServer(const LocdServer&) = delete;
  LocdServer& operator=(const LocdServer&) = delete;

  // Opens the data dir, binds, recovers the stored state (health NOT_SERVING and every call
  // UNAVAILABLE meanwhile), then serves. FAILED_PRECONDITION without keys and without
  // insecure_dev, or when another process holds the data dir; UNAVAILABLE if the address
  // cannot be bound; INTERNAL for a corrupt or unreadable store (nothing is served then).
  Status Start();
  const RecoveryReport& recovery() const { return recovery_; }
  // A consistent copy of the data dir in `dir` (must not exist): everything committed before
  // the call. FAILED_PRECONDITION when ephemeral.
  struct BackupInfo {
    uint64_t last_lsn = 0;
    uint64_t bytes = 0;
  };
  StatusOr<BackupInfo> Backup(const std::string& dir);
  Store* store() { return store_.get(); }
  CommitLog& commit_log() { return *log_; }
  // The bound port (after Start).
  int port() const { return port_; }
  // The bound HTTP port (after Start; 0 without http_listen).
  int http_port() const;
  // SSE streams open on the HTTP server now (0 without http_listen).
  int http_open_streams() const;
  // The metrics (null without http_listen).
  Metrics* metrics() { return metrics_.get(); }
  // "127.0.0.1:PORT" style address to reach this server on loopback.
  std::string loopback_address() const;

  // Graceful shutdown: health NOT_SERVING, stop accepting, end watch streams and ingest
  // streams (after acknowledging their batches in flight), wait up to shutdown_grace for
  // calls to finish (then cancel them), drain the shard queues and stop the workers.
  // Idempotent.
  void Shutdown();

  Catalog& catalog() { return *catalog_; }
  KeyStore& keys() { return *keys_; }
  Engine& engine() { return *engine_; }
  // After Shutdown(): workers that were stuck and abandoned (then the process must _Exit).
  int abandoned_shards() const { return abandoned_shards_; }
  WatchHub& hub() { return *hub_; }
  WebhookDispatcher& webhooks() { return *webhooks_; }
  const ServerOptions& options() const { return options_; }

 private:
  Status OpenState();

  ServerOptions options_;
  std::unique_ptr<Store> store_;
  std::unique_ptr<CommitLog> log_;
  std::unique_ptr<KeyStore> keys_;
  std::unique_ptr<WatchHub> hub_;
  std::unique_ptr<WebhookDispatcher> webhooks_;  // outlives the engine (the hub calls it)
  std::unique_ptr<Engine> engine_;
  std::unique_ptr<Catalog> catalog_;
  std::unique_ptr<StreamRegistry> streams_;
  std::unique_ptr<FairExecutor> admin_executor_;
  std::unique_ptr<FairExecutor> query_executor_;
  int abandoned_shards_ = 0;
  std::vector<std::unique_ptr<grpc::Service>> services_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::unique_ptr<Metrics> metrics_;
  std::unique_ptr<HttpServer> http_;
  std::atomic<bool> shutting_down_{false};
  std::atomic<bool> ready_{false};
  RecoveryReport recovery_;
  std::thread history_loader_;
  bool started_ = false;
  bool shut_down_ = false;
};

}  // namespace locd::server
