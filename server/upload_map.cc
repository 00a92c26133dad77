// MapService.UploadMap: a header, then point chunks; the map is indexed in the background.
#include <optional>

#include "absl/strings/str_cat.h"
#include "proto/convert.h"
#include "server/map_service.h"

namespace mapalign::server {
namespace {

class UploadMapReactor final : public grpc::ServerReadReactor<v1::UploadMapRequest> {
 public:
  UploadMapReactor(ServiceContext* svc, grpc::CallbackServerContext* ctx, v1::MapInfo* response)
      : svc_(svc), response_(response), rec_(svc, "UploadMap", svc->RequestId(ctx)) {
    StartRead(&request_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) return End();
    absl::Status s = Handle();
    if (!s.ok()) return FinishWith(s);
    request_.Clear();
    StartRead(&request_);
  }

  void OnCancel() override { cancelled_ = true; }
  void OnDone() override { delete this; }

 private:
  absl::Status Handle() {
    if (request_.has_header()) {
      if (receiver_) return absl::InvalidArgumentError("a second header in one stream");
      map_id_ = request_.header().map_id();
      if (absl::Status s = MapStore::ValidateId(map_id_); !s.ok()) return s;
      if (svc_->maps->Get(map_id_).ok()) {
        return absl::AlreadyExistsError(absl::StrCat("map '", map_id_, "' exists already"));
      }
      auto r = wire::PointStreamReceiver::Start(request_.header().cloud(),
                                                svc_->options->max_map_points);
      if (!r.ok()) return r.status();
      receiver_.emplace(std::move(*r));
      return absl::OkStatus();
    }
    if (!request_.has_chunk()) return absl::InvalidArgumentError("a message with no payload");
    if (!receiver_) return absl::InvalidArgumentError("the stream must start with a header");
    return receiver_->Add(request_.chunk().points());
  }

  void End() {
    if (cancelled_) return FinishWith(absl::CancelledError("the client cancelled the upload"));
    if (!receiver_) return FinishWith(absl::InvalidArgumentError("an empty stream (no header)"));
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

  void FinishWith(const absl::Status& s) { Finish(wire::ToGrpcStatus(rec_.Done(s))); }

  ServiceContext* svc_;
  v1::MapInfo* response_;
  RpcRecord rec_;
  v1::UploadMapRequest request_;
  std::string map_id_;
  std::optional<wire::PointStreamReceiver> receiver_;
  std::atomic<bool> cancelled_{false};
};

}  // namespace

grpc::ServerReadReactor<v1::UploadMapRequest>* MapServiceImpl::UploadMap(
    grpc::CallbackServerContext* ctx, v1::MapInfo* response) {
  return new UploadMapReactor(svc_, ctx, response);
}

}  // namespace mapalign::server
