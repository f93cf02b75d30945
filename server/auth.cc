#include "server/auth.h"

#include <openssl/evp.h>

#include <algorithm>
#include <chrono>
#include <random>

#include "server/names.h"
#include "server/ordering.h"

namespace locd::server {

std::string Hex(const unsigned char* p, size_t n) {
  static const char* kDigits = "0123456789abcdef";
  std::string out;
  out.reserve(2 * n);
  for (size_t i = 0; i < n; ++i) {
    out.push_back(kDigits[p[i] >> 4]);
    out.push_back(kDigits[p[i] & 15]);
  }
  return out;
}

namespace {

std::string RandomHex(size_t bytes) {
  std::random_device rd;  // /dev/urandom on Linux
  std::string raw(bytes, '\0');
  for (auto& c : raw) c = static_cast<char>(rd() & 0xff);
  return Hex(reinterpret_cast<const unsigned char*>(raw.data()), raw.size());
}

bool Implies(Role role, Access access) {
  switch (access) {
    case Access::kRead: return role == Role::kAdmin || role == Role::kRead;
    case Access::kIngest: return role == Role::kAdmin || role == Role::kIngest;
    case Access::kAdmin: return role == Role::kAdmin;
    case Access::kGlobalAdmin: return false;
  }
  return false;
}

const char* AccessName(Access a) {
  switch (a) {
    case Access::kRead: return "read";
    case Access::kIngest: return "ingest";
    case Access::kAdmin: return "admin";
    case Access::kGlobalAdmin: return "global admin";
  }
  return "?";
}

}  // namespace

const char* RoleName(Role r) {
  switch (r) {
    case Role::kAdmin: return "admin";
    case Role::kIngest: return "ingest";
    case Role::kRead: return "read";
  }
  return "?";
}

Status CheckAccess(const Principal& p, std::string_view tenant, Access access) {
  if (p.global) return Status::Ok();
  if (access == Access::kGlobalAdmin)
    return Status::PermissionDenied("this call needs the global admin key; key " + p.key_name +
                                    " is a tenant key");
  if (p.tenant != tenant)
    return Status::PermissionDenied("key " + p.key_name + " of tenant '" + p.tenant +
                                    "' may not access resources of tenant '" + std::string(tenant) + "'");
  if (!Implies(p.role, access))
    return Status::PermissionDenied("key " + p.key_name + " has role " + RoleName(p.role) +
                                    "; this call needs " + AccessName(access));
  return Status::Ok();
}

std::string KeyStore::Hash(std::string_view secret) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_Digest(secret.data(), secret.size(), md, &len, EVP_sha256(), nullptr);
  return Hex(md, len);
}

Status KeyStore::SetBootstrapKey(std::string_view secret) {
  if (secret.size() < 16)
    return Status::InvalidArgument("admin key: must be at least 16 characters");
  const std::string h = Hash(secret);
  std::lock_guard<std::mutex> l(mu_);
  if (!bootstrap_hash_.empty()) by_hash_.erase(bootstrap_hash_);
  Entry e;
  e.global = true;
  e.info.id = "bootstrap";
  e.info.role = Role::kAdmin;
  e.info.display_name = "bootstrap admin key";
  e.info.create_unix_ns = WallNowNs();
  by_hash_[h] = e;
  bootstrap_hash_ = h;
  return Status::Ok();
}

StatusOr<ApiKeyInfo> KeyStore::Insert(std::string_view tenant, Role role,
                                      std::string_view display_name, std::string_view secret) {
  const std::string h = Hash(secret);
  Entry e;
  e.info.tenant = std::string(tenant);
  e.info.id = RandomHex(6);
  e.info.display_name = std::string(display_name);
  e.info.role = role;
  e.info.create_unix_ns = WallNowNs();
  {
    std::lock_guard<std::mutex> l(mu_);
    if (by_hash_.count(h)) return Status::AlreadyExists("api key: secret already in use");
  }
  if (persist_) LOCD_RETURN_IF_ERROR(persist_(h, &e.info));
  std::lock_guard<std::mutex> l(mu_);
  by_hash_[h] = e;
  return e.info;
}

void KeyStore::SetPersist(Persist persist) { persist_ = std::move(persist); }

void KeyStore::Restore(const ApiKeyInfo& info, const std::string& hash) {
  std::lock_guard<std::mutex> l(mu_);
  Entry e;
  e.info = info;
  by_hash_[hash] = e;
}

std::string KeyStore::HashOf(std::string_view tenant, std::string_view id) const {
  std::lock_guard<std::mutex> l(mu_);
  for (const auto& [h, e] : by_hash_)
    if (!e.global && e.info.tenant == tenant && e.info.id == id) return h;
  return {};
}

StatusOr<ApiKeyInfo> KeyStore::Create(std::string_view tenant, Role role,
                                      std::string_view display_name, std::string* secret) {
  *secret = "locd_" + RandomHex(20);
  return Insert(tenant, role, display_name, *secret);
}

StatusOr<ApiKeyInfo> KeyStore::CreateWithSecret(std::string_view tenant, Role role,
                                                std::string_view display_name,
                                                std::string_view secret) {
  if (secret.size() < 16) return Status::InvalidArgument("api key: secret shorter than 16 characters");
  return Insert(tenant, role, display_name, secret);
}

StatusOr<Principal> KeyStore::Authenticate(std::string_view secret) const {
  const std::string h = Hash(secret);
  std::lock_guard<std::mutex> l(mu_);
  auto it = by_hash_.find(h);
  if (it == by_hash_.end()) return Status::Unauthenticated("unknown API key");
  Principal p;
  p.global = it->second.global;
  p.tenant = it->second.info.tenant;
  p.role = it->second.info.role;
  p.key_name = p.global ? "bootstrap" : ApiKeyResource(p.tenant, it->second.info.id);
  return p;
}

std::vector<ApiKeyInfo> KeyStore::List(std::string_view tenant) const {
  std::vector<ApiKeyInfo> out;
  {
    std::lock_guard<std::mutex> l(mu_);
    for (const auto& [h, e] : by_hash_)
      if (!e.global && e.info.tenant == tenant) out.push_back(e.info);
  }
  std::sort(out.begin(), out.end(), [](const ApiKeyInfo& a, const ApiKeyInfo& b) { return a.id < b.id; });
  return out;
}

Status KeyStore::Delete(std::string_view tenant, std::string_view id) {
  const std::string h = HashOf(tenant, id);
  if (h.empty()) return Status::NotFound("api key '" + ApiKeyResource(tenant, id) + "' not found");
  if (persist_) LOCD_RETURN_IF_ERROR(persist_(h, nullptr));
  std::lock_guard<std::mutex> l(mu_);
  for (auto it = by_hash_.begin(); it != by_hash_.end(); ++it) {
    if (!it->second.global && it->second.info.tenant == tenant && it->second.info.id == id) {
      by_hash_.erase(it);
      return Status::Ok();
    }
  }
  return Status::NotFound("api key '" + ApiKeyResource(tenant, id) + "' not found");
}

void KeyStore::DeleteTenant(std::string_view tenant) {
  std::lock_guard<std::mutex> l(mu_);
  for (auto it = by_hash_.begin(); it != by_hash_.end();) {
    if (!it->second.global && it->second.info.tenant == tenant)
      it = by_hash_.erase(it);
    else
      ++it;
  }
}

StatusOr<std::string> ParseBearer(std::string_view header) {
  constexpr std::string_view kScheme = "bearer ";
  if (header.size() <= kScheme.size())
    return Status::Unauthenticated("authorization: expected 'Bearer <key>'");
  for (size_t i = 0; i < kScheme.size(); ++i) {
    const char c = header[i];
    const char lc = (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c;
    if (lc != kScheme[i]) return Status::Unauthenticated("authorization: expected 'Bearer <key>'");
  }
  std::string_view key = header.substr(kScheme.size());
  while (!key.empty() && key.front() == ' ') key.remove_prefix(1);
  while (!key.empty() && (key.back() == ' ' || key.back() == '\r')) key.remove_suffix(1);
  if (key.empty()) return Status::Unauthenticated("authorization: empty key");
  return std::string(key);
}

}  // namespace locd::server
