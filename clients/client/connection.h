// Connection: one gRPC channel to a locd server plus the stubs of its services, and the
// per-call metadata every locd RPC carries:
//   authorization: Bearer <key>   (omitted when no key is set, e.g. against --insecure-dev)
//   x-tenant: <tenant>            (from the call's resource name, so a tenant-hashing proxy
//                                  can route it; see docs/clients.md)
//
// Thread safety: a Connection is thread-safe after Create(); share it between threads. The
// returned ClientContexts are not (one per call, as gRPC requires).
#pragma once

#include <grpcpp/grpcpp.h>

#include <memory>
#include <string>
#include <string_view>

#include "core/common/status.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "locd/v1/admin.grpc.pb.h"
#include "locd/v1/ingest.grpc.pb.h"
#include "locd/v1/query.grpc.pb.h"
#include "locd/v1/watch.grpc.pb.h"

namespace locd::client {

struct ConnectionOptions {
  // "HOST:PORT" of the server.
  std::string server = "127.0.0.1:50051";
  // API key sent as "authorization: Bearer <key>"; empty = no authorization header.
  std::string key;
  // x-tenant for calls whose resource name carries no tenant (e.g. ListTenants); may be empty.
  std::string tenant;
  // TLS: off by default (plaintext). With tls, ca_file verifies the server (empty = system
  // roots); cert_file + key_file present a client certificate (mutual TLS).
  bool tls = false;
  std::string ca_file;
  std::string cert_file;
  std::string key_file;
  // TLS server name to verify instead of HOST (e.g. "locd.example" when dialing an IP).
  std::string server_name_override;
  // Distinct values give distinct TCP connections to the same server (load generators).
  int connection_id = 0;
  // > 0: HTTP/2 BDP probing off and this stream lookahead, so a stream the application does
  // not read stops the server's writes after a few KiB (load tests of stalled watchers).
  int receive_lookahead_bytes = 0;
};

class Connection {
 public:
  // Builds the channel (does not connect yet). INVALID_ARGUMENT for an empty server address
  // or unreadable TLS files.
  static StatusOr<std::unique_ptr<Connection>> Create(const ConnectionOptions& options);

  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  // Adds the authorization and x-tenant metadata to `ctx` and, if timeout_s > 0, a deadline.
  // The tenant is taken from `resource` ("tenants/{t}/..."), else options.tenant.
  void Prepare(grpc::ClientContext* ctx, std::string_view resource, double timeout_s = 0) const;
  // A new prepared context.
  std::unique_ptr<grpc::ClientContext> NewContext(std::string_view resource,
                                                  double timeout_s = 0) const;

  // Waits until the channel is connected; returns true iff it is within timeout_s.
  bool WaitForConnected(double timeout_s) const;

  const ConnectionOptions& options() const { return options_; }
  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }
  locd::v1::Admin::Stub& admin() const { return *admin_; }
  locd::v1::Query::Stub& query() const { return *query_; }
  locd::v1::Ingest::Stub& ingest() const { return *ingest_; }
  locd::v1::Watch::Stub& watch() const { return *watch_; }
  grpc::health::v1::Health::Stub& health() const { return *health_; }

 private:
  Connection() = default;

  // Constant after construction.
  ConnectionOptions options_;
  std::string bearer_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<locd::v1::Admin::Stub> admin_;
  std::unique_ptr<locd::v1::Query::Stub> query_;
  std::unique_ptr<locd::v1::Ingest::Stub> ingest_;
  std::unique_ptr<locd::v1::Watch::Stub> watch_;
  std::unique_ptr<grpc::health::v1::Health::Stub> health_;
};

// The tenant id of a resource name ("tenants/acme/sites/x" -> "acme"), or "" if none.
std::string TenantOf(std::string_view resource);

// grpc::Status -> locd::Status with the same code and message.
Status FromGrpc(const grpc::Status& s);
// "CODE: message" of a grpc::Status.
std::string GrpcStatusString(const grpc::Status& s);

// Every page of a List call (AIP-158 tokens): `call(req, &resp)` for one page, `each(resp)` for
// every page, req.page_token advanced from resp.next_page_token until it is empty. Returns the
// status of the first failing call (OK when every page was read).
template <class Resp, class Req, class Call, class Each>
grpc::Status ForEachPage(Req req, Call call, Each each) {
  do {
    Resp resp;
    grpc::Status s = call(req, &resp);
    if (!s.ok()) return s;
    each(resp);
    req.set_page_token(resp.next_page_token());
  } while (!req.page_token().empty());
  return grpc::Status::OK;
}

}  // namespace locd::client
