#include "server/map_service.h"

#include "proto/convert.h"

namespace mapalign::server {

grpc::ServerUnaryReactor* MapServiceImpl::LoadMap(grpc::CallbackServerContext* ctx,
                                                  const v1::LoadMapRequest* request,
                                                  v1::MapInfo* response) {
  RpcRecord rec(svc_, "LoadMap", svc_->RequestId(ctx));
  absl::Status s = svc_->maps->LoadFile(request->map_id(), request->path());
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
  for (const MapSnapshot& m : svc_->maps->List()) *response->add_maps() = MapInfoToProto(m);
  auto* reactor = ctx->DefaultReactor();
  reactor->Finish(wire::ToGrpcStatus(rec.Done(absl::OkStatus())));
  return reactor;
}

grpc::ServerUnaryReactor* MapServiceImpl::GetMapInfo(grpc::CallbackServerContext* ctx,
                                                     const v1::GetMapInfoRequest* request,
                                                     v1::MapInfo* response) {
  RpcRecord rec(svc_, "GetMapInfo", svc_->RequestId(ctx));
  auto snap = svc_->maps->Get(request->map_id());
  if (snap.ok()) *response = MapInfoToProto(*snap);
  auto* reactor = ctx->DefaultReactor();
  reactor->Finish(wire::ToGrpcStatus(rec.Done(snap.status())));
  return reactor;
}

}  // namespace mapalign::server
