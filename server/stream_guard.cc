#include "server/stream_guard.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "proto/errors.h"

namespace mapalign::server {

Slots::Lease& Slots::Lease::operator=(Lease&& o) noexcept {
  if (this != &o) {
    Reset();
    slots_ = o.slots_;
    o.slots_ = nullptr;
  }
  return *this;
}

void Slots::Lease::Reset() {
  if (slots_ != nullptr) slots_->used_.fetch_sub(1);
  slots_ = nullptr;
}

absl::Status Slots::TryAcquire(Lease* lease) {
  int used = used_.load();
  do {
    if (used >= capacity_) {
      return wire::BusyError(absl::StrCat("the server is busy: ", capacity_, " ", what_,
                                          " at once at most; retry later"),
                             reason_, retry_delay_);
    }
  } while (!used_.compare_exchange_weak(used, used + 1));
  *lease = Lease(this);
  return absl::OkStatus();
}

std::int64_t StreamGuard::Now() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch())
      .count();
}

StreamGuard::StreamGuard(std::chrono::milliseconds idle, std::chrono::milliseconds total,
                         std::function<void(const absl::Status&)> on_expire)
    : on_expire_(std::move(on_expire)),
      idle_ns_(std::chrono::duration_cast<std::chrono::nanoseconds>(idle).count()),
      total_ns_(std::chrono::duration_cast<std::chrono::nanoseconds>(total).count()),
      start_ns_(Now()),
      last_ns_(start_ns_) {}

bool StreamGuard::CheckAt(std::int64_t now) {
  std::lock_guard<std::mutex> lock(mu_);
  if (!on_expire_) return true;
  absl::Status why;
  if (now - start_ns_ > total_ns_) {
    why = wire::WithReason(
        absl::DeadlineExceededError(absl::StrFormat(
            "the stream was open longer than the server allows (%.0f s)", total_ns_ / 1e9)),
        wire::reason::kStreamTooLong);
  } else if (now - last_ns_.load() > idle_ns_) {
    why = wire::WithReason(
        absl::DeadlineExceededError(absl::StrFormat(
            "the stream was idle longer than the server allows (%.1f s without a message)",
            idle_ns_ / 1e9)),
        wire::reason::kIdleTimeout);
  } else {
    return false;
  }
  auto cb = std::move(on_expire_);
  on_expire_ = nullptr;
  cb(why);
  return true;
}

StreamWatchdog::StreamWatchdog(std::chrono::milliseconds period) : period_(period) {
  thread_ = std::thread([this] { Loop(); });
}

StreamWatchdog::~StreamWatchdog() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

std::shared_ptr<StreamGuard> StreamWatchdog::Watch(
    std::chrono::milliseconds idle, std::chrono::milliseconds total,
    std::function<void(const absl::Status&)> on_expire) {
  auto g = std::make_shared<StreamGuard>(idle, total, std::move(on_expire));
  std::lock_guard<std::mutex> lock(mu_);
  guards_.push_back(g);
  return g;
}

std::size_t StreamWatchdog::watched() const {
  std::lock_guard<std::mutex> lock(mu_);
  return guards_.size();
}

void StreamWatchdog::Loop() {
  std::unique_lock<std::mutex> lock(mu_);
  while (!stop_) {
    cv_.wait_for(lock, period_, [this] { return stop_; });
    if (stop_) return;
    // Callbacks run without the watchdog's lock (they finish RPCs); the shared_ptrs keep the
    // guards alive meanwhile even if their reactors are deleted.
    std::vector<std::shared_ptr<StreamGuard>> live;
    live.reserve(guards_.size());
    for (const auto& w : guards_) {
      if (auto g = w.lock()) live.push_back(std::move(g));
    }
    lock.unlock();
    const std::int64_t now = StreamGuard::Now();
    std::vector<const StreamGuard*> done;
    for (const auto& g : live) {
      if (g->CheckAt(now)) done.push_back(g.get());
    }
    lock.lock();
    guards_.erase(std::remove_if(guards_.begin(), guards_.end(),
                                 [&](const std::weak_ptr<StreamGuard>& w) {
                                   auto g = w.lock();
                                   return g == nullptr || std::find(done.begin(), done.end(),
                                                                    g.get()) != done.end();
                                 }),
                  guards_.end());
  }
}

std::chrono::milliseconds SecondsToMs(double s) {
  return std::chrono::milliseconds(std::max<long long>(1, std::llround(s * 1000.0)));
}

}  // namespace mapalign::server
