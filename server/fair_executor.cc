#include "server/fair_executor.h"

#include <algorithm>

namespace locd::server {

FairExecutor::FairExecutor(int threads) {
  for (int i = 0; i < std::max(1, threads); ++i) threads_.emplace_back([this] { Run(); });
}

FairExecutor::~FairExecutor() { Stop(); }

void FairExecutor::Submit(const std::string& key, std::function<void()> job) {
  {
    std::lock_guard<std::mutex> l(mu_);
    if (!stop_) {
      auto& q = queues_[key];
      q.push_back(std::move(job));
      if (q.size() == 1 && running_.count(key) == 0) ready_.push_back(key);
      cv_.notify_one();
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
    cv_.wait(l, [&] { return !ready_.empty() || (stop_ && queues_.empty()); });
    if (ready_.empty()) return;  // stopping and nothing left
    std::string key = std::move(ready_.front());
    ready_.pop_front();
    auto it = queues_.find(key);
    std::function<void()> job = std::move(it->second.front());
    it->second.pop_front();
    running_[key] = true;
    l.unlock();
    job();
    l.lock();
    running_.erase(key);
    it = queues_.find(key);
    if (it->second.empty()) {
      queues_.erase(it);
    } else {
      ready_.push_back(key);  // behind the other keys that wait: round robin
      cv_.notify_one();
    }
    if (stop_ && queues_.empty()) cv_.notify_all();
  }
}

}  // namespace locd::server
