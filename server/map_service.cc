#include "server/map_service.h"

#include <algorithm>
#include <filesystem>
#include <iterator>

#include "absl/strings/str_cat.h"
#include "proto/convert.h"

namespace mapalign::server {
namespace {

// With --map-root, a LoadMap path must resolve (symlinks and '..' included) inside the root.
absl::Status CheckUnderRoot(const std::string& root, const std::string& path) {
  if (root.empty()) return absl::OkStatus();
  std::error_code ec;
  const auto r = std::filesystem::weakly_canonical(root, ec);
  if (ec) return absl::InternalError(absl::StrCat("--map-root ", root, ": ", ec.message()));
  const auto p = std::filesystem::weakly_canonical(path, ec);
  if (ec) return absl::InvalidArgumentError(absl::StrCat("bad map path: ", path));
  auto [ri, pi] = std::mismatch(r.begin(), r.end(), p.begin(), p.end());
  // weakly_canonical may keep a trailing empty element for a root given with a trailing '/'.
  if (ri != r.end() && !(std::next(ri) == r.end() && ri->empty())) {
    return wire::WithReason(
        absl::PermissionDeniedError("the map path lies outside the server's map root"),
        wire::reason::kOutsideMapRoot);
  }
  return absl::OkStatus();
}

}  // namespace

grpc::ServerUnaryReactor* MapServiceImpl::LoadMap(grpc::CallbackServerContext* ctx,
                                                  const v1::LoadMapRequest* request,
                                                  v1::MapInfo* response) {
  RpcRecord rec(svc_, "LoadMap", svc_->RequestId(ctx));
  absl::Status s = svc_->Authorize(ctx, Role::kOperator);
  if (s.ok()) s = CheckUnderRoot(svc_->options->map_root, request->path());
  if (s.ok()) s = svc_->maps->LoadFile(request->map_id(), request->path());
  if (s.ok()) {
    auto snap = svc_->maps->Get(request->map_id());
    if (snap.ok()) *response = MapInfoToProto(*snap);
    s = snap.status();
  }
  auto* reactor = ctx->DefaultReactor();
  reactor->Finish(wire::ToGrpcStatus(rec.Done(s)));
  return reactor;
}

grpc::ServerUnaryReactor* MapServiceImpl::ListMaps(grpc::CallbackServerContext* ctx,
                                                   const v1::ListMapsRequest* /*request*/,
                                                   v1::ListMapsResponse* response) {
  RpcRecord rec(svc_, "ListMaps", svc_->RequestId(ctx));
  const absl::Status s = svc_->Authorize(ctx, Role::kRobot);
  if (s.ok()) {
    for (const MapSnapshot& m : svc_->maps->List()) *response->add_maps() = MapInfoToProto(m);
  }
  auto* reactor = ctx->DefaultReactor();
  reactor->Finish(wire::ToGrpcStatus(rec.Done(s)));
  return reactor;
}

grpc::ServerUnaryReactor* MapServiceImpl::GetMapInfo(grpc::CallbackServerContext* ctx,
                                                     const v1::GetMapInfoRequest* request,
                                                     v1::MapInfo* response) {
  RpcRecord rec(svc_, "GetMapInfo", svc_->RequestId(ctx));
  absl::Status s = svc_->Authorize(ctx, Role::kRobot);
  if (s.ok()) {
    auto snap = svc_->maps->Get(request->map_id());
    if (snap.ok()) *response = MapInfoToProto(*snap);
    s = snap.status();
  }
  auto* reactor = ctx->DefaultReactor();
  reactor->Finish(wire::ToGrpcStatus(rec.Done(s)));
  return reactor;
}

}  // namespace mapalign::server
