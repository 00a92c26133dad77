// mapalign-load's run: a controller keeps `concurrency` Align / Localize reactors (gRPC callback
// API) in flight on one channel; each reports one Record when it is done.
#pragma once

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <functional>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/load/flags.h"
#include "client/load/payload.h"
#include "mapalign/v1/mapalign.grpc.pb.h"

namespace mapalign::load {

/// What one call did.
struct Record {
  Method method = Method::kAlign;
  grpc::StatusCode code = grpc::StatusCode::OK;
  double latency_ms = 0.0;
  std::size_t points = 0;
  int hypotheses = 0;             // of the answer (last update for Localize)
  std::optional<bool> correct;    // best hypothesis within tolerance (with --truth)
  double server_queue_ms = -1.0;  // Align only
  double server_align_ms = -1.0;  // pipeline total on the server
  int updates = 0;                // Localize only
  std::string message;            // status message (first few kept)
};

/// Issues the calls and collects their records (thread-safe: reactors report from gRPC threads).
class Controller {
 public:
  Controller(const RunOptions& o, v1::AlignmentService::Stub* stub,
             const std::vector<Payload>& payloads)
      : o_(o), stub_(stub), payloads_(payloads) {}

  // Runs to completion (bounded by max_time); returns the records and wall time.
  void Run();
  // Called (from gRPC threads, outside the lock) with the number of calls completed so far.
  void set_on_record(std::function<void(std::size_t done)> f) { on_record_ = std::move(f); }

  const std::vector<Record>& records() const { return records_; }
  double wall_s() const { return wall_s_; }
  long long issued() const { return issued_; }
  const std::string& stopped_by() const { return stopped_by_; }

  // Called by reactors.
  void Register(grpc::ClientContext* ctx) {
    std::lock_guard<std::mutex> lock(mu_);
    live_.insert(ctx);
  }
  // A reactor's OnDone: Unregister(its context), delete itself, then Finished(its record). The
  // reactor (and its ClientContext) must be gone before Finished lets Run return, or the main
  // thread tears the channel down under a live context (a gRPC ref-count abort at exit); and it
  // must be out of live_ before deletion, which Run's hard stop walks to cancel calls.
  void Unregister(grpc::ClientContext* ctx) {
    std::lock_guard<std::mutex> lock(mu_);
    live_.erase(ctx);
  }
  void Finished(Record r);

  v1::AlignmentService::Stub* stub() { return stub_; }
  // Deadline and bearer token of one call.
  void Prepare(grpc::ClientContext* ctx, long long index) const {
    ctx->set_deadline(Deadline());
    ctx->AddMetadata("x-request-id", absl::StrCat("load-", index));
    if (!o_.connection.token.empty()) {
      ctx->AddMetadata("authorization", "Bearer " + o_.connection.token);
    }
  }
  const RunOptions& options() const { return o_; }
  std::chrono::system_clock::time_point Deadline() const {
    return std::chrono::system_clock::now() +
           std::chrono::microseconds(static_cast<long long>(o_.timeout_s * 1e6));
  }

 private:
  // Under mu_: the next call to start, or nullopt when the run has issued enough.
  std::optional<long long> TakeNextLocked();
  void Launch(long long index);

  const RunOptions& o_;
  v1::AlignmentService::Stub* stub_;
  const std::vector<Payload>& payloads_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::set<grpc::ClientContext*> live_;
  std::vector<Record> records_;
  long long issued_ = 0;
  int in_flight_ = 0;
  bool stop_issuing_ = false;
  std::string stopped_by_ = "requests";
  std::chrono::steady_clock::time_point start_;
  double wall_s_ = 0.0;
  std::function<void(std::size_t)> on_record_;
};

}  // namespace mapalign::load
