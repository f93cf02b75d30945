// FairExecutor: a small thread pool fair between keys (tenants).
//
// Admin calls can be slow (a map of millions of tags, an fsync per commit) and Query calls can
// be expensive (a ListPoses of 1000 poses is ~7 ms of CPU); they must not run on gRPC's callback
// threads where one tenant's many calls would share the CPU with — and delay — every other
// tenant's. Each key runs at most `per_key` jobs at a time, started in submission order; keys
// with work are served round robin, so a tenant occupies at most `per_key` of the pool's
// threads and another tenant's job starts as soon as a thread is free.
//
// Thread safety: thread-safe. Stop() runs what is queued, then joins (the destructor calls it).
#pragma once

#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace locd::server {

class FairExecutor {
 public:
  // `threads` workers (at least 1); at most `per_key` (at least 1) jobs of one key at a time.
  explicit FairExecutor(int threads, int per_key = 1);
  ~FairExecutor();
  FairExecutor(const FairExecutor&) = delete;
  FairExecutor& operator=(const FairExecutor&) = delete;

  // Runs `job` on a pool thread once fewer than per_key jobs of `key` run and the jobs of `key`
  // submitted before it have started. After Stop() the job runs on the calling thread.
  void Submit(const std::string& key, std::function<void()> job);
  void Stop();

 private:
  struct Key {
    std::deque<std::function<void()>> jobs;  // queued, not started
    int running = 0;
    bool ready = false;  // in ready_
  };
  void Run();
  // Puts `k` in ready_ if it has a queued job, room to run it and is not there yet.
  void MaybeReady(const std::string& name, Key& k);

  const int per_key_;
  std::mutex mu_;
  std::condition_variable cv_;
  // Protected by mu_.
  std::map<std::string, Key> keys_;  // keys with queued or running jobs
  std::deque<std::string> ready_;    // keys that may start a job, round-robin order
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace locd::server
