// FusionService.GetOctoMap: the fused map (or a box of it) as an OctoMap .bt file in chunks, after
// a header with its version. A client whose known version is current gets the header alone.
#include <spdlog/spdlog.h>

#include <memory>

#include "absl/strings/str_cat.h"
#include "proto/convert.h"
#include "proto/fusion_convert.h"
#include "server/fusion_service.h"

namespace mapalign::server {
namespace {

constexpr std::size_t kDefaultChunkBytes = 64 * 1024;
constexpr std::size_t kMinChunkBytes = 1024;
constexpr std::size_t kMaxChunkBytes = 1024 * 1024;

class GetOctoMapReactor final : public grpc::ServerWriteReactor<v1::GetOctoMapResponse> {
 public:
  GetOctoMapReactor(ServiceContext* svc, WorkerPool* pool, grpc::CallbackServerContext* ctx,
                    const v1::GetOctoMapRequest& request)
      : ctx_(ctx), rec_(svc, "GetOctoMap", svc->RequestId(ctx)) {
    absl::Status s = Prepare(svc, request);
    if (!s.ok()) {
      Done(s);
      return;
    }
    const std::uint64_t version = map_.fused->version();
    if (request.has_known_version() && request.known_version() == version &&
        (request.known_uid() == 0 || request.known_uid() == map_.fused->uid())) {
      // The short answer: no serialisation at all.
      v1::OctoMapHeader* h = header_.mutable_header();
      h->set_map_id(map_.id);
      h->set_version(version);
      h->set_uid(map_.fused->uid());
      h->set_up_to_date(true);
      h->set_resolution(map_.fused->params().resolution);
      SetOffset(h);
      StartWrite(&header_);
      return;
    }
    const bool accepted = pool->TrySubmit([this] { Serialize(); },
                                          [this] {
                                            if (error_.ok()) {
                                              StartWrite(&header_);
                                            } else {
                                              Done(error_);
                                            }
                                          });
    if (!accepted) {
      Done(wire::BusyError("the fusion service is busy: retry later", wire::reason::kFusionBusy,
                           BusyRetryDelay(*svc->options)));
    }
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      Done(absl::CancelledError("the client went away"));
      return;
    }
    if (sent_ >= blob_.bytes.size()) {
      spdlog::debug("rpc=GetOctoMap request_id={} map_id={} bytes={} chunks={}", rec_.request_id(),
                    map_.id, blob_.bytes.size(), chunks_);
      Done(absl::OkStatus());
      return;
    }
    const std::size_t n = std::min(chunk_bytes_, blob_.bytes.size() - sent_);
    chunk_.set_chunk(blob_.bytes.substr(sent_, n));
    sent_ += n;
    ++chunks_;
    StartWrite(&chunk_);
  }

  void OnDone() override { delete this; }

 private:
  absl::Status Prepare(ServiceContext* svc, const v1::GetOctoMapRequest& r) {
    if (absl::Status s = svc->Authorize(ctx_, Role::kRobot); !s.ok()) return s;
    if (r.chunk_bytes() != 0 &&
        (r.chunk_bytes() < kMinChunkBytes || r.chunk_bytes() > kMaxChunkBytes)) {
      return absl::InvalidArgumentError(
          absl::StrCat("chunk_bytes must be 0 or ", kMinChunkBytes, "..", kMaxChunkBytes));
    }
    chunk_bytes_ = r.chunk_bytes() == 0 ? kDefaultChunkBytes : r.chunk_bytes();
    if (r.has_bbox()) {
      auto box = wire::BoxFromProto(r.bbox());
      if (!box.ok()) return box.status();
      box_ = *box;
    }
    auto map = FusedMapOf(*svc->maps, *svc->options, r.map_id());
    if (!map.ok()) return map.status();
    map_ = std::move(*map);
    return absl::OkStatus();
  }

  // On the fusion pool; the pool's `then` writes the header or finishes with error_.
  void Serialize() {
    if (ctx_->IsCancelled()) {
      error_ = absl::CancelledError("cancelled");
      return;
    }
    auto blob = map_.fused->SerializeBt(box_);
    if (!blob.ok()) {
      error_ = blob.status();
      return;
    }
    blob_ = std::move(*blob);
    v1::OctoMapHeader* h = header_.mutable_header();
    h->set_map_id(map_.id);
    h->set_version(blob_.version);
    h->set_uid(blob_.uid);
    h->set_up_to_date(false);
    h->set_resolution(map_.fused->params().resolution);
    h->set_total_bytes(blob_.bytes.size());
    h->set_checksum_fnv1a64(wire::Fnv1a64(blob_.bytes));
    h->set_leaf_nodes(blob_.leaf_nodes);
    if (!blob_.box.isEmpty()) wire::BoxToProto(blob_.box, h->mutable_bbox());
    h->set_robot_voxels(blob_.robot_voxels);
    SetOffset(h);
  }

  void SetOffset(v1::OctoMapHeader* h) const {
    h->set_offset_x(map_.offset.x());
    h->set_offset_y(map_.offset.y());
    h->set_offset_z(map_.offset.z());
  }

  void Done(const absl::Status& s) { Finish(wire::ToGrpcStatus(rec_.Done(s))); }

  grpc::CallbackServerContext* ctx_;
  RpcRecord rec_;
  MapSnapshot map_;
  std::optional<Eigen::AlignedBox3d> box_;
  std::size_t chunk_bytes_ = kDefaultChunkBytes;
  BtBlob blob_;
  absl::Status error_;
  v1::GetOctoMapResponse header_, chunk_;
  std::size_t sent_ = 0, chunks_ = 0;
};

}  // namespace

grpc::ServerWriteReactor<v1::GetOctoMapResponse>* FusionServiceImpl::GetOctoMap(
    grpc::CallbackServerContext* ctx, const v1::GetOctoMapRequest* request) {
  return new GetOctoMapReactor(svc_, &pool_, ctx, *request);
}

}  // namespace mapalign::server
