#include "server/tenant_transfer.h"

#include <google/protobuf/io/zero_copy_stream_impl.h>
#include <google/protobuf/util/delimited_message_util.h>
#include <openssl/evp.h>

#include <algorithm>
#include <chrono>
#include <istream>
#include <map>
#include <memory>
#include <ostream>
#include <set>

#include "locd/store/v1/store.pb.h"
#include "server/catalog.h"
#include "server/names.h"
#include "server/store.h"

namespace locd::server {
namespace {

constexpr char kMagic[] = "locd-tenant-transfer";
using Record = store::v1::TransferRecord;

// SHA-256 over the entries' serialized bytes, in file order.
class Digest {
 public:
  Digest() : ctx_(EVP_MD_CTX_new(), EVP_MD_CTX_free) { EVP_DigestInit_ex(ctx_.get(), EVP_sha256(), nullptr); }
  void Add(const std::string& bytes) { EVP_DigestUpdate(ctx_.get(), bytes.data(), bytes.size()); }
  std::string Final() {
    unsigned char md[EVP_MAX_MD_SIZE];
    unsigned int len = 0;
    EVP_DigestFinal_ex(ctx_.get(), md, &len);
    return std::string(reinterpret_cast<const char*>(md), len);
  }

 private:
  std::unique_ptr<EVP_MD_CTX, void (*)(EVP_MD_CTX*)> ctx_;
};

WriteSet::Family ToFamily(Record::Family f) {
  switch (f) {
    case Record::FAMILY_CATALOG: return WriteSet::kCatalog;
    case Record::FAMILY_LOG: return WriteSet::kLog;
    case Record::FAMILY_SNAPSHOT: return WriteSet::kSnapshot;
    default: return WriteSet::kHistory;
  }
}

template <typename M>
Status Parse(std::string_view bytes, const std::string& what, M* out) {
  if (!out->ParseFromArray(bytes.data(), static_cast<int>(bytes.size())))
    return Status::Internal(what + " cannot be parsed (corrupt)");
  return Status::Ok();
}

// The tenant's catalog key prefixes (tenant ids contain no '/': names.h ValidateId).
std::vector<std::string> CatalogPrefixes(const std::string& tenant) {
  return {"s/" + tenant + "/", "m/" + tenant + "/", "d/" + tenant + "/", "w/" + tenant + "/"};
}

bool HasPrefix(std::string_view s, std::string_view p) { return s.substr(0, p.size()) == p; }

}  // namespace

Status ExportTenant(const Store& store, const std::string& tenant, std::ostream& out, TenantExportReport* report) {
  *report = TenantExportReport{};
  report->tenant = tenant;
  const std::string tkey = Catalog::TenantKey(tenant);
  auto trec = store.Get(WriteSet::kCatalog, tkey);
  if (!trec.ok()) {
    if (trec.status().code() == StatusCode::kNotFound)
      return Status::NotFound("tenant '" + tenant + "' is not in this store");
    return trec.status();
  }
  LOCD_ASSIGN_OR_RETURN(report->source_last_lsn, store.LastLsn());

  google::protobuf::io::OstreamOutputStream raw(&out);
  auto write = [&](const Record& r) {
    return google::protobuf::util::SerializeDelimitedToZeroCopyStream(r, &raw);
  };
  Digest digest;
  uint64_t entries = 0;
  bool ok = true;
  auto entry = [&](Record::Family f, std::string_view key, std::string_view value) {
    Record r;
    auto* e = r.mutable_entry();
    e->set_family(f);
    e->set_key(std::string(key));
    e->set_value(std::string(value));
    digest.Add(e->SerializeAsString());
    ++entries;
    ok = ok && write(r);
  };

  Record h;
  h.mutable_header()->set_magic(kMagic);
  h.mutable_header()->set_format_version(Store::kFormatVersion);
  h.mutable_header()->set_tenant(tenant);
  h.mutable_header()->set_source_last_lsn(report->source_last_lsn);
  h.mutable_header()->set_export_ns(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
  ok = write(h);

  // 1. Catalog.
  TransferCounts& n = report->counts;
  entry(Record::FAMILY_CATALOG, tkey, *trec);
  ++n.catalog;
  struct Dev {
    std::string name;
    uint64_t install_lsn = 0;
    uint64_t start_lsn = 0;  // records <= start_lsn are in its snapshot (or precede its install)
  };
  std::vector<Dev> devices;
  Status st;
  for (const auto& prefix : CatalogPrefixes(tenant)) {
    LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kCatalog, prefix, "", [&](std::string_view k, std::string_view v) {
      entry(Record::FAMILY_CATALOG, k, v);
      ++n.catalog;
      if (prefix[0] == 's') ++n.sites;
      if (prefix[0] == 'w') ++n.webhooks;
      if (prefix[0] == 'd') {
        store::v1::DeviceRecord r;
        st = Parse(v, "catalog device '" + std::string(k) + "'", &r);
        if (!st.ok()) return false;
        devices.push_back({DeviceResource(tenant, r.site(), r.id()), r.install_lsn(),
                            r.install_lsn() > 0 ? r.install_lsn() - 1 : 0});
        ++n.devices;
      }
      return true;
    }));
    LOCD_RETURN_IF_ERROR(st);
  }
  LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kCatalog, "k/", "", [&](std::string_view k, std::string_view v) {
    store::v1::KeyRecord r;
    st = Parse(v, "catalog key '" + std::string(k) + "'", &r);
    if (!st.ok()) return false;
    if (r.tenant() != tenant) return true;
    entry(Record::FAMILY_CATALOG, k, v);
    ++n.catalog;
    ++n.keys;
    return true;
  }));
  LOCD_RETURN_IF_ERROR(st);

  // 2. Snapshots (the current device's only: recovery ignores a predecessor's) and history.
  for (Dev& d : devices) {
    auto snap = store.Get(WriteSet::kSnapshot, d.name);
    if (snap.ok()) {
      store::v1::DeviceSnapshot s;
      LOCD_RETURN_IF_ERROR(Parse(*snap, "snapshot '" + d.name + "'", &s));
      if (s.install_lsn() == d.install_lsn) {
        entry(Record::FAMILY_SNAPSHOT, d.name, *snap);
        ++n.snapshots;
        d.start_lsn = s.lsn();
      }
    } else if (snap.status().code() != StatusCode::kNotFound) {
      return snap.status();
    }
    const std::string hp = Store::HistoryPrefix(d.name);
    LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kHistory, hp, "", [&](std::string_view k, std::string_view v) {
      entry(Record::FAMILY_HISTORY, k, v);
      ++n.history;
      return true;
    }));
  }

  // 3. The log after the oldest of those snapshots: the tenant's part of each record.
  if (!devices.empty()) {
    uint64_t from = UINT64_MAX;
    std::vector<std::string> names;
    for (const Dev& d : devices) {
      from = std::min(from, d.start_lsn + 1);
      names.push_back(d.name);
    }
    const std::string site_prefix = TenantResource(tenant) + "/sites/";
    LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kLog, "", Store::LsnKey(from), [&](std::string_view k, std::string_view v) {
      store::v1::LogRecord rec;
      st = Parse(v, "log record " + std::to_string(Store::LsnFromKey(k)), &rec);
      if (!st.ok()) return false;
      bool keep = false;
      if (rec.has_batch()) {
        keep = HasPrefix(rec.batch().site(), site_prefix);
      } else if (rec.has_flush_all()) {
        // Limited to the tenant's devices (of those it listed, if it listed any).
        std::set<std::string> listed(rec.flush_all().devices().begin(), rec.flush_all().devices().end());
        auto* fa = rec.mutable_flush_all();
        fa->clear_devices();
        for (const auto& name : names)
          if (listed.empty() || listed.count(name)) fa->add_devices(name);
        keep = fa->devices_size() > 0;
        if (!keep) rec.clear_flush_all();  // none of the tenant's: an empty list would mean "every device"
      }
      auto* cmds = rec.mutable_commands();
      cmds->erase(std::remove_if(cmds->begin(), cmds->end(),
                                 [&](const store::v1::DeviceCommand& c) { return !HasPrefix(c.device(), site_prefix); }),
                  cmds->end());
      keep = keep || cmds->size() > 0;
      if (keep) {
        entry(Record::FAMILY_LOG, k, rec.SerializeAsString());
        ++n.log;
      }
      return true;
    }));
    LOCD_RETURN_IF_ERROR(st);
  }

  Record t;
  t.mutable_trailer()->set_entries(entries);
  t.mutable_trailer()->set_sha256(digest.Final());
  ok = ok && write(t);
  n.bytes = static_cast<uint64_t>(raw.ByteCount());
  if (!ok) return Status::Unavailable("tenant export: cannot write the output");
  return Status::Ok();
}

namespace {

// Checks that an entry of the file belongs to `tenant`, by its key and by what its record
// names (recovery trusts a record's tenant field): a crafted or mixed-up file must not write
// another tenant's records.
Status CheckOwned(const Record::Entry& e, const std::string& tenant) {
  const std::string& k = e.key();
  const std::string sites = TenantResource(tenant) + "/sites/";
  auto refuse = [&](const std::string& why) {
    return Status::InvalidArgument("transfer file: entry '" + k + "' does not belong to tenant '" + tenant + "'" +
                                   (why.empty() ? "" : " (" + why + ")"));
  };
  auto check = [&](auto* record, auto&& owned) -> Status {
    LOCD_RETURN_IF_ERROR(Parse(e.value(), "entry '" + k + "'", record));
    return owned(*record) ? Status::Ok() : refuse("its record names another tenant");
  };
  switch (e.family()) {
    case Record::FAMILY_CATALOG: {
      if (k == Catalog::TenantKey(tenant)) {
        store::v1::TenantRecord r;
        return check(&r, [&](const auto& r) { return r.id() == tenant; });
      }
      if (HasPrefix(k, "k/")) {
        store::v1::KeyRecord r;
        return check(&r, [&](const auto& r) { return r.tenant() == tenant; });
      }
      if (HasPrefix(k, "s/" + tenant + "/")) {
        store::v1::SiteRecord r;
        return check(&r, [&](const auto& r) { return r.tenant() == tenant; });
      }
      if (HasPrefix(k, "d/" + tenant + "/")) {
        store::v1::DeviceRecord r;
        return check(&r, [&](const auto& r) { return r.tenant() == tenant; });
      }
      if (HasPrefix(k, "w/" + tenant + "/")) {
        store::v1::WebhookRecord r;
        return check(&r, [&](const auto& r) { return r.tenant() == tenant; });
      }
      if (HasPrefix(k, "m/" + tenant + "/")) return Status::Ok();  // a map revision names no tenant
      return refuse("");
    }
    case Record::FAMILY_SNAPSHOT: {
      if (!HasPrefix(k, sites)) return refuse("");
      store::v1::DeviceSnapshot r;
      return check(&r, [&](const auto& r) { return r.device() == k; });
    }
    case Record::FAMILY_HISTORY: return HasPrefix(k, sites) ? Status::Ok() : refuse("");
    case Record::FAMILY_LOG: {
      if (k.size() != 8) return refuse("not a log key");
      store::v1::LogRecord r;
      return check(&r, [&](const store::v1::LogRecord& r) {
        if (r.has_batch() && !HasPrefix(r.batch().site(), sites)) return false;
        for (const auto& d : r.flush_all().devices())
          if (!HasPrefix(d, sites)) return false;
        if (r.has_flush_all() && r.flush_all().devices_size() == 0) return false;  // would flush every device
        for (const auto& c : r.commands())
          if (!HasPrefix(c.device(), sites)) return false;
        return true;
      });
    }
    default: return Status::Internal("transfer file: an entry of unknown family " + std::to_string(e.family()));
  }
}

}  // namespace

Status ImportTenant(Store& store, std::istream& in, TenantImportReport* report) {
  *report = TenantImportReport{};
  google::protobuf::io::IstreamInputStream raw(&in);
  Record r;
  bool clean_eof = false;
  if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(&r, &raw, &clean_eof) || !r.has_header() ||
      r.header().magic() != kMagic)
    return Status::InvalidArgument("not a locd tenant transfer file (no header)");
  const auto header = r.header();
  if (header.format_version() != Store::kFormatVersion)
    return Status::FailedPrecondition("transfer file of tenant '" + header.tenant() + "' has records of format version " +
                                      std::to_string(header.format_version()) + "; this locd writes version " +
                                      std::to_string(Store::kFormatVersion));
  const std::string& tenant = header.tenant();
  LOCD_RETURN_IF_ERROR(ValidateId(tenant, "tenant"));
  report->tenant = tenant;

  std::vector<Record::Entry> entries;
  Digest digest;
  bool trailer = false;
  for (;;) {
    r.Clear();
    if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(&r, &raw, &clean_eof)) break;
    if (r.has_trailer()) {
      if (r.trailer().entries() != entries.size() || r.trailer().sha256() != digest.Final())
        return Status::Internal("transfer file of tenant '" + tenant + "' is damaged: " + std::to_string(entries.size()) +
                                " entries read, the trailer says " + std::to_string(r.trailer().entries()) +
                                (r.trailer().entries() == entries.size() ? ", SHA-256 differs" : ""));
      trailer = true;
      break;
    }
    if (!r.has_entry()) return Status::Internal("transfer file of tenant '" + tenant + "': a record is neither entry nor trailer");
    digest.Add(r.entry().SerializeAsString());
    LOCD_RETURN_IF_ERROR(CheckOwned(r.entry(), tenant));
    entries.push_back(std::move(*r.mutable_entry()));
  }
  if (!trailer)
    return Status::Internal("transfer file of tenant '" + tenant + "' is truncated or damaged after " +
                            std::to_string(entries.size()) + " entries (no valid trailer)");

  // Conflicts: the tenant, or any of its catalog keys (a key hash), already in the target.
  for (const auto& e : entries) {
    if (e.family() != Record::FAMILY_CATALOG) continue;
    auto got = store.Get(WriteSet::kCatalog, e.key());
    if (got.ok())
      return Status::AlreadyExists(e.key() == Catalog::TenantKey(tenant)
                                       ? "tenant '" + tenant + "' already exists in the target store"
                                       : "the target store already has '" + e.key() + "' (tenant '" + tenant + "' not imported)");
    if (got.status().code() != StatusCode::kNotFound) return got.status();
  }

  // LSN mapping: the log entries, in source order, follow the target's last LSN.
  LOCD_ASSIGN_OR_RETURN(const uint64_t last, store.LastLsn());
  report->target_last_lsn_before = last;
  std::vector<uint64_t> src;
  for (const auto& e : entries)
    if (e.family() == Record::FAMILY_LOG) src.push_back(Store::LsnFromKey(e.key()));
  if (!std::is_sorted(src.begin(), src.end()) || std::adjacent_find(src.begin(), src.end()) != src.end())
    return Status::Internal("transfer file of tenant '" + tenant + "': log entries out of order");
  // Records <= x in the source are exactly the first (count of src <= x) imported ones.
  auto map = [&](uint64_t x) -> uint64_t {
    return last + static_cast<uint64_t>(std::upper_bound(src.begin(), src.end(), x) - src.begin());
  };

  WriteSet w;
  TransferCounts& n = report->counts;
  std::set<std::string> cleared;  // devices whose leftover snapshot/history in the target was removed
  auto clear_device = [&](const std::string& name) {
    if (!cleared.insert(name).second) return;
    w.Delete(WriteSet::kSnapshot, name);
    Store::AddDeleteHistory(name, &w);
  };
  for (auto& e : entries) {
    std::string key = e.key();
    std::string value = e.value();
    switch (e.family()) {
      case Record::FAMILY_CATALOG:
        ++n.catalog;
        if (HasPrefix(key, "d/")) {
          store::v1::DeviceRecord d;
          LOCD_RETURN_IF_ERROR(Parse(value, "catalog device '" + key + "'", &d));
          d.set_install_lsn(std::max<uint64_t>(1, map(d.install_lsn())));
          value = d.SerializeAsString();
          clear_device(DeviceResource(tenant, d.site(), d.id()));
          ++n.devices;
        } else if (HasPrefix(key, "s/")) {
          ++n.sites;
        } else if (HasPrefix(key, "k/")) {
          ++n.keys;
        } else if (HasPrefix(key, "w/")) {
          ++n.webhooks;
        }
        break;
      case Record::FAMILY_SNAPSHOT: {
        store::v1::DeviceSnapshot s;
        LOCD_RETURN_IF_ERROR(Parse(value, "snapshot '" + key + "'", &s));
        s.set_lsn(map(s.lsn()));
        s.set_install_lsn(std::max<uint64_t>(1, map(s.install_lsn())));
        value = s.SerializeAsString();
        clear_device(key);
        ++n.snapshots;
        break;
      }
      case Record::FAMILY_HISTORY:
        clear_device(key.substr(0, key.find('\0')));
        ++n.history;
        break;
      case Record::FAMILY_LOG: {
        store::v1::LogRecord rec;
        LOCD_RETURN_IF_ERROR(Parse(value, "log record " + std::to_string(Store::LsnFromKey(key)), &rec));
        key = Store::LsnKey(map(Store::LsnFromKey(key)));
        ++n.log;
        break;
      }
      default: break;
    }
    w.Put(ToFamily(e.family()), std::move(key), std::move(value));
  }
  report->target_last_lsn_after = last + src.size();
  n.bytes = static_cast<uint64_t>(raw.ByteCount());
  return store.Write(w, /*sync=*/true);
}

StatusOr<std::vector<StoredTenant>> ListStoredTenants(const Store& store) {
  std::map<std::string, StoredTenant> by_id;
  LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kCatalog, "t/", "", [&](std::string_view k, std::string_view) {
    const std::string id(k.substr(2));
    by_id[id].id = id;
    return true;
  }));
  for (auto& entry : by_id) {
    StoredTenant& t = entry.second;
    const std::string& id = entry.first;
    LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kCatalog, "s/" + id + "/", "", [&](std::string_view, std::string_view) {
      ++t.sites;
      return true;
    }));
    LOCD_RETURN_IF_ERROR(store.Scan(WriteSet::kCatalog, "d/" + id + "/", "", [&](std::string_view, std::string_view) {
      ++t.devices;
      return true;
    }));
  }
  std::vector<StoredTenant> out;
  for (auto& [id, t] : by_id) out.push_back(std::move(t));
  return out;
}

}  // namespace locd::server
