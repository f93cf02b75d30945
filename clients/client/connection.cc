#include "clients/client/connection.h"

#include <chrono>
#include <fstream>
#include <sstream>

namespace locd::client {
namespace {

StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::InvalidArgument("cannot read '" + path + "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

const char* GrpcCodeName(grpc::StatusCode c) {
  switch (c) {
    case grpc::OK: return "OK";
    case grpc::CANCELLED: return "CANCELLED";
    case grpc::UNKNOWN: return "UNKNOWN";
    case grpc::INVALID_ARGUMENT: return "INVALID_ARGUMENT";
    case grpc::DEADLINE_EXCEEDED: return "DEADLINE_EXCEEDED";
    case grpc::NOT_FOUND: return "NOT_FOUND";
    case grpc::ALREADY_EXISTS: return "ALREADY_EXISTS";
    case grpc::PERMISSION_DENIED: return "PERMISSION_DENIED";
    case grpc::RESOURCE_EXHAUSTED: return "RESOURCE_EXHAUSTED";
    case grpc::FAILED_PRECONDITION: return "FAILED_PRECONDITION";
    case grpc::ABORTED: return "ABORTED";
    case grpc::OUT_OF_RANGE: return "OUT_OF_RANGE";
    case grpc::UNIMPLEMENTED: return "UNIMPLEMENTED";
    case grpc::INTERNAL: return "INTERNAL";
    case grpc::UNAVAILABLE: return "UNAVAILABLE";
    case grpc::DATA_LOSS: return "DATA_LOSS";
    case grpc::UNAUTHENTICATED: return "UNAUTHENTICATED";
    default: return "UNKNOWN";
  }
}

}  // namespace

StatusOr<std::unique_ptr<Connection>> Connection::Create(const ConnectionOptions& options) {
  if (options.server.empty()) return Status::InvalidArgument("--server: empty address");
  std::unique_ptr<Connection> c(new Connection());
  c->options_ = options;
  if (!options.key.empty()) c->bearer_ = "Bearer " + options.key;

  std::shared_ptr<grpc::ChannelCredentials> creds;
  if (options.tls) {
    grpc::SslCredentialsOptions ssl;
    if (!options.ca_file.empty()) {
      LOCD_ASSIGN_OR_RETURN(ssl.pem_root_certs, ReadFile(options.ca_file));
    }
    if (!options.cert_file.empty() || !options.key_file.empty()) {
      if (options.cert_file.empty() || options.key_file.empty())
        return Status::InvalidArgument("--tls-cert and --tls-key must be given together");
      LOCD_ASSIGN_OR_RETURN(ssl.pem_cert_chain, ReadFile(options.cert_file));
      LOCD_ASSIGN_OR_RETURN(ssl.pem_private_key, ReadFile(options.key_file));
    }
    creds = grpc::SslCredentials(ssl);
  } else {
    creds = grpc::InsecureChannelCredentials();
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  args.SetMaxSendMessageSize(64 << 20);
  if (!options.server_name_override.empty())
    args.SetSslTargetNameOverride(options.server_name_override);
  if (options.connection_id != 0) {
    // A distinct channel argument makes gRPC open a separate subchannel (TCP connection).
    args.SetInt("locd.connection_id", options.connection_id);
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  }
  if (options.receive_lookahead_bytes > 0) {
    args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
    args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, options.receive_lookahead_bytes);
  }
  c->channel_ = grpc::CreateCustomChannel(options.server, creds, args);
  c->admin_ = locd::v1::Admin::NewStub(c->channel_);
  c->query_ = locd::v1::Query::NewStub(c->channel_);
  c->ingest_ = locd::v1::Ingest::NewStub(c->channel_);
  c->watch_ = locd::v1::Watch::NewStub(c->channel_);
  c->health_ = grpc::health::v1::Health::NewStub(c->channel_);
  return c;
}

void Connection::Prepare(grpc::ClientContext* ctx, std::string_view resource,
                         double timeout_s) const {
  if (!bearer_.empty()) ctx->AddMetadata("authorization", bearer_);
  std::string tenant = TenantOf(resource);
  if (tenant.empty()) tenant = options_.tenant;
  if (!tenant.empty()) ctx->AddMetadata("x-tenant", tenant);
  if (timeout_s > 0)
    ctx->set_deadline(std::chrono::system_clock::now() +
                      std::chrono::microseconds(static_cast<int64_t>(timeout_s * 1e6)));
}

std::unique_ptr<grpc::ClientContext> Connection::NewContext(std::string_view resource,
                                                            double timeout_s) const {
  auto ctx = std::make_unique<grpc::ClientContext>();
  Prepare(ctx.get(), resource, timeout_s);
  return ctx;
}

bool Connection::WaitForConnected(double timeout_s) const {
  return channel_->WaitForConnected(std::chrono::system_clock::now() +
                                    std::chrono::microseconds(static_cast<int64_t>(timeout_s * 1e6)));
}

std::string TenantOf(std::string_view resource) {
  constexpr std::string_view kPrefix = "tenants/";
  if (resource.substr(0, kPrefix.size()) != kPrefix) return "";
  resource.remove_prefix(kPrefix.size());
  return std::string(resource.substr(0, resource.find('/')));
}

Status FromGrpc(const grpc::Status& s) {
  StatusCode code;
  switch (s.error_code()) {
    case grpc::OK: return Status::Ok();
    case grpc::INVALID_ARGUMENT: code = StatusCode::kInvalidArgument; break;
    case grpc::NOT_FOUND: code = StatusCode::kNotFound; break;
    case grpc::ALREADY_EXISTS: code = StatusCode::kAlreadyExists; break;
    case grpc::FAILED_PRECONDITION: code = StatusCode::kFailedPrecondition; break;
    case grpc::OUT_OF_RANGE: code = StatusCode::kOutOfRange; break;
    case grpc::PERMISSION_DENIED: code = StatusCode::kPermissionDenied; break;
    case grpc::UNAUTHENTICATED: code = StatusCode::kUnauthenticated; break;
    case grpc::RESOURCE_EXHAUSTED: code = StatusCode::kResourceExhausted; break;
    case grpc::UNAVAILABLE:
    case grpc::DEADLINE_EXCEEDED:
    case grpc::CANCELLED: code = StatusCode::kUnavailable; break;
    case grpc::ABORTED: code = StatusCode::kAborted; break;
    case grpc::UNIMPLEMENTED: code = StatusCode::kUnimplemented; break;
    default: code = StatusCode::kInternal; break;
  }
  return Status(code, s.error_message().empty() ? GrpcCodeName(s.error_code()) : s.error_message());
}

std::string GrpcStatusString(const grpc::Status& s) {
  std::string out = GrpcCodeName(s.error_code());
  if (!s.error_message().empty()) out += ": " + s.error_message();
  return out;
}

}  // namespace locd::client
