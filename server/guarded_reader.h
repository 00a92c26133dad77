// The read loop shared by the client-streaming RPCs (Align, UploadMap): every reaction runs under
// the stream watchdog's lock, an idle or overlong stream is finished by the watchdog, and the
// reactor deletes itself when gRPC is done with it.
#pragma once

#include <grpcpp/support/server_callback.h>

#include <atomic>
#include <memory>

#include "absl/status/status.h"
#include "server/service_context.h"
#include "server/stream_guard.h"

namespace mapalign::server {

/// Base of a ServerReadReactor<Request> (CRTP). Derived provides, callable from this base:
///   absl::Status Handle();                // one message in request_; an error finishes the call
///   void End();                           // the client closed its side (a read with ok = false)
///   void FinishWith(const absl::Status&); // answers once; sets finished_ first
template <typename Request, typename Derived>
class GuardedReadReactor : public grpc::ServerReadReactor<Request> {
 public:
  /// One message arrived (ok) or the stream ended (!ok); nothing happens after finished_.
  void OnReadDone(bool ok) override {
    auto lock = guard_->Lock();
    if (finished_) return;
    if (!ok) return self().End();
    guard_->Touch();
    absl::Status s = self().Handle();
    if (!s.ok()) return self().FinishWith(s);
    request_.Clear();
    this->StartRead(&request_);
  }
  /// The client cancelled; End() and the pipeline stages read cancelled_.
  void OnCancel() override { cancelled_ = true; }
  /// gRPC is done with the call: the watchdog is disarmed first, then the reactor is deleted.
  void OnDone() override {
    if (guard_) {
      auto lock = guard_->Lock();
      guard_->Disarm();
    }
    delete static_cast<Derived*>(this);
  }

 protected:
  /// Arms the watchdog with the server's idle and total stream limits and starts reading. A
  /// reactor that finished in its constructor (refused) must not call this.
  void StartGuardedReads(ServiceContext* svc) {
    guard_ = svc->watchdog->Watch(SecondsToMs(svc->options->idle_timeout_s),
                                  SecondsToMs(svc->options->max_stream_s),
                                  [this](const absl::Status& why) { self().FinishWith(why); });
    this->StartRead(&request_);
  }

  Request request_;
  std::atomic<bool> cancelled_{false};
  std::atomic<bool> finished_{false};
  std::shared_ptr<StreamGuard> guard_;

 private:
  Derived& self() { return static_cast<Derived&>(*this); }
};

}  // namespace mapalign::server
