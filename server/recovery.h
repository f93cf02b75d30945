// Recovery: rebuilds the daemon's state from the store at start (docs/architecture.md
// "Recovery"): the catalog (tenants, keys, sites with their current map, webhooks, devices), then every
// device's snapshot, then the log tail after each device's snapshot, replayed through the
// Engine's own dispatch — the same code the commit thread runs — so the result equals an
// uninterrupted run. History older than the snapshots is loaded afterwards (LoadHistory),
// while the daemon serves; until a device's history is in, its history queries answer
// UNAVAILABLE.
//
// Any record that cannot be read (corrupt catalog, snapshot or log record, another format
// version) fails recovery with INTERNAL naming the key and the problem: locd then refuses to
// start rather than serve partial state.
//
// Thread safety: run once, before serving, from the controlling thread.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/common/status.h"

namespace locd::server {

class Catalog;
class Engine;
class KeyStore;
class Store;
class Device;

struct RecoveryReport {
  uint64_t tenants = 0, sites = 0, devices = 0, keys = 0, webhooks = 0;
  uint64_t snapshots = 0;         // devices restored from a snapshot
  uint64_t records_replayed = 0;  // log records after the oldest snapshot
  uint64_t events_replayed = 0;
  uint64_t stuck_skipped = 0;  // a device's part of a record skipped: it had stalled a worker (watchdog mark)
  uint64_t last_lsn = 0;
  double seconds = 0;
  int store_warnings = 0;  // torn WAL tail cut off by RocksDB
  // Devices whose older history is to be loaded by LoadHistory.
  struct Pending {
    std::shared_ptr<Device> device;
    uint64_t begin = 0, end = 0;
  };
  std::vector<Pending> history;
  size_t history_capacity = 0;
};

Status Recover(Store& store, Catalog& catalog, KeyStore& keys, Engine& engine, size_t history_capacity,
               RecoveryReport* report);

// Loads the retained history of report.history from the store (run after serving started).
Status LoadHistory(const Store& store, const RecoveryReport& report);

}  // namespace locd::server
