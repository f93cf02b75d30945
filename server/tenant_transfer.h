// Tenant transfer: moves one tenant's durable state from one data dir to another, for growing
// (or shrinking) a tenant-sharded deployment (docs/operations.md "Moving tenants between
// replicas"). Both sides work on a store no daemon holds: the export reads a stopped data dir
// or a Backup copy of a running one, the import writes into a stopped (or new) data dir; the
// next start recovers the tenant exactly as its source would have (the same records, the same
// replay), so its devices continue bit for bit.
//
// What moves: the tenant's catalog records (tenant with its quota, API keys, sites, every map
// revision, devices, webhooks), each device's current snapshot and retained history, and the
// log records after each device's snapshot that concern the tenant (its ingest batches, its
// devices' commands, a shutdown's flush limited to its devices). Log records are renumbered after
// the target's last LSN in their order; the device and snapshot records' LSNs are mapped the same
// way, so "every record <= lsn is in the snapshot" holds in the target.
//
// The import is one atomic store write (all or nothing), refused — with the target unchanged —
// if the tenant or one of its key hashes exists there, if the file is damaged (length, parse,
// entry count or SHA-256 mismatch), or if its records are of another format version.
// It does not remove the tenant from the source: delete it there once the target serves it.
//
// Thread safety: none needed; run from a tool (locd-tenant), not inside a running daemon.
#pragma once

#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include "core/common/status.h"

namespace locd::server {

class Store;

struct TransferCounts {
  uint64_t catalog = 0, log = 0, snapshots = 0, history = 0;
  uint64_t sites = 0, devices = 0, keys = 0, webhooks = 0;
  uint64_t bytes = 0;  // of the transfer file
};

struct TenantExportReport {
  std::string tenant;
  uint64_t source_last_lsn = 0;
  TransferCounts counts;
};

struct TenantImportReport {
  std::string tenant;
  uint64_t target_last_lsn_before = 0;  // imported log records get LSNs after this
  uint64_t target_last_lsn_after = 0;
  TransferCounts counts;
};

// Writes the tenant's records to `out`. NOT_FOUND if the store has no such tenant; INTERNAL
// if one of its records cannot be read.
Status ExportTenant(const Store& store, const std::string& tenant, std::ostream& out, TenantExportReport* report);

// Reads a transfer file from `in` and writes its tenant into `store` atomically.
// ALREADY_EXISTS (tenant or key hash taken), DATA_LOSS (damaged or truncated file),
// FAILED_PRECONDITION (another format version), INVALID_ARGUMENT (not a transfer file).
Status ImportTenant(Store& store, std::istream& in, TenantImportReport* report);

// The tenants of a store with their site and device counts (locd-tenant list).
struct StoredTenant {
  std::string id;
  uint64_t sites = 0, devices = 0;
};
StatusOr<std::vector<StoredTenant>> ListStoredTenants(const Store& store);

}  // namespace locd::server
