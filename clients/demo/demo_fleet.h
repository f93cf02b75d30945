// The simulated fleet of `locd --demo`, started by the composition root of `locd`
// (server/daemon/main.cc) with what server/demo.h ProvisionDemo created; this library does
// not depend on server/. For every provisioned demo device it simulates one closed lap of a
// route with the core simulator (core/sim/simulation.h: odometry 333 Hz + RFID 50 Hz for
// vehicles, IMU 10 Hz + Wi-Fi 1 Hz for handhelds, with the papers' noise models) and replays
// that lap forever, shifted in time and seq, so the fleet runs until shutdown with bounded
// memory. Device time is the wall clock, so `locctl history --at 14:03` means 14:03.
//
// The events stream over real gRPC to the daemon's loopback address with the demo key, one
// gateway stream (IngestSession) carrying one batch per device every 100 ms; a dropped stream
// reconnects and resends what was not acknowledged.
//
// Thread safety: DemoFleetRunner is driven by its own thread; Stop() may be called from any
// thread, once or more.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "clients/client/connection.h"
#include "clients/client/ingest_session.h"
#include "core/common/status.h"
#include "core/filters/device_config.h"
#include "core/map/site_map.h"
#include "locd/v1/ingest.pb.h"

namespace locd::demo {

// What the fleet streams into.
struct FleetTarget {
  std::string address;    // "127.0.0.1:PORT"
  std::string key;        // API key with the ingest role
  std::string site_name;  // tenants/t/sites/s
  SiteMapSpec map;
  struct Device {
    std::string id;
    bool vehicle = true;
    DeviceConfig config;
  };
  std::vector<Device> devices;
  double batch_interval_s = 0.1;
  uint64_t seed = 1;
};

// The event source of one device.
class DeviceFeed {
 public:
  virtual ~DeviceFeed() = default;
  // Appends the events with device time <= until_ns (after those already produced).
  virtual void Generate(int64_t until_ns, locd::v1::EventBatch* out) = 0;
};

// A feed replaying one simulated lap forever. `route_index` picks the route.
StatusOr<std::unique_ptr<DeviceFeed>> MakeSimulatedFeed(const FleetTarget& target, size_t device_index,
                                                        int64_t t0_ns);

class DemoFleetRunner {
 public:
  // Builds the feeds (simulating the laps) and starts streaming.
  static StatusOr<std::unique_ptr<DemoFleetRunner>> Start(FleetTarget target);
  ~DemoFleetRunner();  // Stop()

  DemoFleetRunner(const DemoFleetRunner&) = delete;
  DemoFleetRunner& operator=(const DemoFleetRunner&) = delete;

  // Stops streaming, drains briefly and joins the thread.
  void Stop();
  // Events sent so far.
  uint64_t events_sent() const { return sent_.load(); }

 private:
  DemoFleetRunner() = default;
  void Run();

  // Constant after Start().
  FleetTarget target_;
  std::vector<std::unique_ptr<DeviceFeed>> feeds_;
  std::unique_ptr<client::Connection> conn_;
  int64_t t0_ns_ = 0;
  std::chrono::steady_clock::time_point steady0_;

  std::mutex mu_;
  std::condition_variable cv_;
  bool stop_ = false;  // Protected by mu_.
  std::atomic<uint64_t> sent_{0};
  std::thread thread_;
};

}  // namespace locd::demo
