// API keys and access control.
//
// A key belongs to one tenant and has one role; the bootstrap admin key (--admin-key or
// LOCD_ADMIN_KEY) is global: it may create and delete tenants and act on every tenant. Clients
// present a key as the gRPC metadata "authorization: Bearer <secret>". The store keeps only the
// SHA-256 of each secret.
//
// Rights (docs/operations.md has the table):
//   admin  — everything inside its tenant (sites, maps, devices, poses, keys, ingest, read);
//   ingest — the Ingest service only;
//   read   — Query, Watch and the Get/List calls of Admin (not API keys).
//
// Thread safety: KeyStore is thread-safe (internal mutex). Principal is a value.
#pragma once

#include <cstdint>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "core/common/status.h"

namespace locd::server {

// Lower-case hex digits of n bytes (key hashes, webhook signatures).
std::string Hex(const unsigned char* p, size_t n);

enum class Role { kAdmin, kIngest, kRead };
const char* RoleName(Role r);  // "admin", "ingest", "read"

// What a call needs.
enum class Access {
  kRead,         // Query, Watch, Admin Get/List
  kIngest,       // Ingest
  kAdmin,        // Admin mutations within a tenant, API keys
  kGlobalAdmin,  // CreateTenant, DeleteTenant
};

// Who is calling.
struct Principal {
  bool global = false;  // the bootstrap admin key, or --insecure-dev without a key
  std::string tenant;   // set iff !global
  Role role = Role::kRead;
  std::string key_name;  // "tenants/t/apiKeys/k", "bootstrap" or "insecure-dev"
};

// Returns OK iff `p` may perform `access` on a resource of `tenant`; otherwise
// PERMISSION_DENIED saying why (another tenant's resource, or the role lacks the right).
Status CheckAccess(const Principal& p, std::string_view tenant, Access access);

struct ApiKeyInfo {
  std::string tenant;
  std::string id;  // {key} of tenants/{tenant}/apiKeys/{key}
  std::string display_name;
  Role role = Role::kRead;
  int64_t create_unix_ns = 0;
};

class KeyStore {
 public:
  KeyStore() = default;
  KeyStore(const KeyStore&) = delete;
  KeyStore& operator=(const KeyStore&) = delete;

  // Installs the global admin key (replacing a previous one). INVALID_ARGUMENT if shorter than
  // 16 characters.
  Status SetBootstrapKey(std::string_view secret);

  // Creates a key for `tenant` with a fresh random secret ("locd_" + 40 hex digits).
  // Returns the key and, in *secret, the secret (never stored).
  StatusOr<ApiKeyInfo> Create(std::string_view tenant, Role role, std::string_view display_name,
                              std::string* secret);

  // As Create, but with a caller-chosen secret (>= 16 characters; used by --demo and tests).
  // ALREADY_EXISTS if the secret is in use.
  StatusOr<ApiKeyInfo> CreateWithSecret(std::string_view tenant, Role role,
                                        std::string_view display_name, std::string_view secret);

  // Resolves a presented secret. UNAUTHENTICATED if unknown.
  StatusOr<Principal> Authenticate(std::string_view secret) const;

  // Keys of `tenant` sorted by id.
  std::vector<ApiKeyInfo> List(std::string_view tenant) const;
  // NOT_FOUND if there is no such key.
  Status Delete(std::string_view tenant, std::string_view id);
  // Removes every key of `tenant`.
  void DeleteTenant(std::string_view tenant);

  // Durability: `persist` is called (without the store's lock) before a key is created
  // (info set) or deleted (info null), with the SHA-256 of its secret; an error aborts the
  // change. Restore() puts back a key read from the store.
  using Persist = std::function<Status(const std::string& hash, const ApiKeyInfo* info)>;
  void SetPersist(Persist persist);
  void Restore(const ApiKeyInfo& info, const std::string& hash);
  // The SHA-256 of the secret of tenants/t/apiKeys/id (empty if unknown).
  std::string HashOf(std::string_view tenant, std::string_view id) const;

 private:
  struct Entry {
    ApiKeyInfo info;
    bool global = false;
  };
  static std::string Hash(std::string_view secret);
  StatusOr<ApiKeyInfo> Insert(std::string_view tenant, Role role, std::string_view display_name,
                              std::string_view secret);

  mutable std::mutex mu_;
  // Protected by mu_: SHA-256 (hex) of the secret -> entry.
  std::unordered_map<std::string, Entry> by_hash_;
  std::string bootstrap_hash_;  // Protected by mu_
  Persist persist_;             // set before serving
};

// Extracts the secret from an "authorization" header value "Bearer <secret>" (scheme
// case-insensitive). UNAUTHENTICATED if malformed.
StatusOr<std::string> ParseBearer(std::string_view header);

}  // namespace locd::server
