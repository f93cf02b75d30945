// FairExecutor: a small thread pool for admin calls, fair between keys (tenants).
//
// Admin calls can be slow (a map of millions of tags, an fsync per commit); they must not run
// on gRPC's callback threads, and one tenant's slow calls must not delay another tenant's.
// Jobs of one key run one at a time, in submission order; keys with work are served round
// robin, so a tenant occupies at most one of the pool's threads.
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
  explicit FairExecutor(int threads);
  ~FairExecutor();
  FairExecutor(const FairExecutor&) = delete;
  FairExecutor& operator=(const FairExecutor&) = delete;

  // Runs `job` on a pool thread, after the jobs of `key` submitted before it. After Stop() the
  // job runs on the calling thread.
  void Submit(const std::string& key, std::function<void()> job);
  void Stop();

 private:
  void Run();

  std::mutex mu_;
  std::condition_variable cv_;
  // Protected by mu_.
  std::map<std::string, std::deque<std::function<void()>>> queues_;  // keys with queued jobs
  std::deque<std::string> ready_;  // keys with queued jobs and none running, round-robin order
  std::map<std::string, bool> running_;  // keys with a job running
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace locd::server
