#include "client/load/run.h"

#include <algorithm>
#include <memory>
#include <utility>

#include "core/eval/metrics.h"
#include "proto/wire.h"

namespace mapalign::load {
namespace {

using Clock = std::chrono::steady_clock;

// Shared judgement of an answer's best hypothesis against --truth (poses in the file's frame).
std::optional<bool> Judge(const google::protobuf::RepeatedPtrField<v1::Hypothesis>& hyps,
                          const Payload& pl, const RunOptions& o) {
  if (!o.truth) return std::nullopt;
  if (hyps.empty()) return false;
  auto T = wire::PoseFromProto(hyps[0].t_map_submap());
  if (!T.ok()) return false;
  const Eigen::Isometry3d in_file = *T * Eigen::Translation3d(-pl.offset);
  const PoseError e = ComputePoseError(in_file, *o.truth);
  return IsSuccess(e, o.tol_translation, o.tol_rotation_deg * M_PI / 180.0);
}

class AlignReactor final : public grpc::ClientWriteReactor<v1::AlignRequest> {
 public:
  AlignReactor(Controller* c, const Payload& pl, long long index) : c_(c), pl_(pl) {
    c->Prepare(&ctx_, index);
  }
  void Start() {
    c_->Register(&ctx_);
    t0_ = Clock::now();
    c_->stub()->async()->Align(&ctx_, &resp_, this);
    WriteNext();
    StartCall();
  }
  void OnWriteDone(bool ok) override {
    // Not ok: the server has already answered (e.g. RESOURCE_EXHAUSTED); OnDone brings the status.
    if (ok && next_ < pl_.align.size()) WriteNext();
  }
  void OnDone(const grpc::Status& s) override {
    Record r;
    r.method = Method::kAlign;
    r.code = s.error_code();
    r.latency_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0_).count();
    r.points = pl_.points;
    r.message = s.error_message();
    if (s.ok()) {
      r.hypotheses = resp_.hypotheses_size();
      r.correct = Judge(resp_.hypotheses(), pl_, c_->options());
      r.server_queue_ms = resp_.queue_ms();
      r.server_align_ms = resp_.timings_ms().total();
    }
    Controller* c = c_;
    c->Unregister(&ctx_);
    delete this;
    c->Finished(std::move(r));
  }

 private:
  void WriteNext() {
    const v1::AlignRequest* m = &pl_.align[next_++];
    if (next_ == pl_.align.size()) {
      StartWriteLast(m, grpc::WriteOptions());
    } else {
      StartWrite(m);
    }
  }
  Controller* c_;
  const Payload& pl_;
  grpc::ClientContext ctx_;
  v1::AlignResponse resp_;
  std::size_t next_ = 0;
  Clock::time_point t0_;
};

class LocalizeReactor final
    : public grpc::ClientBidiReactor<v1::LocalizeRequest, v1::LocalizeResponse> {
 public:
  LocalizeReactor(Controller* c, const Payload& pl, long long index) : c_(c), pl_(pl) {
    c->Prepare(&ctx_, index);
    const std::string id = absl::StrCat("load-", index);
    auto* st = start_.mutable_start();
    st->set_map_id(c->options().map_id);
    st->set_session_id(id);
    *st->mutable_params() = pl.params;
  }
  void Start() {
    c_->Register(&ctx_);
    t0_ = Clock::now();
    c_->stub()->async()->Localize(&ctx_, this);
    StartWrite(&start_);
    StartRead(&resp_);
    StartCall();
  }
  void OnWriteDone(bool ok) override {
    if (!ok) return;  // the server ended the session; OnDone brings the status
    if (next_ + 1 < pl_.scans.size()) {
      StartWrite(&pl_.scans[next_++]);
    } else if (next_ < pl_.scans.size()) {
      StartWriteLast(&pl_.scans[next_++], grpc::WriteOptions());
    }
  }
  void OnReadDone(bool ok) override {
    if (!ok) return;
    ++updates_;
    last_hypotheses_ = resp_.hypotheses_size();
    last_correct_ = Judge(resp_.hypotheses(), pl_, c_->options());
    last_align_ms_ = resp_.timings_ms().total();
    StartRead(&resp_);
  }
  void OnDone(const grpc::Status& s) override {
    Record r;
    r.method = Method::kLocalize;
    r.code = s.error_code();
    r.latency_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0_).count();
    r.points = pl_.points;
    r.message = s.error_message();
    r.updates = updates_;
    if (s.ok()) {
      r.hypotheses = last_hypotheses_;
      r.correct = updates_ > 0 ? last_correct_ : std::optional<bool>(false);
      if (!c_->options().truth) r.correct.reset();
      r.server_align_ms = last_align_ms_;
    }
    Controller* c = c_;
    c->Unregister(&ctx_);
    delete this;
    c->Finished(std::move(r));
  }

 private:
  Controller* c_;
  const Payload& pl_;
  grpc::ClientContext ctx_;
  v1::LocalizeRequest start_;
  v1::LocalizeResponse resp_;
  std::size_t next_ = 0;
  int updates_ = 0;
  int last_hypotheses_ = 0;
  std::optional<bool> last_correct_;
  double last_align_ms_ = -1.0;
  Clock::time_point t0_;
};

}  // namespace

std::optional<long long> Controller::TakeNextLocked() {
  if (stop_issuing_) return std::nullopt;
  if (o_.requests > 0 && issued_ >= o_.requests) {
    stop_issuing_ = true;
    stopped_by_ = "requests";
    return std::nullopt;
  }
  if (issued_ >= kMaxRequests) {
    stop_issuing_ = true;
    stopped_by_ = "request cap";
    return std::nullopt;
  }
  const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  if (o_.duration_s > 0 && elapsed >= o_.duration_s) {
    stop_issuing_ = true;
    stopped_by_ = "duration";
    return std::nullopt;
  }
  ++in_flight_;
  return issued_++;
}

void Controller::Launch(long long index) {
  // Deterministic interleave: call i is a Localize session when floor((i+1) p) > floor(i p).
  const double p = o_.localize_share;
  const bool localize = std::floor((index + 1) * p) > std::floor(index * p);
  const Payload& pl = payloads_[static_cast<std::size_t>(index) % payloads_.size()];
  if (localize) {
    (new LocalizeReactor(this, pl, index))->Start();
  } else {
    (new AlignReactor(this, pl, index))->Start();
  }
}

void Controller::Finished(Record r) {
  std::optional<long long> next;
  std::size_t done = 0;
  {
    std::lock_guard<std::mutex> lock(mu_);
    records_.push_back(std::move(r));
    done = records_.size();
    --in_flight_;
    next = TakeNextLocked();
    if (in_flight_ == 0) cv_.notify_all();
  }
  if (on_record_) on_record_(done);
  // Outside the lock: starting a call may run callbacks inline.
  if (next) Launch(*next);
}

void Controller::Run() {
  start_ = Clock::now();
  std::vector<long long> first;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (int i = 0; i < o_.concurrency; ++i) {
      auto n = TakeNextLocked();
      if (!n) break;
      first.push_back(*n);
    }
  }
  for (long long i : first) Launch(i);
  const auto hard_stop =
      start_ + std::chrono::microseconds(static_cast<long long>(o_.max_time_s * 1e6));
  const auto duration_end =
      start_ + std::chrono::microseconds(static_cast<long long>(o_.duration_s * 1e6));
  std::unique_lock<std::mutex> lock(mu_);
  bool cancelled = false;
  while (in_flight_ > 0) {
    // Wake at the end of --duration (to stop issuing) and at the hard stop (to cancel).
    auto wake = hard_stop;
    if (o_.duration_s > 0 && !stop_issuing_ && duration_end < wake) wake = duration_end;
    cv_.wait_until(lock, wake, [&] { return in_flight_ == 0; });
    if (in_flight_ == 0) break;
    const auto now = Clock::now();
    if (o_.duration_s > 0 && now >= duration_end && !stop_issuing_) {
      stop_issuing_ = true;
      stopped_by_ = "duration";
    }
    if (now >= hard_stop && !cancelled) {
      stop_issuing_ = true;
      stopped_by_ = "max-time";
      for (grpc::ClientContext* ctx : live_) ctx->TryCancel();
      cancelled = true;
    }
  }
  wall_s_ = std::chrono::duration<double>(Clock::now() - start_).count();
}

}  // namespace mapalign::load
