// A test-only estimator with trivially predictable output, so server tests can assert exact
// poses: it starts "tracking" at the origin; odometry moves it by (dx, dy) in the vehicle
// frame and turns it by dtheta; IMU, RFID and Wi-Fi events are accepted and counted.
// Its kind is "test_integrator"; TestEstimatorFactory falls back to the core factory for
// every other kind.
#pragma once

#include <chrono>
#include <cmath>
#include <thread>
#include <memory>

#include "core/common/byte_io.h"
#include "core/common/work_budget.h"
#include "core/filters/estimator.h"
#include "server/catalog.h"
#include "server/server.h"

namespace locd::testing {

class IntegratorEstimator final : public Estimator {
 public:
  Estimate estimate() const override {
    Estimate e;
    e.t = last_time();
    e.pose = pose_;
    e.cov = Mat3::Identity() * (0.01 + 0.001 * static_cast<double>(applied_));
    e.status = TrackStatus::kTracking;
    e.reason = "test integrator";
    return e;
  }
  std::string_view kind() const override { return "test_integrator"; }
  std::unique_ptr<Estimator> Clone() const override { return std::make_unique<IntegratorEstimator>(*this); }
  size_t MemoryBytes() const override { return sizeof(*this); }
  int applied() const { return applied_; }

 protected:
  Status Predict(double, const OdometryIncrement& u) override {
    const double c = std::cos(pose_.z()), s = std::sin(pose_.z());
    pose_.x() += c * u.dx - s * u.dy;
    pose_.y() += s * u.dx + c * u.dy;
    pose_.z() = WrapAngle(pose_.z() + u.dtheta);
    ++applied_;
    return Status::Ok();
  }
  Status Predict(double, double, const ImuIncrement&) override {
    ++applied_;
    return Status::Ok();
  }
  Status Correct(double, const RfidScan&) override {
    ++applied_;
    return Status::Ok();
  }
  Status Correct(double, const WifiScan&) override {
    ++applied_;
    return Status::Ok();
  }
  Status DoSetPose(double, const Vec3& pose, const Mat3&) override {
    pose_ = pose;
    return Status::Ok();
  }
  void DoReset() override {
    pose_ = Vec3::Zero();
    applied_ = 0;
  }

 private:
  Vec3 pose_ = Vec3::Zero();
  int applied_ = 0;
};

// The shared part of the misbehaving test filters below: a pose moved by odometry dx, every
// other sensor accepted and ignored.
class MovingPointEstimator : public Estimator {
 public:
  Estimate estimate() const override {
    Estimate e;
    e.t = last_time();
    e.pose = pose_;
    e.cov = Mat3::Identity() * 0.01;
    e.status = TrackStatus::kTracking;
    return e;
  }
  size_t MemoryBytes() const override { return sizeof(*this); }

 protected:
  Status Predict(double, const OdometryIncrement& u) override {
    pose_.x() += u.dx;
    return Status::Ok();
  }
  Status Predict(double, double, const ImuIncrement&) override { return Status::Ok(); }
  Status Correct(double, const RfidScan&) override { return Status::Ok(); }
  Status Correct(double, const WifiScan&) override { return Status::Ok(); }
  Status DoSetPose(double, const Vec3& pose, const Mat3&) override {
    pose_ = pose;
    return Status::Ok();
  }
  void DoReset() override { pose_ = Vec3::Zero(); }

  Vec3 pose_ = Vec3::Zero();
};

// "test_runaway": its RFID update runs away (charges more work than any event may use), as a
// filter bug or a pathological input would: the per-event WorkBudget must abort it and the
// server quarantine the device.
class RunawayEstimator final : public MovingPointEstimator {
 public:
  std::string_view kind() const override { return "test_runaway"; }
  std::unique_ptr<Estimator> Clone() const override { return std::make_unique<RunawayEstimator>(*this); }

 protected:
  Status Correct(double, const RfidScan&) override {
    for (;;) WorkBudget::Charge(1'000'000);  // never returns on its own
  }
  using MovingPointEstimator::Correct;
};

// "test_slow" (with state snapshots): its odometry update with dx == 0.777 takes 3 s without
// charging the work budget — a filter bug in a loop the budget does not see. The watchdog can
// only report and mark it; recovery must skip it (server_hardening_test, StuckEventTest).
class SlowEstimator final : public MovingPointEstimator {
 public:
  static constexpr double kPoisonDx = 0.777;
  static constexpr int kSlowMs = 3000;
  std::string_view kind() const override { return "test_slow"; }
  std::unique_ptr<Estimator> Clone() const override { return std::make_unique<SlowEstimator>(*this); }

 protected:
  Status Predict(double t, const OdometryIncrement& u) override {
    if (u.dx == kPoisonDx) std::this_thread::sleep_for(std::chrono::milliseconds(kSlowMs));
    return MovingPointEstimator::Predict(t, u);
  }
  using MovingPointEstimator::Predict;
  void DoSaveState(ByteWriter& w) const override {
    for (int i = 0; i < 3; ++i) w.F64(pose_(i));
  }
  Status DoLoadState(ByteReader& r) override {
    for (int i = 0; i < 3; ++i) r.F64(&pose_(i));
    return r.status();
  }
  Status AdoptState(Estimator& loaded) override {
    LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(SlowEstimator), loaded));
    *this = static_cast<SlowEstimator&>(loaded);
    return Status::Ok();
  }
};

inline server::EstimatorFactory TestEstimatorFactory() {
  auto fallback = server::DefaultEstimatorFactory();
  return [fallback](const DeviceConfig& cfg, std::shared_ptr<const SiteMap> map) -> StatusOr<std::unique_ptr<Estimator>> {
    if (cfg.filter.kind == "test_integrator") return std::unique_ptr<Estimator>(std::make_unique<IntegratorEstimator>());
    if (cfg.filter.kind == "test_runaway") return std::unique_ptr<Estimator>(std::make_unique<RunawayEstimator>());
    if (cfg.filter.kind == "test_slow") return std::unique_ptr<Estimator>(std::make_unique<SlowEstimator>());
    return fallback(cfg, std::move(map));
  };
}

}  // namespace locd::testing
