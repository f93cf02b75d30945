#include "server/fair_executor.h"

#include <algorithm>

namespace locd::server {

FairExecutor::FairExecutor(int threads, int per_key) : per_key_(std::max(1, per_key)) {
  for (int i = 0; i < std::max(1, threads); ++i) threads_.emplace_back([this] { Run(); });
}

FairExecutor::~FairExecutor() { Stop(); }

void FairExecutor::MaybeReady(const std::string& name, Key& k) {
  if (k.ready || k.jobs.empty() || k.running >= per_key_) return;
  k.ready = true;
  ready_.push_back(name);
  cv_.notify_one();
}

void FairExecutor::Submit(const std::string& key, std::function<void()> job) {
  {
    std::lock_guard<std::mutex> l(mu_);
    if (!stop_) {
      Key& k = keys_[key];
      k.jobs.push_back(std::move(job));
      MaybeReady(key, k);
      return;
    }
  }
  job();
}

void FairExecutor::Stop() {
  {
    std::lock_guard<std::mutex> l(mu_);
    if (stop_ && threads_.empty()) return;
    stop_ = true;
  }
  cv_.notify_all();
  for (auto& t : threads_)
    if (t.joinable()) t.join();
  threads_.clear();
}

void FairExecutor::Run() {
  std::unique_lock<std::mutex> l(mu_);
  while (true) {
    cv_.wait(l, [&] { return !ready_.empty() || (stop_ && keys_.empty()); });
    if (ready_.empty()) return;  // stopping and nothing left
    const std::string name = std::move(ready_.front());
    ready_.pop_front();
    Key& k = keys_.at(name);  // std::map: the reference stays valid while the key is in it
    k.ready = false;
    std::function<void()> job = std::move(k.jobs.front());
    k.jobs.pop_front();
    ++k.running;
    MaybeReady(name, k);  // behind the other keys that wait: round robin
    l.unlock();
    job();
    l.lock();
    --k.running;
    if (k.jobs.empty() && k.running == 0) {
      keys_.erase(name);
    } else {
      MaybeReady(name, k);
    }
    if (stop_ && keys_.empty()) cv_.notify_all();
  }
}

}  // namespace locd::server
