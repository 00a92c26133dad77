// AlignmentService.Align: a header, then point chunks; the registration runs on the worker pool and
// the reactor never blocks. Cancellation and the deadline are checked between pipeline stages.
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <optional>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/presets.h"
#include "proto/convert.h"
#include "server/alignment_service.h"
#include "server/guarded_reader.h"

namespace mapalign::server {
namespace {

using Clock = std::chrono::steady_clock;

// A cancellation this close to the deadline is the client's deadline (see check_continue).
constexpr std::chrono::milliseconds kDeadlineSlack{250};

double MsBetween(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

}  // namespace

absl::StatusOr<MapSnapshot> ReadyMap(const MapStore& maps, const std::string& id) {
  auto m = maps.Get(id);
  if (!m.ok()) return m.status();
  switch (m->state) {
    case MapState::kReady:
      return m;
    case MapState::kLoading:
      return wire::WithReason(
          absl::FailedPreconditionError(absl::StrFormat(
              "map '%s' is not ready: still loading (%.0f%%)", id, 100.0 * m->progress)),
          wire::reason::kMapNotReady, {{"map_id", id}, {"state", "LOADING"}});
    case MapState::kFailed:
      break;
  }
  return wire::WithReason(absl::FailedPreconditionError(absl::StrCat(
                              "map '", id, "' is not ready: it failed to load: ", m->error)),
                          wire::reason::kMapNotReady, {{"map_id", id}, {"state", "FAILED"}});
}

namespace {

// RequestAlignment without the default reason.
absl::StatusOr<RequestedAlignment> CheckedRequest(const v1::AlignParams& p, const MapSnapshot& map,
                                                  const ServerOptions& server) {
  PresetOverrides ov;
  if (p.voxel_size() < 0 || !std::isfinite(p.voxel_size())) {
    return absl::InvalidArgumentError("voxel_size must be > 0 (or 0: the map's)");
  }
  ov.voxel_size = p.voxel_size() > 0 ? p.voxel_size() : map.info.voxel_size;
  ov.descriptor_radius = map.info.descriptor_radius;
  ov.threads = server.threads;
  ov.seed = p.has_seed() ? p.seed() : 42;
  auto o = MakePreset(p.preset().empty() ? map.info.preset : p.preset(), ov);
  if (!o.ok()) return o.status();
  if (FeatureParamsKey(o->features) != map.info.params_key) {
    return wire::WithReason(
        absl::FailedPreconditionError(absl::StrFormat(
            "map '%s' is indexed with preset '%s' at voxel %.3f m; this request asks for other "
            "feature parameters (preset '%s', voxel %.3f m)",
            map.id, map.info.preset, map.info.voxel_size, o->preset, ov.voxel_size)),
        wire::reason::kParamsMismatch, {{"map_id", map.id}, {"preset", map.info.preset}});
  }
  if (p.max_hypotheses() < 0 || p.max_hypotheses() > 100) {
    return absl::InvalidArgumentError("max_hypotheses must be 0..100");
  }
  if (p.max_hypotheses() > 0) o->hypotheses.max_hypotheses = p.max_hypotheses();
  if (p.has_min_confidence()) {
    if (!(p.min_confidence() >= 0 && p.min_confidence() <= 1)) {
      return absl::InvalidArgumentError("min_confidence must be in [0,1]");
    }
    o->hypotheses.min_confidence = p.min_confidence();
  }
  if (auto kind = wire::EstimatorFromProto(p); !kind.ok()) {
    return kind.status();
  } else if (kind->has_value()) {
    o->estimator = **kind;
  }
  if (auto mode = wire::GridModeFromProto(p); !mode.ok()) {
    return mode.status();
  } else if (mode->has_value()) {
    o->crossview.mode = **mode;
  }
  if (o->crossview.mode == CrossViewMode::kOnly && map.index != nullptr &&
      map.index->bev() == nullptr) {
    return wire::WithReason(
        absl::FailedPreconditionError(absl::StrFormat(
            "grid_mode ONLY: map '%s' is indexed without the cross-view grid", map.id)),
        wire::reason::kParamsMismatch, {{"map_id", map.id}});
  }
  auto request = wire::AlignRequestFromProto(p, map.offset);
  if (!request.ok()) return request.status();
  return RequestedAlignment{std::move(*o), std::move(*request)};
}

}  // namespace

absl::StatusOr<RequestedAlignment> RequestAlignment(const v1::AlignParams& p,
                                                    const MapSnapshot& map,
                                                    const ServerOptions& server) {
  auto o = CheckedRequest(p, map, server);
  // Every refusal of the options is BAD_PARAMS unless it says otherwise (PARAMS_MISMATCH).
  if (!o.ok() && wire::ErrorReason(o.status()).empty()) {
    return wire::WithReason(o.status(), wire::reason::kBadParams);
  }
  return o;
}

namespace {

class AlignReactor final : public GuardedReadReactor<v1::AlignRequest, AlignReactor> {
 public:
  AlignReactor(ServiceContext* svc, grpc::CallbackServerContext* ctx, v1::AlignResponse* response)
      : svc_(svc), ctx_(ctx), response_(response), rec_(svc, "Align", svc->RequestId(ctx)) {
    absl::Status s = svc_->Authorize(ctx, Role::kRobot, &caller_);
    if (s.ok()) s = svc_->streams->TryAcquire(&slot_);
    if (!s.ok()) {
      FinishWith(s);
      return;
    }
    // The watchdog bounds the receive phase (idle and total); the alignment itself is bounded
    // by the client's deadline and the pool.
    StartGuardedReads(svc_);
  }

 private:
  friend class GuardedReadReactor<v1::AlignRequest, AlignReactor>;

  absl::Status Handle() {
    if (request_.has_header()) {
      if (receiver_) return Malformed("a second header in one stream");
      header_time_ = Clock::now();
      const auto& h = request_.header();
      if (!h.request_id().empty()) rec_.set_request_id(h.request_id().substr(0, 128));
      request_id_ = rec_.request_id();
      // Fail fast, before the points travel: the map must exist and be ready.
      auto map = ReadyMap(*svc_->maps, h.map_id());
      if (!map.ok()) return map.status();
      auto options = RequestAlignment(h.params(), *map, *svc_->options);
      if (!options.ok()) return options.status();
      // Admission before the points travel: with every worker busy and the queue full now, the
      // upload would only be refused at its end (TrySubmit there stays the authority).
      if (!svc_->pool->HasRoom()) return Busy();
      wire::StreamLimits limits;
      limits.max_points = svc_->options->max_points;
      limits.max_chunks = svc_->options->max_chunks;
      limits.max_abs_coordinate = svc_->options->max_abs_coordinate;
      limits.require_area = true;
      auto r = wire::PointStreamReceiver::Start(h.cloud(), limits);
      if (!r.ok()) return r.status();
      map_ = std::move(*map);
      align_ = std::move(*options);
      receiver_.emplace(std::move(*r));
      return absl::OkStatus();
    }
    if (!request_.has_chunk()) return Malformed("a message with no payload");
    if (!receiver_) return Malformed("the stream must start with a header");
    return receiver_->Add(request_.chunk().points());
  }

  static absl::Status Malformed(absl::string_view why) {
    return wire::WithReason(absl::InvalidArgumentError(why), wire::reason::kMalformedStream);
  }

  void End() {
    guard_->Disarm();  // receiving is over: from here the deadline and the pool bound the call
    if (cancelled_ || ctx_->IsCancelled()) {
      return FinishWith(absl::CancelledError("the client cancelled the request"));
    }
    if (!receiver_) return FinishWith(Malformed("an empty stream (no header)"));
    std::size_t dropped = 0;
    auto cloud = receiver_->Finish(&dropped);
    if (!cloud.ok()) return FinishWith(cloud.status());
    receive_ms_ = MsBetween(header_time_, Clock::now());
    submap_ = *cloud;
    dropped_ = dropped;
    const auto queued_at = Clock::now();
    const bool accepted = svc_->pool->TrySubmit([this, queued_at] { outcome_ = Run(queued_at); },
                                                [this] { FinishWith(outcome_); });
    svc_->metrics->SetQueueDepth(static_cast<double>(svc_->pool->queued()));
    if (!accepted) FinishWith(Busy());
  }

  // The refusal of a full pool (RESOURCE_EXHAUSTED, with the pool's size, QUEUE_FULL, RetryInfo).
  absl::Status Busy() const {
    return wire::BusyError(
        absl::StrFormat("the server is busy (%d workers, %d queued): retry later",
                        svc_->options->workers, svc_->options->max_queue),
        wire::reason::kQueueFull, BusyRetryDelay(*svc_->options));
  }

  // On a worker thread; the RPC is answered with the returned status once the worker is free.
  absl::Status Run(Clock::time_point queued_at) {
    const double queue_ms = MsBetween(queued_at, Clock::now());
    svc_->metrics->QueueWait("Align", queue_ms);
    svc_->metrics->SetQueueDepth(static_cast<double>(svc_->pool->queued()));
    if (svc_->hooks.before_align) svc_->hooks.before_align(map_.id);
    const auto deadline = ctx_->deadline();
    align_.request.check_continue = [this, deadline]() -> absl::Status {
      const auto now = std::chrono::system_clock::now();
      if (now > deadline) {
        return absl::DeadlineExceededError("the request's deadline passed during the alignment");
      }
      if (cancelled_ || ctx_->IsCancelled()) {
        // A client's own deadline timer usually fires a little before ours and arrives as a
        // cancellation: call that what it is.
        if (now + kDeadlineSlack > deadline) {
          return absl::DeadlineExceededError("the request's deadline passed during the alignment");
        }
        return absl::CancelledError("the request was cancelled during the alignment");
      }
      return absl::OkStatus();
    };
    auto result = mapalign::Align(*map_.index, *submap_, align_.params, align_.request);
    submap_.reset();
    if (!result.ok()) return result.status();
    // Poses in the map file's frame (it may have been recentred when read).
    for (Hypothesis& h : result->hypotheses) {
      h.T_map_submap = Eigen::Translation3d(map_.offset) * h.T_map_submap;
    }
    wire::ResultToProto(*result, response_);
    response_->set_preset(align_.params.preset);
    response_->set_map_id(map_.id);
    response_->set_request_id(request_id_);
    response_->set_queue_ms(queue_ms);
    response_->set_receive_ms(receive_ms_);
    svc_->metrics->AlignStages("Align", result->timings_ms);
    svc_->metrics->Answer("Align", result->hypotheses.empty()
                                       ? std::nullopt
                                       : std::optional<double>(result->hypotheses[0].confidence));
    spdlog::info(
        "rpc=Align request_id={} robot_id={} map_id={} points={} dropped_nonfinite={} "
        "hypotheses={} best_confidence={:.3f} queue_ms={:.1f} receive_ms={:.1f} align_ms={:.1f}",
        request_id_, caller_.robot_id, map_.id, result->diagnostics.submap_points, dropped_,
        result->hypotheses.size(),
        result->hypotheses.empty() ? 0.0 : result->hypotheses[0].confidence, queue_ms, receive_ms_,
        result->timings_ms.total);
    return absl::OkStatus();
  }

  // The watchdog, the reactions and the worker may each want to finish: the first one does.
  void FinishWith(const absl::Status& s) {
    if (finished_.exchange(true)) return;
    slot_.Reset();  // before the client sees the status, so it may open its next stream at once
    Finish(wire::ToGrpcStatus(rec_.Done(s)));
  }

  ServiceContext* svc_;
  grpc::CallbackServerContext* ctx_;
  v1::AlignResponse* response_;
  RpcRecord rec_;
  std::string request_id_ = rec_.request_id();
  MapSnapshot map_;
  RequestedAlignment align_;  // the request's tuning and what it gives
  std::optional<wire::PointStreamReceiver> receiver_;
  CloudPtr submap_;
  std::size_t dropped_ = 0;
  Clock::time_point header_time_ = Clock::now();
  double receive_ms_ = 0.0;
  absl::Status outcome_;
  Caller caller_;
  Slots::Lease slot_;
};

}  // namespace

grpc::ServerReadReactor<v1::AlignRequest>* AlignmentServiceImpl::Align(
    grpc::CallbackServerContext* ctx, v1::AlignResponse* response) {
  return new AlignReactor(svc_, ctx, response);
}

}  // namespace mapalign::server
