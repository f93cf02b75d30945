#include "server/edge.h"

#include "core/common/text.h"

namespace locd::server {
namespace {

std::string Header(const grpc::CallbackServerContext* ctx, const char* key) {
  const auto& md = ctx->client_metadata();
  auto it = md.find(key);
  if (it == md.end()) return "";
  return std::string(it->second.data(), it->second.size());
}

}  // namespace

StatusOr<Principal> Authenticate(const grpc::CallbackServerContext* ctx, const ServiceEnv& env) {
  if (env.ready != nullptr && !env.ready->load(std::memory_order_acquire))
    return Status::Unavailable("locd is recovering its state from the data dir; retry shortly");
  const bool present = ctx->client_metadata().count("authorization") > 0;
  const std::string auth = Header(ctx, "authorization");
  if (present && auth.empty()) return Status::Unauthenticated("authorization: empty value (expected 'Bearer <key>')");
  if (auth.empty()) {
    if (env.insecure_dev) {
      Principal p;
      p.global = true;
      p.role = Role::kAdmin;
      p.key_name = "insecure-dev";
      return p;
    }
    return Status::Unauthenticated("missing 'authorization: Bearer <key>' metadata");
  }
  auto secret = ParseBearer(auth);
  if (!secret.ok()) return secret.status();
  return env.keys->Authenticate(*secret);
}

Status Authorize(const grpc::CallbackServerContext* ctx, const ServiceEnv& env, const std::string& tenant,
                 Access access, Principal* principal) {
  auto p = Authenticate(ctx, env);
  if (!p.ok()) return p.status();
  const std::string hdr = Header(ctx, "x-tenant");
  if (!hdr.empty() && hdr != tenant)
    return Status::InvalidArgument("x-tenant: header '" + EscapeForMessage(hdr) + "' does not match the tenant '" + tenant +
                                   "' of the resource");
  LOCD_RETURN_IF_ERROR(CheckAccess(*p, tenant, access));
  if (principal != nullptr) *principal = *p;
  return Status::Ok();
}

}  // namespace locd::server
