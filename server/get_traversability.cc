// FusionService.GetTraversability: the 2.5D traversability grid of the fused map (or a box of it),
// optionally rendered as PNG, computed on the fusion pool.
#include <octomap/OcTree.h>

#include "absl/strings/str_cat.h"
#include "core/fusion/render.h"
#include "core/fusion/traversability.h"
#include "proto/convert.h"
#include "proto/fusion_convert.h"
#include "server/fusion_service.h"

namespace mapalign::server {
namespace {

// A grid of this many cells is ~3.4 MB on the wire: under the 4 MiB a default gRPC client
// receives.
constexpr std::size_t kMaxCells = 200'000;
constexpr std::size_t kMaxResponseBytes = (4u << 20) - (64u << 10);

absl::Status Compute(const MapSnapshot& map, const v1::GetTraversabilityRequest& r,
                     const TraversabilityParams& params,
                     const std::optional<Eigen::AlignedBox3d>& box,
                     v1::GetTraversabilityResponse* out) {
  absl::StatusOr<TraversabilityGrid> grid = absl::InternalError("not computed");
  std::uint64_t version = 0;
  map.fused->Read([&](const FusedMapView& view) {
    grid = ComputeTraversability(view.tree, params, box);
    version = view.version;
  });
  if (!grid.ok()) return grid.status();
  grid->version = version;
  out->set_map_id(map.id);
  out->set_uid(map.fused->uid());
  wire::GridToProto(*grid, out);
  if (r.want_png()) {
    if (grid->width == 0) return absl::FailedPreconditionError("the fused map is empty");
    auto img = RenderTraversability(
        *grid, r.png_pixels_per_cell() == 0 ? 4 : static_cast<int>(r.png_pixels_per_cell()));
    if (!img.ok()) return img.status();
    auto png = EncodePng(*img);
    if (!png.ok()) return png.status();
    out->set_png(std::move(*png));
  }
  if (r.want_source_png()) {
    auto img = RenderSources(*map.fused, box);
    if (!img.ok()) return img.status();
    auto png = EncodePng(*img);
    if (!png.ok()) return png.status();
    out->set_source_png(std::move(*png));
  }
  if (out->ByteSizeLong() > kMaxResponseBytes) {
    return absl::InvalidArgumentError(absl::StrCat(
        "the answer would have ", out->ByteSizeLong(), " bytes, more than ", kMaxResponseBytes,
        ": ask for a bounding box, larger cells or fewer PNG pixels per cell"));
  }
  return absl::OkStatus();
}

}  // namespace

grpc::ServerUnaryReactor* FusionServiceImpl::GetTraversability(
    grpc::CallbackServerContext* ctx, const v1::GetTraversabilityRequest* request,
    v1::GetTraversabilityResponse* response) {
  auto rec = std::make_shared<RpcRecord>(svc_, "GetTraversability", svc_->RequestId(ctx));
  auto* reactor = ctx->DefaultReactor();
  auto fail = [&](const absl::Status& s) {
    reactor->Finish(wire::ToGrpcStatus(rec->Done(s)));
    return reactor;
  };
  if (absl::Status s = svc_->Authorize(ctx, Role::kRobot); !s.ok()) return fail(s);
  auto params = wire::TraversabilityParamsFromProto(request->params());
  if (!params.ok()) return fail(params.status());
  params->max_cells = kMaxCells;
  if (request->png_pixels_per_cell() > 64) {
    return fail(absl::InvalidArgumentError("png_pixels_per_cell must be 0..64"));
  }
  std::optional<Eigen::AlignedBox3d> box;
  if (request->has_bbox()) {
    auto b = wire::BoxFromProto(request->bbox());
    if (!b.ok()) return fail(b.status());
    box = *b;
  }
  auto map = FusedMapOf(*svc_->maps, *svc_->options, request->map_id());
  if (!map.ok()) return fail(map.status());
  auto status = std::make_shared<absl::Status>();
  const bool accepted = pool_.TrySubmit(
      [=, m = *map, p = *params] {
        if (ctx->IsCancelled()) {
          *status = absl::CancelledError("cancelled");
          return;
        }
        *status = Compute(m, *request, p, box, response);
      },
      [=] { reactor->Finish(wire::ToGrpcStatus(rec->Done(*status))); });
  if (!accepted)
    return fail(wire::BusyError("the fusion service is busy: retry later",
                                wire::reason::kFusionBusy, BusyRetryDelay(*svc_->options)));
  return reactor;
}

}  // namespace mapalign::server
