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

Caller CallerFromHeaders(const std::string* authorization, std::string x_tenant, const ServiceEnv& env) {
  Caller c;
  c.x_tenant = std::move(x_tenant);
  if (env.ready != nullptr && !env.ready->load(std::memory_order_acquire)) {
    c.principal = Status::Unavailable("locd is recovering its state from the data dir; retry shortly");
    return c;
  }
  if (authorization != nullptr && authorization->empty()) {
    c.principal = Status::Unauthenticated("authorization: empty value (expected 'Bearer <key>')");
    return c;
  }
  if (authorization == nullptr) {
    if (env.insecure_dev) {
      Principal p;
      p.global = true;
      p.role = Role::kAdmin;
      p.key_name = "insecure-dev";
      c.principal = p;
    } else {
      c.principal = Status::Unauthenticated("missing 'authorization: Bearer <key>' (gRPC metadata or HTTP header)");
    }
    return c;
  }
  auto secret = ParseBearer(*authorization);
  if (!secret.ok()) {
    c.principal = secret.status();
    return c;
  }
  c.principal = env.keys->Authenticate(*secret);
  return c;
}

Caller CallerOf(const grpc::CallbackServerContext* ctx, const ServiceEnv& env) {
  const bool present = ctx->client_metadata().count("authorization") > 0;
  const std::string auth = Header(ctx, "authorization");
  return CallerFromHeaders(present ? &auth : nullptr, Header(ctx, "x-tenant"), env);
}

StatusOr<Principal> Authenticate(const grpc::CallbackServerContext* ctx, const ServiceEnv& env) {
  return CallerOf(ctx, env).principal;
}

Status Authorize(const Caller& caller, const std::string& tenant, Access access, Principal* principal) {
  if (!caller.principal.ok()) return caller.principal.status();
  if (!caller.x_tenant.empty() && caller.x_tenant != tenant)
    return Status::InvalidArgument("x-tenant: header '" + EscapeForMessage(caller.x_tenant) +
                                   "' does not match the tenant '" + tenant + "' of the resource");
  LOCD_RETURN_IF_ERROR(CheckAccess(*caller.principal, tenant, access));
  if (principal != nullptr) *principal = *caller.principal;
  return Status::Ok();
}

Status Authorize(const grpc::CallbackServerContext* ctx, const ServiceEnv& env, const std::string& tenant,
                 Access access, Principal* principal) {
  return Authorize(CallerOf(ctx, env), tenant, access, principal);
}

}  // namespace locd::server
