#include "server/worker_pool.h"

#include <algorithm>

namespace mapalign::server {

WorkerPool::WorkerPool(int workers, int max_queue)
    : workers_(static_cast<std::size_t>(std::max(1, workers))),
      max_queue_(static_cast<std::size_t>(std::max(0, max_queue))) {
  threads_.reserve(workers_);
  for (std::size_t i = 0; i < workers_; ++i) threads_.emplace_back([this] { Loop(); });
}

WorkerPool::~WorkerPool() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  for (auto& t : threads_) t.join();
}

bool WorkerPool::HasRoom() const {
  std::lock_guard<std::mutex> lock(mu_);
  return HasRoomLocked();
}

bool WorkerPool::HasRoomLocked() const {
  // Counting running jobs too: a job just queued for an idle worker must not be refused.
  return !stop_ && queue_.size() + running_ < workers_ + max_queue_;
}

bool WorkerPool::TrySubmit(std::function<void()> job, std::function<void()> then) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!HasRoomLocked()) return false;
    queue_.push_back(Task{std::move(job), std::move(then)});
  }
  cv_.notify_one();
  return true;
}

std::size_t WorkerPool::queued() const {
  std::lock_guard<std::mutex> lock(mu_);
  return queue_.size();
}

std::size_t WorkerPool::running() const {
  std::lock_guard<std::mutex> lock(mu_);
  return running_;
}

void WorkerPool::Loop() {
  for (;;) {
    Task task;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stop_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping and drained
      task = std::move(queue_.front());
      queue_.pop_front();
      ++running_;
    }
    task.job();
    {
      std::lock_guard<std::mutex> lock(mu_);
      --running_;
    }
    if (task.then) task.then();
  }
}

}  // namespace mapalign::server
