#include "executor.hpp"

namespace hdmap::server {

Executor::Executor(int threads) {
  if (threads < 1) threads = 1;
  for (int i = 0; i < threads; ++i) workers_.emplace_back([this] { WorkerLoop(); });
  timer_ = std::thread([this] { TimerLoop(); });
}

Executor::~Executor() { Stop(); }

bool Executor::Post(std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_) return false;
    tasks_.push_back(std::move(task));
  }
  cv_.notify_one();
  return true;
}

bool Executor::PostAfter(std::chrono::milliseconds delay, std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_) return false;
    delayed_.push(Delayed{std::chrono::steady_clock::now() + delay, seq_++, std::move(task)});
  }
  timer_cv_.notify_one();
  return true;
}

void Executor::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_ && workers_.empty()) return;
    stopping_ = true;
    while (!delayed_.empty()) delayed_.pop();
  }
  cv_.notify_all();
  timer_cv_.notify_all();
  if (timer_.joinable()) timer_.join();
  for (auto& w : workers_) {
    if (w.joinable()) w.join();
  }
  workers_.clear();
}

size_t Executor::Pending() const {
  std::lock_guard<std::mutex> lock(mu_);
  return tasks_.size() + delayed_.size() + running_;
}

void Executor::WorkerLoop() {
  for (;;) {
    std::function<void()> task;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stopping_ || !tasks_.empty(); });
      if (tasks_.empty()) return;  // stopping and drained
      task = std::move(tasks_.front());
      tasks_.pop_front();
      ++running_;
    }
    task();
    std::lock_guard<std::mutex> lock(mu_);
    --running_;
  }
}

void Executor::TimerLoop() {
  std::unique_lock<std::mutex> lock(mu_);
  while (!stopping_) {
    if (delayed_.empty()) {
      timer_cv_.wait(lock);
      continue;
    }
    const auto due = delayed_.top().due;
    if (std::chrono::steady_clock::now() < due) {
      timer_cv_.wait_until(lock, due);
      continue;
    }
    // priority_queue::top is const: move the task out through a copy of the node.
    Delayed d = delayed_.top();
    delayed_.pop();
    tasks_.push_back(std::move(d.task));
    cv_.notify_one();
  }
}

}  // namespace hdmap::server
