// locd-tenant: moves tenants between data dirs (server/tenant_transfer.h; docs/operations.md
// "Moving tenants between replicas"). Works on stores no daemon holds: export from a stopped
// data dir or a Backup copy of a running one, import into a stopped or new data dir.
//
//   locd-tenant list   --data-dir DIR
//   locd-tenant export --data-dir DIR --tenant T --out FILE   (FILE "-" = stdout)
//   locd-tenant import --data-dir DIR --in FILE              (FILE "-" = stdin)
//
// Exit codes (as locd's): 0 done, 2 usage or precondition (data dir in use, tenant exists or
// missing, another format version), 3 damaged input or store, 1 anything else.
#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <filesystem>
#include <fstream>
#include <iostream>

#include "server/store.h"
#include "server/tenant_transfer.h"

namespace {

using locd::Status;
using locd::StatusCode;

int ExitCode(const Status& st) {
  switch (st.code()) {
    case StatusCode::kOk: return 0;
    case StatusCode::kInvalidArgument:
    case StatusCode::kNotFound:
    case StatusCode::kAlreadyExists:
    case StatusCode::kFailedPrecondition: return 2;
    case StatusCode::kInternal: return 3;
    default: return 1;
  }
}

int Fail(const Status& st) {
  std::cerr << "locd-tenant: " << st.ToString() << std::endl;
  return ExitCode(st);
}

void PrintCounts(const locd::server::TransferCounts& n) {
  std::cout << "  sites " << n.sites << ", devices " << n.devices << ", API keys " << n.keys << ", webhooks "
            << n.webhooks << "\n  records: catalog " << n.catalog << ", snapshots " << n.snapshots << ", history "
            << n.history << ", log " << n.log << "; " << n.bytes << " bytes\n";
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"locd-tenant — move tenants between locd data dirs (stopped daemons or Backup copies)", "locd-tenant"};
  app.require_subcommand(1);
  std::string dir, tenant, out_path, in_path;
  auto* list = app.add_subcommand("list", "the tenants of a data dir with their site and device counts");
  list->add_option("--data-dir", dir, "data dir (no daemon may hold it)")->required();
  auto* exp = app.add_subcommand("export", "write one tenant's records to a transfer file");
  exp->add_option("--data-dir", dir, "data dir or Backup copy (no daemon may hold it)")->required();
  exp->add_option("--tenant", tenant, "tenant id")->required();
  exp->add_option("--out", out_path, "transfer file to write ('-': stdout)")->required();
  auto* imp = app.add_subcommand("import", "add the tenant of a transfer file to a data dir (atomically)");
  imp->add_option("--data-dir", dir, "target data dir, stopped or new (no daemon may hold it)")->required();
  imp->add_option("--in", in_path, "transfer file to read ('-': stdin)")->required();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  spdlog::set_level(spdlog::level::err);  // RocksDB's own warnings repeat what the error says

  // An import may create a new data dir (after its input opened); list and export need a store.
  if (!imp->parsed() && !std::filesystem::exists(std::filesystem::path(dir) / "CURRENT"))
    return Fail(Status::FailedPrecondition("'" + dir + "' holds no locd store"));
  std::ifstream in_file;
  if (imp->parsed() && in_path != "-") {
    in_file.open(in_path, std::ios::binary);
    if (!in_file) return Fail(Status::NotFound("cannot read '" + in_path + "'"));
  }
  locd::server::StoreOptions so;
  so.dir = dir;
  auto store = locd::server::Store::Open(so);
  if (!store.ok()) return Fail(store.status());

  if (list->parsed()) {
    auto tenants = locd::server::ListStoredTenants(**store);
    if (!tenants.ok()) return Fail(tenants.status());
    for (const auto& t : *tenants) std::cout << t.id << "\tsites " << t.sites << "\tdevices " << t.devices << "\n";
    return 0;
  }
  if (exp->parsed()) {
    std::ofstream file;
    if (out_path != "-") {
      if (std::filesystem::exists(out_path))
        return Fail(Status::FailedPrecondition("'" + out_path + "' exists (refusing to overwrite it)"));
      file.open(out_path, std::ios::binary);
      if (!file) return Fail(Status::Unavailable("cannot create '" + out_path + "'"));
    }
    std::ostream& out = out_path == "-" ? std::cout : file;
    locd::server::TenantExportReport r;
    Status st = locd::server::ExportTenant(**store, tenant, out, &r);
    out.flush();
    if (st.ok() && !out) st = Status::Unavailable("cannot write '" + out_path + "'");
    if (!st.ok()) {
      if (out_path != "-") {
        file.close();
        std::filesystem::remove(out_path);
      }
      return Fail(st);
    }
    (out_path == "-" ? std::cerr : std::cout) << "exported tenant '" << tenant << "' (source last LSN "
                                              << r.source_last_lsn << ")\n";
    if (out_path != "-") PrintCounts(r.counts);
    return 0;
  }
  locd::server::TenantImportReport r;
  Status st = locd::server::ImportTenant(**store, in_path == "-" ? std::cin : in_file, &r);
  if (!st.ok()) return Fail(st);
  std::cout << "imported tenant '" << r.tenant << "' (log records " << r.target_last_lsn_before + 1 << ".."
            << r.target_last_lsn_after << " of the target)\n";
  PrintCounts(r.counts);
  return 0;
}
