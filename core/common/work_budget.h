// WorkBudget: a deterministic bound on the work of one estimator call.
//
// One event must never hold a shard's worker for long: every device on the shard waits behind
// it. Loops whose length depends on configuration or data (particles, tags searched) Charge()
// the units of work they do; past the budget of the enclosing Scope, Charge() throws
// WorkBudgetExceeded, which Estimator::Apply/SetPose turn into RESOURCE_EXHAUSTED (the
// estimator is reset, its state may be half-updated). Units are loop iterations, not time,
// so a replay of the same events aborts at the same point on any machine.
//
// Thread safety: the budget is per thread (thread_local); Charge() outside a Scope is free.
#pragma once

#include <cstdint>
#include <exception>

namespace locd {

struct WorkBudgetExceeded : std::exception {
  const char* what() const noexcept override { return "work budget exceeded"; }
};

class WorkBudget {
 public:
  // ~0.2-1 s of filter work on one core; far above any legitimate event (a 100,000-particle
  // filter reading 10 tags uses ~2e6).
  static constexpr uint64_t kDefaultUnits = 200'000'000;

  // Arms this thread's budget for the scope (nested scopes keep the outer one).
  class Scope {
   public:
    explicit Scope(uint64_t units = kDefaultUnits);
    ~Scope();
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;

   private:
    bool outer_;
  };

  static void Charge(uint64_t units) {
    if (left_ == kUnarmed) return;
    if (units > left_) {
      left_ = 0;
      throw WorkBudgetExceeded();
    }
    left_ -= units;
  }

 private:
  static constexpr uint64_t kUnarmed = UINT64_MAX;
  // Inline with its constant initializer: every translation unit reads the thread's slot
  // directly (an extern thread_local goes through a TLS init wrapper, whose weak reference
  // UBSan reported as a null load on worker threads).
  static inline thread_local uint64_t left_ = kUnarmed;
};

}  // namespace locd
