// KeyLimiter: at most `limit` concurrent holders per key (a tenant), refused beyond.
//
// The HTTP server has a fixed pool of worker threads shared by every tenant and by /metrics
// (server/http_server.h). A request of the JSON API holds its worker while the handler runs and
// while its body is written — a slow read of one tenant, or a client of that tenant that stops
// reading its response, keeps the worker for as long. KeyLimiter caps what one tenant holds at a
// time (requests and SSE streams separately), so the rest of the pool stays free for the others;
// a request beyond the cap is answered 429 (RESOURCE_EXHAUSTED naming the limit) instead of
// queueing behind the tenant's own, which would take a worker thread to wait in.
//
// One exception keeps a well-behaved client from being refused: a client that sends its next
// request as soon as it has read the previous answer can reach the server before the worker
// that wrote that answer has released its slot. So one request per key may wait up to `grace`
// for a slot (a second one is refused at once): a tenant holds at most limit + 1 workers, the
// extra one for at most `grace`.
//
// Thread safety: thread-safe; a slot may be released on any thread.
#pragma once

#include <chrono>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <string>

namespace locd::server {

class KeyLimiter {
 public:
  explicit KeyLimiter(int limit) : state_(std::make_shared<State>()) { state_->limit = limit < 1 ? 1 : limit; }

  int limit() const { return state_->limit; }

  // A slot for `key`, released when the last copy of the returned pointer goes; null if `key`
  // holds `limit` slots and none is released within `grace` (at once if another request of the
  // key is already waiting). The limiter may be destroyed before its slots.
  std::shared_ptr<const void> TryAcquire(const std::string& key,
                                         std::chrono::milliseconds grace = std::chrono::milliseconds(0)) {
    State& s = *state_;
    std::unique_lock<std::mutex> l(s.mu);
    Count& c = s.keys[key];  // stays in the map while held or waiting > 0
    if (c.held >= s.limit) {
      if (grace.count() <= 0 || c.waiting > 0) return nullptr;
      ++c.waiting;
      const bool freed = s.cv.wait_for(l, grace, [&] { return c.held < s.limit; });
      --c.waiting;
      if (!freed) return nullptr;
    }
    ++c.held;
    auto state = state_;
    return std::shared_ptr<const void>(static_cast<const void*>(state.get()), [state, key](const void*) {
      {
        std::lock_guard<std::mutex> g(state->mu);
        auto it = state->keys.find(key);
        if (it != state->keys.end() && --it->second.held <= 0 && it->second.waiting == 0) state->keys.erase(it);
      }
      state->cv.notify_all();
    });
  }

  // Requests of `key` waiting for a slot now (0 or 1).
  int waiting(const std::string& key) const {
    std::lock_guard<std::mutex> l(state_->mu);
    auto it = state_->keys.find(key);
    return it == state_->keys.end() ? 0 : it->second.waiting;
  }

 private:
  struct Count {
    int held = 0;
    int waiting = 0;
  };
  struct State {
    std::mutex mu;
    std::condition_variable cv;  // a slot was released
    int limit = 1;
    std::map<std::string, Count> keys;  // keys holding or waiting for a slot
  };
  std::shared_ptr<State> state_;
};

}  // namespace locd::server
