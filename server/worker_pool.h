// A fixed set of threads with a bounded queue: submitting never blocks, a full pool says no at
// once.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace mapalign::server {

class WorkerPool {
 public:
  /// `workers` threads (>= 1); at most `max_queue` jobs wait beyond those running.
  WorkerPool(int workers, int max_queue);
  /// Runs every accepted job, then joins (accepted work always completes, so callers that finish
  /// an RPC from a job are never left hanging).
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  /// Queues `job`; false (and `job` dropped) when all workers are busy and the queue is full.
  /// `then` (optional) runs on the same worker after the job's slot is released: answer the RPC
  /// there, so a client that sends its next request on the answer finds the slot free.
  bool TrySubmit(std::function<void()> job, std::function<void()> then = {});

  /// Whether a TrySubmit now would be accepted. A hint for refusing early (before a request's
  /// payload is received): another thread can take or free a slot at once.
  bool HasRoom() const;
  std::size_t queued() const;   ///< accepted, not started
  std::size_t running() const;  ///< started, not finished

 private:
  void Loop();
  bool HasRoomLocked() const;  // mu_ held
  const std::size_t workers_;
  const std::size_t max_queue_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  struct Task {
    std::function<void()> job;
    std::function<void()> then;
  };
  std::deque<Task> queue_;
  std::size_t running_ = 0;
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace mapalign::server
