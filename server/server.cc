#include "server/server.h"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>

#include <cstdlib>
#include <filesystem>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/impl/service_type.h>
#include <grpcpp/support/server_interceptor.h>
#include <spdlog/spdlog.h>

#include "locd/store/v1/store.pb.h"
#include "server/auth.h"
#include "server/http_api.h"
#include "server/http_server.h"
#include "server/metrics.h"
#include "server/services.h"
#include "server/fair_executor.h"
#include "server/stream_registry.h"
#include "server/watch_hub.h"
#include "server/web/web_assets.h"
#include "server/webhooks.h"

#include "core/filters/factory.h"

namespace locd::server {

EstimatorFactory DefaultEstimatorFactory() {
  return [](const DeviceConfig& cfg, std::shared_ptr<const SiteMap> map) { return MakeEstimator(cfg, std::move(map)); };
}

std::vector<std::string> AvailableFilterKinds() { return KnownFilterKinds(); }

namespace {

// Counts every finished RPC by (tenant, method, code) into Metrics. The tenant is the
// x-tenant header when it names an existing tenant (labels stay bounded by the catalog), else "".
class RpcMetricsInterceptor final : public grpc::experimental::Interceptor {
 public:
  RpcMetricsInterceptor(grpc::experimental::ServerRpcInfo* info, Metrics* metrics, const Catalog* catalog)
      : method_(info->method()), metrics_(metrics), catalog_(catalog) {}
  ~RpcMetricsInterceptor() override {
    if (!counted_) Count(grpc::StatusCode::CANCELLED);  // ended without a status (cancelled)
  }

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    using grpc::experimental::InterceptionHookPoints;
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_RECV_INITIAL_METADATA)) {
      auto* md = methods->GetRecvInitialMetadata();
      auto it = md->find("x-tenant");
      if (it != md->end()) tenant_.assign(it->second.data(), it->second.size());
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS))
      Count(methods->GetSendStatus().error_code());
    methods->Proceed();
  }

 private:
  void Count(grpc::StatusCode code) {
    counted_ = true;
    if (!tenant_.empty() && !catalog_->Usage(tenant_).ok()) tenant_.clear();
    metrics_->CountRpc(tenant_, method_, static_cast<int>(code));
  }

  const std::string method_;
  Metrics* const metrics_;
  const Catalog* const catalog_;
  std::string tenant_;
  bool counted_ = false;
};

class RpcMetricsFactory final : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  RpcMetricsFactory(Metrics* metrics, const Catalog* catalog) : metrics_(metrics), catalog_(catalog) {}
  grpc::experimental::Interceptor* CreateServerInterceptor(grpc::experimental::ServerRpcInfo* info) override {
    return new RpcMetricsInterceptor(info, metrics_, catalog_);
  }

 private:
  Metrics* const metrics_;
  const Catalog* const catalog_;
};

}  // namespace

LocdServer::LocdServer(ServerOptions options) : options_(std::move(options)) {
  if (!options_.http_listen.empty()) {
    metrics_ = std::make_unique<Metrics>();
    options_.engine.pipeline.filter_timing = &metrics_->filter_update;
  }
  keys_ = std::make_unique<KeyStore>();
  WatchHub::Options ho;
  ho.max_zone_events = options_.watch_max_zone_events;
  hub_ = std::make_unique<WatchHub>(ho);
  streams_ = std::make_unique<StreamRegistry>();
  admin_executor_ = std::make_unique<FairExecutor>(4);
  const int query_threads = options_.query_threads > 0
                                ? options_.query_threads
                                : std::max(4, static_cast<int>(std::thread::hardware_concurrency()));
  query_executor_ = std::make_unique<FairExecutor>(
      query_threads, options_.query_tenant_calls > 0 ? options_.query_tenant_calls : std::max(1, query_threads / 2));
}

LocdServer::~LocdServer() { Shutdown(); }

Status LocdServer::OpenState() {
  uint64_t last_lsn = 0;
  if (!options_.data_dir.empty()) {
    StoreOptions so;
    so.dir = options_.data_dir;
    so.sync = options_.sync;
    LOCD_ASSIGN_OR_RETURN(store_, Store::Open(so));
    LOCD_ASSIGN_OR_RETURN(last_lsn, store_->LastLsn());
  }
  log_ = std::make_unique<CommitLog>(store_.get(), options_.sync, options_.sync_interval, last_lsn);
  engine_ = std::make_unique<Engine>(options_.engine, hub_.get(), log_.get(), store_.get());
  // A worker stuck for --stall-exit-ms (also during recovery): only a restart frees it; the
  // next start skips the marked event and quarantines its device.
  engine_->set_on_stall_exit(options_.on_stall_exit ? options_.on_stall_exit : [](const std::string& why) {
    spdlog::critical("watchdog: {}; ending the process (exit code {}) for its supervisor to restart it", why,
                     kExitStalled);
    spdlog::default_logger()->flush();
    std::_Exit(kExitStalled);
  });
  catalog_ = std::make_unique<Catalog>(engine_.get(), hub_.get(), keys_.get(),
                                       options_.estimator_factory ? options_.estimator_factory
                                                                  : DefaultEstimatorFactory());
  catalog_->set_webhooks(webhooks_.get());
  if (store_) {
    Engine* engine = engine_.get();
    keys_->SetPersist([engine](const std::string& hash, const ApiKeyInfo* info) {
      return engine->WriteCatalog([&](uint64_t, WriteSet* w) {
        if (info == nullptr) {
          w->Delete(WriteSet::kCatalog, Catalog::KeyKey(hash));
          return;
        }
        store::v1::KeyRecord r;
        r.set_format_version(Store::kFormatVersion);
        r.set_tenant(info->tenant);
        r.set_id(info->id);
        r.set_display_name(info->display_name);
        r.set_role(static_cast<int32_t>(info->role));
        r.set_create_ns(info->create_unix_ns);
        r.set_hash(hash);
        w->Put(WriteSet::kCatalog, Catalog::KeyKey(hash), r.SerializeAsString());
      });
    });
  }
  return Status::Ok();
}

int LocdServer::http_port() const { return http_ ? http_->port() : 0; }

int LocdServer::http_open_streams() const { return http_ ? http_->open_streams() : 0; }

std::string LocdServer::loopback_address() const { return "127.0.0.1:" + std::to_string(port_); }

Status LocdServer::Start() {
  if (started_) return Status::FailedPrecondition("already started");
  if (!options_.insecure_dev && options_.admin_key.empty())
    return Status::FailedPrecondition(
        "no admin key: pass --admin-key KEY (or LOCD_ADMIN_KEY), or --insecure-dev to run without keys");
  if (!options_.admin_key.empty()) LOCD_RETURN_IF_ERROR(keys_->SetBootstrapKey(options_.admin_key));
  {
    WebhookDispatcher::Options wo;
    LOCD_ASSIGN_OR_RETURN(wo.allow, WebhookAllowList::Parse(options_.webhook_allow));
    wo.queue_capacity = std::max<size_t>(1, options_.webhook_queue);
    wo.connect_timeout = options_.webhook_connect_timeout;
    wo.response_timeout = options_.webhook_timeout;
    wo.retry_min = options_.webhook_retry_min;
    wo.retry_max = options_.webhook_retry_max;
    wo.ca_file = options_.webhook_ca_file;
    wo.shutdown_drain = std::min(options_.shutdown_grace, std::chrono::milliseconds(2000));
    webhooks_ = std::make_unique<WebhookDispatcher>(std::move(wo));
    hub_->set_zone_listener(webhooks_.get());
  }
  LOCD_RETURN_IF_ERROR(OpenState());

  ServiceEnv env;
  env.catalog = catalog_.get();
  env.engine = engine_.get();
  env.keys = keys_.get();
  env.hub = hub_.get();
  env.streams = streams_.get();
  env.admin_executor = admin_executor_.get();
  env.query_executor = query_executor_.get();
  env.metrics = metrics_.get();
  env.insecure_dev = options_.insecure_dev;
  env.max_batch_events = options_.max_batch_events;
  env.max_clock_skew_ns = static_cast<int64_t>(options_.max_clock_skew.count()) * 1'000'000;
  env.max_seq_gap = options_.max_seq_gap;
  env.max_inflight_batches = std::max(1, options_.max_inflight_batches);
  env.shutting_down = &shutting_down_;
  env.ready = &ready_;
  env.backup = [this](const std::string& dir) -> StatusOr<std::pair<uint64_t, uint64_t>> {
    LOCD_ASSIGN_OR_RETURN(BackupInfo b, Backup(dir));
    return std::make_pair(b.last_lsn, b.bytes);
  };
  services_.push_back(MakeAdminService(env));
  services_.push_back(MakeIngestService(env));
  services_.push_back(MakeQueryService(env));
  services_.push_back(MakeWatchService(env));

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  std::shared_ptr<grpc::ServerCredentials> creds;
  if (!options_.tls_cert_pem.empty() || !options_.tls_key_pem.empty()) {
    if (options_.tls_cert_pem.empty() || options_.tls_key_pem.empty())
      return Status::InvalidArgument("tls: both a certificate and a key are needed");
    grpc::SslServerCredentialsOptions ssl(options_.tls_client_ca_pem.empty()
                                              ? GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE
                                              : GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
    ssl.pem_key_cert_pairs.push_back({options_.tls_key_pem, options_.tls_cert_pem});
    ssl.pem_root_certs = options_.tls_client_ca_pem;
    creds = grpc::SslServerCredentials(ssl);
  } else {
    creds = grpc::InsecureServerCredentials();
  }
  builder.AddListeningPort(options_.listen, creds, &port_);
  builder.SetMaxReceiveMessageSize(options_.max_message_bytes);
  builder.SetMaxSendMessageSize(options_.max_message_bytes);
  for (auto& s : services_) builder.RegisterService(s.get());
  if (metrics_) {
    std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> interceptors;
    interceptors.push_back(std::make_unique<RpcMetricsFactory>(metrics_.get(), catalog_.get()));
    builder.experimental().SetInterceptorCreators(std::move(interceptors));
  }
  server_ = builder.BuildAndStart();
  if (!server_ || port_ == 0) {
    server_.reset();
    if (!options_.tls_cert_pem.empty())  // most likely the certificate or key (a configuration error)
      return Status::FailedPrecondition("cannot start the TLS listener on '" + options_.listen +
                                        "': check --tls-cert / --tls-key (a PEM certificate chain and its private "
                                        "key) and that the address is free");
    return Status::Unavailable("cannot listen on '" + options_.listen + "'");
  }
  server_->GetHealthCheckService()->SetServingStatus(false);
  if (metrics_) {
    // /metrics answers during recovery too (locd_ready 0).
    HttpServer::Options ho;
    ho.listen = options_.http_listen;
    ho.threads = options_.http_threads;
    ho.max_streams = options_.http_max_streams;
    ho.stream_write_timeout = options_.http_stream_write_timeout;
    ho.refuse_stream = [](const std::string& message) { return JsonError(Status::ResourceExhausted(message)); };
    http_ = std::make_unique<HttpServer>(ho);
    // The read-side JSON API and its SSE stream (server/http_api.h), same keys as gRPC.
    HttpApiOptions ao;
    ao.keepalive = options_.http_keepalive;
    ao.tenant_requests = options_.http_tenant_requests > 0 ? options_.http_tenant_requests
                                                           : std::max(1, options_.http_threads / 2);
    ao.tenant_streams = options_.http_tenant_streams > 0 ? options_.http_tenant_streams
                                                         : std::max(1, options_.http_max_streams / 4);
    RegisterHttpApi(http_.get(), env, ao);
    http_->Handle("/metrics", [this](const HttpRequest&) {
      Metrics::ServingState state;
      state.ready = ready_.load(std::memory_order_acquire);
      if (engine_) {
        state.workers_stalled = engine_->stalled_shards();
        state.worker_stalls = engine_->stalls_total();
      }
      return HttpResponse{200, "text/plain; version=0.0.4; charset=utf-8",
                          metrics_->RenderText(*catalog_, store_.get(), state)};
    });
    // The web map: its embedded static files ("/", "/app.js", "/app.css"; server/web/). They
    // hold no secret; the page asks for the API key and sends it as a bearer header.
    // The policy keeps the page to its own origin: its own scripts and styles, API calls to
    // this server only, not framed by another site (the key is in its memory).
    for (const web::WebAsset& a : web::WebAssets())
      http_->Handle(std::string(a.path), [&a](const HttpRequest&) {
        HttpResponse r{200, std::string(a.content_type), std::string(a.body)};
        r.headers = {{"Content-Security-Policy",
                      "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
                      "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"},
                     {"X-Content-Type-Options", "nosniff"},
                     {"Referrer-Policy", "no-referrer"}};
        return r;
      });
    Status hs = http_->Start();
    if (!hs.ok()) {
      http_.reset();
      server_->Shutdown(std::chrono::system_clock::now());
      server_->Wait();
      server_.reset();
      return hs;
    }
  }
  started_ = true;
  if (store_) {
    Status st = Recover(*store_, *catalog_, *keys_, *engine_, options_.engine.pipeline.history_capacity, &recovery_);
    if (!st.ok()) {
      server_->Shutdown(std::chrono::system_clock::now());
      server_->Wait();
      server_.reset();
      return st;
    }
    spdlog::info(
        "recovered from '{}' in {:.3f} s: {} tenants, {} sites, {} devices ({} from snapshots), {} keys, {} webhooks; "
        "{} log records ({} events) replayed; last LSN {}{}",
        options_.data_dir, recovery_.seconds, recovery_.tenants, recovery_.sites, recovery_.devices,
        recovery_.snapshots, recovery_.keys, recovery_.webhooks, recovery_.records_replayed, recovery_.events_replayed,
        recovery_.last_lsn,
        recovery_.store_warnings > 0
            ? fmt::format("; WARNING: the write-ahead log had a torn or corrupt tail ({} reports): recovered up "
                          "to its last valid record",
                          recovery_.store_warnings)
            : "");
    if (!recovery_.history.empty()) {
      history_loader_ = std::thread([this] {
        const auto t0 = std::chrono::steady_clock::now();
        Status st = LoadHistory(*store_, recovery_);
        if (!st.ok()) spdlog::error("history load after restart: {}", st.ToString());
        spdlog::info("history of {} devices loaded in {:.3f} s", recovery_.history.size(),
                     std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      });
    }
    engine_->StartSnapshots();
  }
  ready_.store(true, std::memory_order_release);
  server_->GetHealthCheckService()->SetServingStatus(true);
  // A stalled worker (watchdog): the ingest service reports NOT_SERVING until it runs again;
  // the server as a whole ("") keeps serving the devices of the other workers.
  engine_->set_on_stall([this](bool stalled) {
    if (!shutting_down_.load()) server_->GetHealthCheckService()->SetServingStatus("locd.v1.Ingest", !stalled);
  });
  server_->GetHealthCheckService()->SetServingStatus("locd.v1.Ingest", true);
  return Status::Ok();
}

StatusOr<LocdServer::BackupInfo> LocdServer::Backup(const std::string& dir) {
  if (!store_) return Status::FailedPrecondition("backup: this locd is ephemeral (no --data-dir)");
  if (dir.empty()) return Status::InvalidArgument("directory: required");
  std::error_code ec;
  if (std::filesystem::exists(dir, ec)) return Status::FailedPrecondition("directory: '" + dir + "' already exists");
  // Everything acknowledged so far is in the log; wait for the commit thread to pass it.
  LOCD_RETURN_IF_ERROR(engine_->WriteCatalog([](uint64_t, WriteSet*) {}));
  BackupInfo info;
  info.last_lsn = log_->last_lsn();
  LOCD_RETURN_IF_ERROR(store_->Checkpoint(dir));
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir, ec))
    if (e.is_regular_file(ec)) info.bytes += e.file_size(ec);
  spdlog::info("backup: wrote '{}' ({} bytes, up to LSN {})", dir, info.bytes, info.last_lsn);
  return info;
}

void LocdServer::Shutdown() {
  if (shut_down_) return;
  shut_down_ = true;
  if (server_) {
    server_->GetHealthCheckService()->SetServingStatus(false);
    shutting_down_.store(true);
    const auto t0 = std::chrono::steady_clock::now();
    spdlog::info("shutdown: ending {} watch and {} ingest streams", hub_->subscriber_count(), streams_->size());
    const Status bye = Status::Unavailable("server shutting down");
    hub_->CloseAll(bye);
    streams_->CloseAll();
    server_->Shutdown(std::chrono::system_clock::now() + options_.shutdown_grace);
    server_->Wait();
    admin_executor_->Stop();
    query_executor_->Stop();
    spdlog::info("shutdown: gRPC server stopped after {} ms",
                 std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0).count());
  }
  if (http_) http_->Stop();  // its handlers read the catalog and the store
  if (history_loader_.joinable()) history_loader_.join();
  if (engine_) engine_->Stop();
  // After the engine's last zone events: deliver what is queued for a bounded time.
  if (webhooks_) webhooks_->Stop();
  if (engine_ && engine_->abandoned_shards() > 0) {
    // A stuck worker still runs inside the engine: nothing it can touch may be destroyed.
    // The caller ends the process (main: std::_Exit); everything acknowledged is in the log.
    abandoned_shards_ = engine_->abandoned_shards();
    spdlog::error("shutdown: {} stuck worker(s) abandoned; the process must exit without cleanup", abandoned_shards_);
    if (log_) log_->Stop();
    return;
  }
  if (log_) log_->Stop();
  server_.reset();
  engine_.reset();  // before the store it writes snapshots to
  log_.reset();
  store_.reset();
}

}  // namespace locd::server
