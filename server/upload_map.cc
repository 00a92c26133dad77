// MapService.UploadMap: a header, then point chunks; the map is indexed in the background.
#include <optional>

#include "absl/strings/str_cat.h"
#include "proto/convert.h"
#include "server/guarded_reader.h"
#include "server/map_service.h"

namespace mapalign::server {
namespace {

class UploadMapReactor final : public GuardedReadReactor<v1::UploadMapRequest, UploadMapReactor> {
 public:
  UploadMapReactor(ServiceContext* svc, grpc::CallbackServerContext* ctx, v1::MapInfo* response)
      : svc_(svc), response_(response), rec_(svc, "UploadMap", svc->RequestId(ctx)) {
    absl::Status s = svc_->Authorize(ctx, Role::kOperator);
    if (s.ok()) s = svc_->streams->TryAcquire(&stream_slot_);
    if (s.ok()) s = svc_->uploads->TryAcquire(&upload_slot_);
    if (!s.ok()) {
      FinishWith(s);
      return;
    }
    // The watchdog finishes a stream that stalls or takes too long; a pending read then
    // completes with ok = false and OnReadDone sees finished_.
    StartGuardedReads(svc_);
  }

 private:
  friend class GuardedReadReactor<v1::UploadMapRequest, UploadMapReactor>;

  absl::Status Handle() {
    if (request_.has_header()) {
      if (receiver_) return Malformed("a second header in one stream");
      map_id_ = request_.header().map_id();
      if (absl::Status s = MapStore::ValidateId(map_id_); !s.ok()) return s;
      if (svc_->maps->Get(map_id_).ok()) {
        return wire::WithReason(
            absl::AlreadyExistsError(absl::StrCat("map '", map_id_, "' exists already")),
            wire::reason::kMapExists, {{"map_id", map_id_}});
      }
      wire::StreamLimits limits;
      limits.max_points = svc_->options->max_map_points;
      limits.max_chunks = svc_->options->max_chunks;
      limits.max_abs_coordinate = svc_->options->max_abs_coordinate;
      limits.require_area = true;
      auto r = wire::PointStreamReceiver::Start(request_.header().cloud(), limits);
      if (!r.ok()) return r.status();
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
    guard_->Disarm();
    if (cancelled_) return FinishWith(absl::CancelledError("the client cancelled the upload"));
    if (!receiver_) return FinishWith(Malformed("an empty stream (no header)"));
    auto cloud = receiver_->Finish();
    if (!cloud.ok()) return FinishWith(cloud.status());
    absl::Status s = svc_->maps->AddCloud(map_id_, *cloud, "upload");
    if (s.ok()) {
      auto snap = svc_->maps->Get(map_id_);
      if (snap.ok()) *response_ = MapInfoToProto(*snap);
      s = snap.status();
    }
    FinishWith(s);
  }

  // The watchdog and the reactions may both want to finish: the first one does.
  void FinishWith(const absl::Status& s) {
    if (finished_.exchange(true)) return;
    stream_slot_.Reset();  // before the client sees the status: its next stream may start at once
    upload_slot_.Reset();
    Finish(wire::ToGrpcStatus(rec_.Done(s)));
  }

  ServiceContext* svc_;
  v1::MapInfo* response_;
  RpcRecord rec_;
  std::string map_id_;
  std::optional<wire::PointStreamReceiver> receiver_;
  Slots::Lease stream_slot_, upload_slot_;
};

}  // namespace

grpc::ServerReadReactor<v1::UploadMapRequest>* MapServiceImpl::UploadMap(
    grpc::CallbackServerContext* ctx, v1::MapInfo* response) {
  return new UploadMapReactor(svc_, ctx, response);
}

}  // namespace mapalign::server
