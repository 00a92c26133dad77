// AlignmentService.Localize: a robot session. Scans are accumulated in the odometry frame into a
// bounded sub-map; whenever no alignment of this session is running and new scans arrived, one is
// queued on the worker pool, and its result streams back as T_map_odom. The reactor never blocks.
// Each alignment is folded into the session's belief (HypothesisTracker): the hypotheses streamed
// back are the session's placements with their accumulated probabilities, not one alignment's.
// While the best is confident (>= --fusion-min-confidence), the session's scans are inserted into
// the map's fused OctoMap in the map frame, from their sensor origins, on the worker.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <deque>
#include <mutex>
#include <optional>

#include "absl/strings/str_cat.h"
#include "core/cloud/filters.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/hypothesis_tracker.h"
#include "proto/convert.h"
#include "server/alignment_service.h"

namespace mapalign::server {
namespace {

constexpr std::size_t kDefaultSubmapPoints = 200000;

class LocalizeReactor final
    : public grpc::ServerBidiReactor<v1::LocalizeRequest, v1::LocalizeResponse> {
 public:
  LocalizeReactor(ServiceContext* svc, grpc::CallbackServerContext* ctx)
      : svc_(svc), ctx_(ctx), rec_(svc, "Localize", svc->RequestId(ctx)) {
    absl::Status s = svc_->Authorize(ctx, Role::kRobot, &caller_);
    if (s.ok()) s = svc_->sessions->TryAcquire(&slot_);
    if (!s.ok()) {
      finished_ = true;
      Finish(wire::ToGrpcStatus(rec_.Done(s)));
      return;
    }
    svc_->metrics->LocalizeSessions(+1);  // -1 where the slot is given back (Step)
    guard_ = svc_->watchdog->Watch(SecondsToMs(svc_->options->idle_timeout_s),
                                   SecondsToMs(svc_->options->max_session_s),
                                   [this](const absl::Status& why) { Expire(why); });
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    auto guard_lock = guard_->Lock();  // lock order: the guard's, then mu_
    std::unique_lock<std::recursive_mutex> lock(mu_);
    if (finished_) return;  // the watchdog ended the session; this is the pending read
    guard_->Touch();
    if (!ok) {
      reading_done_ = true;
      guard_->Disarm();  // the client half-closed: what is left is bounded by the pool
    } else if (absl::Status s = Handle(); !s.ok()) {
      error_ = s;
      reading_done_ = true;  // stop reading; finish once nothing is in flight
    } else {
      request_.Clear();
      StartRead(&request_);
    }
    Advance(lock);
  }

  void OnWriteDone(bool ok) override {
    std::unique_lock<std::recursive_mutex> lock(mu_);
    writing_ = false;
    if (!ok && error_.ok()) error_ = absl::CancelledError("the client went away");
    Advance(lock);
  }

  void OnCancel() override { cancelled_ = true; }
  void OnDone() override {
    if (guard_) {
      auto lock = guard_->Lock();
      guard_->Disarm();
    }
    delete this;
  }

 private:
  // On the watchdog thread (guard lock held): the client was idle or the session too long. No
  // new alignment starts; the session finishes once the running one and the writes are done.
  void Expire(const absl::Status& why) {
    std::unique_lock<std::recursive_mutex> lock(mu_);
    if (finished_) return;
    if (error_.ok()) error_ = why;
    expired_ = true;
    Advance(lock);
  }

  absl::Status Handle() {
    if (request_.has_start()) {
      if (started_) return Malformed("a second start in one session");
      const auto& st = request_.start();
      auto map = ReadyMap(*svc_->maps, st.map_id());
      if (!map.ok()) return map.status();
      if (!WritesFusedMap(*svc_->options, st.map_id())) {
        // A robot on the wrong replica must find out, not silently stop feeding the fused map.
        return NotFusionOwner(*svc_->options, st.map_id(), "run Localize at its owner");
      }
      auto options = RequestAlignment(st.params(), *map, *svc_->options);
      if (!options.ok()) return options.status();
      map_ = std::move(*map);
      align_ = std::move(*options);
      // The tracker weighs every distinct hypothesis; the request's cut and count apply to what
      // is streamed back.
      report_min_confidence_ = align_.params.hypotheses.min_confidence;
      report_max_hypotheses_ = align_.params.hypotheses.max_hypotheses;
      align_.params.hypotheses.min_confidence = 0.0;
      align_.params.hypotheses.max_hypotheses = 64;
      align_.request.check_continue = [this]() -> absl::Status {
        if (cancelled_ || ctx_->IsCancelled()) return absl::CancelledError("the session ended");
        return absl::OkStatus();
      };
      max_points_ = st.max_submap_points() > 0
                        ? std::min<std::size_t>(st.max_submap_points(), svc_->options->max_points)
                        : std::min(kDefaultSubmapPoints, svc_->options->max_points);
      if (!st.session_id().empty()) rec_.set_request_id(st.session_id().substr(0, 128));
      submap_ = std::make_shared<Cloud>();
      started_ = true;
      return absl::OkStatus();
    }
    if (!request_.has_scan()) return Malformed("a message with no payload");
    if (!started_) return Malformed("the session must begin with a start");
    const auto& scan = request_.scan();
    if (scans_ > 0 && scan.seq() <= last_seq_) {
      return Malformed(absl::StrCat("scan seq ", scan.seq(), " after ", last_seq_,
                                    ": sequence numbers must increase"));
    }
    auto T = wire::PoseFromProto(scan.t_odom_scan());
    if (!T.ok()) return wire::WithReason(T.status(), wire::reason::kMalformedStream);
    wire::StreamLimits limits;
    limits.max_points = svc_->options->max_points;
    limits.max_abs_coordinate = svc_->options->max_abs_coordinate;
    auto rx = wire::PointStreamReceiver::Start(scan.cloud(), limits);
    if (!rx.ok()) return rx.status();
    if (absl::Status s = rx->Add(scan.points()); !s.ok()) return s;
    auto cloud = rx->Finish();
    if (!cloud.ok()) return cloud.status();
    if (map_.fused != nullptr && WritesFusedMap(*svc_->options, map_.id)) {
      // Kept in the scan frame with its pose until an alignment accepts the session; bounded like
      // the sub-map (oldest first).
      unfused_.push_back(PendingScan{*T, *cloud});
      unfused_points_ += (*cloud)->size();
      while (unfused_points_ > max_points_ && unfused_.size() > 1) {
        unfused_points_ -= unfused_.front().cloud->size();
        unfused_.pop_front();
      }
    }
    untracked_points_ += (*cloud)->size();
    const Eigen::Affine3f Tf = T->cast<float>();
    for (const PointT& p : **cloud) {
      PointT q;
      q.getVector3fMap() = Tf * p.getVector3fMap();
      submap_->push_back(q);
    }
    if (submap_->size() > max_points_) {
      auto down = VoxelDownsample(*submap_, map_.info.voxel_size);
      if (down.ok()) submap_ = *down;
      if (submap_->size() > max_points_) {
        // Still too many: the oldest points go (they come first).
        submap_->erase(submap_->begin(), submap_->begin() + (submap_->size() - max_points_));
      }
    }
    submap_->width = static_cast<std::uint32_t>(submap_->size());
    submap_->height = 1;
    last_seq_ = scan.seq();
    ++scans_;
    pending_ = true;
    return absl::OkStatus();
  }

  static absl::Status Malformed(absl::string_view why) {
    return wire::WithReason(absl::InvalidArgumentError(why), wire::reason::kMalformedStream);
  }

  // Steps under the lock, then finishes (if it is time) without it: OnDone deletes this.
  void Advance(std::unique_lock<std::recursive_mutex>& lock) {
    std::optional<grpc::Status> finish = Step();
    lock.unlock();
    if (finish) Finish(*finish);
  }

  // Under mu_: starts what can start (an alignment, a write); the final status when all is done.
  std::optional<grpc::Status> Step() {
    if (finished_) return std::nullopt;
    if (error_.ok() && !aligning_ && started_ && pending_) {
      auto snapshot = std::make_shared<const Cloud>(*submap_);
      const std::uint64_t seq = last_seq_;
      const std::size_t fresh = untracked_points_;
      aligning_ = true;
      pending_ = false;
      const auto queued_at = std::chrono::steady_clock::now();
      const bool accepted = svc_->pool->TrySubmit(
          [this, snapshot, seq, fresh, queued_at] { Run(snapshot, seq, fresh, queued_at); },
          [this] { AfterRun(); });
      svc_->metrics->SetQueueDepth(static_cast<double>(svc_->pool->queued()));
      if (!accepted) {
        aligning_ = false;
        pending_ = true;
        // Busy: try again on the next scan; at the end of the session there is no next scan.
        if (reading_done_) {
          error_ = wire::BusyError("the server is busy: retry the session later",
                                   wire::reason::kQueueFull, BusyRetryDelay(*svc_->options));
        }
      }
    }
    if (!writing_ && !outbox_.empty()) {
      writing_ = true;
      current_ = std::move(outbox_.front());
      outbox_.pop_front();
      StartWrite(&current_);
      return std::nullopt;
    }
    const bool idle = !aligning_ && !writing_ && outbox_.empty();
    const bool nothing_left = !error_.ok() || !pending_ || !started_;
    if ((reading_done_ || expired_) && idle && nothing_left) {
      finished_ = true;
      slot_.Reset();  // before the client sees the status: its next session may start at once
      svc_->metrics->LocalizeSessions(-1);
      absl::Status s = error_;
      if (s.ok() && !started_) s = Malformed("an empty session (no start)");
      if (s.ok() && (cancelled_ || ctx_->IsCancelled())) s = absl::CancelledError("cancelled");
      spdlog::info("rpc=Localize request_id={} robot_id={} map_id={} scans={} alignments={}",
                   rec_.request_id(), caller_.robot_id, map_.id, scans_, alignments_);
      return wire::ToGrpcStatus(rec_.Done(s));
    }
    return std::nullopt;
  }

  // On a worker.
  // `fresh`: points received since the last alignment that reached the tracker (the sub-map is
  // capped, so its size alone does not say what is new).
  // `queued_at`: when it was handed to the pool.
  void Run(const std::shared_ptr<const Cloud>& submap, std::uint64_t seq, std::size_t fresh,
           std::chrono::steady_clock::time_point queued_at) {
    svc_->metrics->QueueWait("Localize", std::chrono::duration<double, std::milli>(
                                             std::chrono::steady_clock::now() - queued_at)
                                             .count());
    svc_->metrics->SetQueueDepth(static_cast<double>(svc_->pool->queued()));
    auto result = mapalign::Align(*map_.index, *submap, align_.params, align_.request);
    std::unique_lock<std::recursive_mutex> lock(mu_);
    ++alignments_;
    if (!result.ok()) {
      // A sub-map still too small or featureless is not an error of the session: wait for more.
      if (result.status().code() != absl::StatusCode::kInvalidArgument && error_.ok()) {
        error_ = result.status();
      }
      return;
    }
    svc_->metrics->AlignStages("Localize", result->timings_ms);
    v1::LocalizeResponse r;
    r.set_seq(seq);
    r.set_submap_points(submap->size());
    r.set_scans(scans_);
    // The sub-map is in the odometry frame: each hypothesis is a T_map_odom.
    tracker_.Update(result->hypotheses,
                    submap->empty() ? 1.0
                                    : std::min(1.0, static_cast<double>(fresh) /
                                                        static_cast<double>(submap->size())));
    untracked_points_ -= std::min(untracked_points_, fresh);
    result->hypotheses.clear();
    for (const TrackedHypothesis& t : tracker_.Belief()) {
      if (t.probability < report_min_confidence_ ||
          result->hypotheses.size() >= static_cast<std::size_t>(report_max_hypotheses_)) {
        break;
      }
      Hypothesis h = t.latest;
      h.T_map_submap = t.T_map_odom;
      h.confidence = t.probability;
      h.settled = t.stable;
      result->hypotheses.push_back(h);
    }
    svc_->metrics->Answer("Localize",
                          result->hypotheses.empty()
                              ? std::nullopt
                              : std::optional<double>(result->hypotheses[0].confidence));
    std::optional<Eigen::Isometry3d> fuse_T;  // T_map_odom in the index's (recentred) frame
    if (map_.fused != nullptr && WritesFusedMap(*svc_->options, map_.id) &&
        !result->hypotheses.empty() &&
        result->hypotheses[0].confidence >= svc_->options->fusion_min_confidence) {
      fuse_T = result->hypotheses[0].T_map_submap;
    }
    for (Hypothesis& h : result->hypotheses) {
      h.T_map_submap = Eigen::Translation3d(map_.offset) * h.T_map_submap;
    }
    v1::AlignResponse tmp;
    wire::ResultToProto(*result, &tmp);
    *r.mutable_hypotheses() = std::move(*tmp.mutable_hypotheses());
    *r.mutable_timings_ms() = tmp.timings_ms();
    outbox_.push_back(std::move(r));
    if (fuse_T) FuseScans(lock, *fuse_T);
  }

  // On a worker, mu_ held on entry and on return: inserts the scans not fused yet with the accepted
  // T_map_odom. mu_ is released meanwhile (tens of ms a scan): reads go on; no other alignment of
  // this session starts (aligning_), and the answer is written after, so a client that sees the
  // stream end also sees its scans in the fused map.
  void FuseScans(std::unique_lock<std::recursive_mutex>& lock,
                 const Eigen::Isometry3d& T_map_odom) {
    std::deque<PendingScan> scans;
    scans.swap(unfused_);
    unfused_points_ = 0;
    lock.unlock();
    const auto t0 = std::chrono::steady_clock::now();
    std::size_t fused = 0, points = 0;
    std::uint64_t version = 0;
    absl::Status first;
    for (const PendingScan& scan : scans) {
      auto u = map_.fused->InsertScan(*scan.cloud, T_map_odom * scan.T_odom_scan);
      if (u.ok()) {
        ++fused;
        points += u->points;
        version = u->version;
      } else if (first.ok()) {
        first = u.status();
      }
    }
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    lock.lock();
    fused_scans_ += fused;
    if (!first.ok()) {
      spdlog::warn("rpc=Localize request_id={} map_id={} fusion skipped a scan: {}",
                   rec_.request_id(), map_.id, std::string(first.message()));
    }
    spdlog::debug(
        "rpc=Localize request_id={} map_id={} fused_scans={} (session {}) points={} version={} "
        "ms={:.1f}",
        rec_.request_id(), map_.id, fused, fused_scans_, points, version, ms);
  }

  void AfterRun() {
    std::unique_lock<std::recursive_mutex> lock(mu_);
    aligning_ = false;
    Advance(lock);
  }

  ServiceContext* svc_;
  grpc::CallbackServerContext* ctx_;
  RpcRecord rec_;
  // Reactions and the worker's completion may run on different threads: one (recursive, since a
  // reaction may in principle run inline from StartWrite) mutex guards everything below.
  std::recursive_mutex mu_;
  v1::LocalizeRequest request_;
  v1::LocalizeResponse current_;
  std::deque<v1::LocalizeResponse> outbox_;
  MapSnapshot map_;
  RequestedAlignment align_;          // the request's tuning and what it gives
  HypothesisTracker tracker_;         ///< the session's belief over placements
  std::size_t untracked_points_ = 0;  ///< points received since the tracker's last update
  double report_min_confidence_ = 0.3;
  int report_max_hypotheses_ = 5;
  std::size_t max_points_ = kDefaultSubmapPoints;
  CloudPtr submap_;
  bool started_ = false, reading_done_ = false, aligning_ = false, writing_ = false;
  bool finished_ = false;
  bool expired_ = false;  ///< the watchdog ended the session (idle or too long)
  bool pending_ = false;  ///< scans arrived since the last alignment was queued
  std::uint64_t last_seq_ = 0, scans_ = 0, alignments_ = 0;
  absl::Status error_;
  std::atomic<bool> cancelled_{false};
  Caller caller_;
  Slots::Lease slot_;
  std::shared_ptr<StreamGuard> guard_;
  struct PendingScan {
    Eigen::Isometry3d T_odom_scan;
    CloudConstPtr cloud;  ///< scan frame
  };
  std::deque<PendingScan> unfused_;  ///< scans not yet in the fused map
  std::size_t unfused_points_ = 0;
  std::uint64_t fused_scans_ = 0;
};

}  // namespace

grpc::ServerBidiReactor<v1::LocalizeRequest, v1::LocalizeResponse>* AlignmentServiceImpl::Localize(
    grpc::CallbackServerContext* ctx) {
  return new LocalizeReactor(svc_, ctx);
}

}  // namespace mapalign::server
