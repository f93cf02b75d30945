// Clang thread-safety annotations (https://clang.llvm.org/docs/ThreadSafetyAnalysis.html) and
// the annotated mutex the server uses, so that "protected by mu_" can be checked by the
// compiler: building server/ with clang and -Wthread-safety reports a guarded field touched
// without its lock. (Not yet part of CI: the default build is GCC, where the macros expand to
// nothing.)
//
// Usage (LevelDB/Abseil style):
//   mutable Mutex mu_;
//   int x_ LOCD_GUARDED_BY(mu_);
//   void f() { MutexLock l(&mu_); ++x_; }
//   void g() LOCD_REQUIRES(mu_);
//
// Thread safety: Mutex is a std::mutex; MutexLock and UniqueLock are scoped guards.
#pragma once

#include <condition_variable>
#include <mutex>

#if defined(__clang__)
#define LOCD_THREAD_ANNOTATION(x) __attribute__((x))
#else
#define LOCD_THREAD_ANNOTATION(x)
#endif

#define LOCD_CAPABILITY(x) LOCD_THREAD_ANNOTATION(capability(x))
#define LOCD_SCOPED_CAPABILITY LOCD_THREAD_ANNOTATION(scoped_lockable)
#define LOCD_GUARDED_BY(x) LOCD_THREAD_ANNOTATION(guarded_by(x))
#define LOCD_PT_GUARDED_BY(x) LOCD_THREAD_ANNOTATION(pt_guarded_by(x))
#define LOCD_REQUIRES(...) LOCD_THREAD_ANNOTATION(requires_capability(__VA_ARGS__))
#define LOCD_EXCLUDES(...) LOCD_THREAD_ANNOTATION(locks_excluded(__VA_ARGS__))
#define LOCD_ACQUIRE(...) LOCD_THREAD_ANNOTATION(acquire_capability(__VA_ARGS__))
#define LOCD_RELEASE(...) LOCD_THREAD_ANNOTATION(release_capability(__VA_ARGS__))
#define LOCD_ACQUIRED_BEFORE(...) LOCD_THREAD_ANNOTATION(acquired_before(__VA_ARGS__))
#define LOCD_NO_THREAD_SAFETY_ANALYSIS LOCD_THREAD_ANNOTATION(no_thread_safety_analysis)

namespace locd::server {

class LOCD_CAPABILITY("mutex") Mutex {
 public:
  Mutex() = default;
  Mutex(const Mutex&) = delete;
  Mutex& operator=(const Mutex&) = delete;
  void lock() LOCD_ACQUIRE() { mu_.lock(); }
  void unlock() LOCD_RELEASE() { mu_.unlock(); }
  std::mutex& native() { return mu_; }

 private:
  std::mutex mu_;
};

// Holds `mu` for its scope.
class LOCD_SCOPED_CAPABILITY MutexLock {
 public:
  explicit MutexLock(Mutex* mu) LOCD_ACQUIRE(mu) : mu_(mu) { mu_->lock(); }
  ~MutexLock() LOCD_RELEASE() { mu_->unlock(); }
  MutexLock(const MutexLock&) = delete;
  MutexLock& operator=(const MutexLock&) = delete;

 private:
  Mutex* const mu_;
};

// A scoped lock that a condition variable can wait on and that can be released early.
class LOCD_SCOPED_CAPABILITY UniqueLock {
 public:
  explicit UniqueLock(Mutex* mu) LOCD_ACQUIRE(mu) : l_(mu->native()) {}
  ~UniqueLock() LOCD_RELEASE() {}
  UniqueLock(const UniqueLock&) = delete;
  UniqueLock& operator=(const UniqueLock&) = delete;
  void Unlock() LOCD_RELEASE() { l_.unlock(); }
  void Lock() LOCD_ACQUIRE() { l_.lock(); }
  // Waits on `cv` (the lock is held again when it returns).
  template <typename Pred>
  void Wait(std::condition_variable& cv, Pred pred) { cv.wait(l_, pred); }
  template <typename Duration, typename Pred>
  bool WaitFor(std::condition_variable& cv, Duration d, Pred pred) { return cv.wait_for(l_, d, pred); }

 private:
  std::unique_lock<std::mutex> l_;
};

}  // namespace locd::server
