// Executor: a fixed pool of threads for the blocking parts of RPC handling (SQLite, fsync'd
// appends, blob reads, codec work), plus delayed tasks (watch polling, upload expiry). gRPC
// callback reactions only validate and hand work over, so they never block gRPC's own threads.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <queue>
#include <thread>
#include <vector>

namespace hdmap::server {

class Executor {
 public:
  /// `threads` >= 1 worker threads plus one timer thread.
  explicit Executor(int threads);
  /// Stop(): queued tasks still run; delayed tasks not yet due are dropped.
  ~Executor();
  Executor(const Executor&) = delete;
  Executor& operator=(const Executor&) = delete;

  /// Runs `task` on a pool thread (after Stop(): dropped, returns false).
  bool Post(std::function<void()> task);
  /// Runs `task` on a pool thread after `delay`.
  bool PostAfter(std::chrono::milliseconds delay, std::function<void()> task);
  /// Runs what is queued, drops delayed tasks, joins the threads. Idempotent.
  void Stop();
  /// Tasks waiting or running (for tests and logs).
  size_t Pending() const;

 private:
  struct Delayed {
    std::chrono::steady_clock::time_point due;
    uint64_t seq;
    std::function<void()> task;
    bool operator>(const Delayed& o) const { return due != o.due ? due > o.due : seq > o.seq; }
  };
  void WorkerLoop();
  void TimerLoop();

  mutable std::mutex mu_;
  std::condition_variable cv_;                                                  // workers wait for tasks
  std::condition_variable timer_cv_;                                            // the timer waits for the next due task
  std::deque<std::function<void()>> tasks_;                                     // Guarded by mu_
  std::priority_queue<Delayed, std::vector<Delayed>, std::greater<>> delayed_;  // Guarded by mu_
  uint64_t seq_ = 0;                                                            // Guarded by mu_
  size_t running_ = 0;                                                          // Guarded by mu_
  bool stopping_ = false;                                                       // Guarded by mu_
  std::vector<std::thread> workers_;
  std::thread timer_;
};

}  // namespace hdmap::server
