// A real `locd` child process on a free loopback port, for end-to-end tests.
#pragma once

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "clients/client/connection.h"
#include "tests/clients/test_util.h"

namespace locd::testing {

class LocdProcess {
 public:
  // Starts `locd --listen 127.0.0.1:PORT <extra>` and waits until it answers (bounded).
  // Without --data-dir / --ephemeral / --demo in `extra`, the daemon gets a fresh data dir of
  // its own (the durable default of production), removed at destruction.
  explicit LocdProcess(std::vector<std::string> extra, const std::string& name = "locd") {
    port_ = FreePort();
    address_ = "127.0.0.1:" + std::to_string(port_);
    std::vector<std::string> argv = {LOCD_BIN, "--listen", address_, "--log-level", "warn"};
    bool has_state = false;
    for (const auto& a : extra)
      if (a == "--data-dir" || a == "--ephemeral" || a == "--demo" || a.rfind("--data-dir=", 0) == 0) has_state = true;
    if (!has_state) {
      own_dir_ = TempPath(name + "_" + std::to_string(port_) + ".data");
      std::filesystem::remove_all(own_dir_);
      argv.push_back("--data-dir");
      argv.push_back(own_dir_);
    }
    argv.insert(argv.end(), extra.begin(), extra.end());
    log_ = TempPath(name + ".log");
    proc_ = std::make_unique<ChildProcess>(argv, log_);
  }
  ~LocdProcess() {
    proc_.reset();
    if (!own_dir_.empty()) std::filesystem::remove_all(own_dir_);
  }

  // Returns true iff the server answers a health-like call within timeout_s.
  bool WaitReady(const std::string& key = "", double timeout_s = 30) {
    client::ConnectionOptions o;
    o.server = address_;
    o.key = key;
    auto c = client::Connection::Create(o);
    if (!c.ok()) return false;
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < end) {
      if (!proc_->Running()) return false;
      if ((*c)->WaitForConnected(0.5)) {
        locd::v1::ListTenantsRequest req;
        locd::v1::ListTenantsResponse resp;
        auto ctx = (*c)->NewContext("", 2);
        grpc::Status s = (*c)->admin().ListTenants(ctx.get(), req, &resp);
        if (s.error_code() != grpc::UNAVAILABLE && s.error_code() != grpc::DEADLINE_EXCEEDED) return true;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }

  std::unique_ptr<client::Connection> Connect(const std::string& key = "") const {
    client::ConnectionOptions o;
    o.server = address_;
    o.key = key;
    auto c = client::Connection::Create(o);
    return std::move(c).value();
  }

  const std::string& address() const { return address_; }
  ChildProcess& process() { return *proc_; }
  std::string Output() const { return proc_->Output(); }

 private:
  int port_ = 0;
  std::string address_;
  std::string log_;
  std::string own_dir_;
  std::unique_ptr<ChildProcess> proc_;
};

}  // namespace locd::testing
