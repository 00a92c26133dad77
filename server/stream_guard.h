// Bounds on client streams: a capacity counter per kind of stream (Slots) and a watchdog thread
// that ends streams idle or open for too long. The callback API has no per-read timeout, so a
// client that opens a stream and then sends nothing would otherwise hold its reactor forever.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"

namespace mapalign::server {

/// At most `capacity` holders at once; acquiring never blocks.
class Slots {
 public:
  /// A held slot, released on destruction (move-only).
  class Lease {
   public:
    Lease() = default;
    Lease(Lease&& o) noexcept : slots_(o.slots_) { o.slots_ = nullptr; }
    Lease& operator=(Lease&& o) noexcept;
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    ~Lease() { Reset(); }
    /// Gives the slot back now (idempotent).
    void Reset();
    bool held() const { return slots_ != nullptr; }

   private:
    friend class Slots;
    explicit Lease(Slots* s) : slots_(s) {}
    Slots* slots_ = nullptr;
  };

  /// `capacity` >= 1 holders; `what` names them in the RESOURCE_EXHAUSTED message, `reason` is its
  /// ErrorInfo reason and `retry_delay` its RetryInfo delay (proto/errors.h).
  Slots(int capacity, std::string what, std::string reason = "SLOTS_FULL",
        std::chrono::milliseconds retry_delay = std::chrono::milliseconds(1000))
      : capacity_(capacity),
        what_(std::move(what)),
        reason_(std::move(reason)),
        retry_delay_(retry_delay) {}
  /// A lease, or RESOURCE_EXHAUSTED ("busy, retry later", with ErrorInfo and RetryInfo) when all
  /// slots are taken.
  absl::Status TryAcquire(Lease* lease);
  int in_use() const { return used_.load(); }
  int capacity() const { return capacity_; }

 private:
  const int capacity_;
  const std::string what_;
  const std::string reason_;
  const std::chrono::milliseconds retry_delay_;
  std::atomic<int> used_{0};
};

/// One watched stream. The expiry callback runs on the watchdog thread under this guard's lock;
/// a reactor that takes Lock() around its reactions and calls Disarm() before it is deleted is
/// never called concurrently with a reaction nor after its deletion.
class StreamGuard {
 public:
  using Clock = std::chrono::steady_clock;
  StreamGuard(std::chrono::milliseconds idle, std::chrono::milliseconds total,
              std::function<void(const absl::Status&)> on_expire);

  /// Serialises the caller with the expiry callback. Lock order: this lock before any reactor lock.
  std::unique_lock<std::mutex> Lock() { return std::unique_lock<std::mutex>(mu_); }
  /// A message arrived: restarts the idle timer (lock-free).
  void Touch() { last_ns_ = Now(); }
  /// No callback after this returns. Call with Lock() held.
  void Disarm() { on_expire_ = nullptr; }

 private:
  friend class StreamWatchdog;
  static std::int64_t Now();
  // Fires the callback once if a limit passed at `now`; true when the guard is done with.
  bool CheckAt(std::int64_t now);

  std::mutex mu_;
  std::function<void(const absl::Status&)> on_expire_;  // guarded by mu_
  const std::int64_t idle_ns_, total_ns_, start_ns_;
  std::atomic<std::int64_t> last_ns_;
};

/// A thread checking every watched stream each `period`.
class StreamWatchdog {
 public:
  explicit StreamWatchdog(std::chrono::milliseconds period = std::chrono::milliseconds(100));
  /// Stops the thread (callbacks pending are not run).
  ~StreamWatchdog();
  StreamWatchdog(const StreamWatchdog&) = delete;
  StreamWatchdog& operator=(const StreamWatchdog&) = delete;

  /// Watches a stream: `on_expire` gets DEADLINE_EXCEEDED once no message came for `idle` or the
  /// stream has been open for `total`, unless disarmed first.
  std::shared_ptr<StreamGuard> Watch(std::chrono::milliseconds idle,
                                     std::chrono::milliseconds total,
                                     std::function<void(const absl::Status&)> on_expire);
  /// Streams currently watched (armed or not yet collected).
  std::size_t watched() const;

 private:
  void Loop();
  const std::chrono::milliseconds period_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::vector<std::weak_ptr<StreamGuard>> guards_;
  std::thread thread_;
};

/// Seconds as milliseconds (at least 1 ms).
std::chrono::milliseconds SecondsToMs(double s);

}  // namespace mapalign::server
