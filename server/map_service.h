// mapalign.v1.MapService (callback API). Handlers: map_service.cc (unary), upload_map.cc (stream).
#pragma once

#include "mapalign/v1/mapalign.grpc.pb.h"
#include "server/service_context.h"

namespace mapalign::server {

class MapServiceImpl final : public v1::MapService::CallbackService {
 public:
  explicit MapServiceImpl(ServiceContext* svc) : svc_(svc) {}

  grpc::ServerUnaryReactor* LoadMap(grpc::CallbackServerContext* ctx,
                                    const v1::LoadMapRequest* request,
                                    v1::MapInfo* response) override;
  grpc::ServerReadReactor<v1::UploadMapRequest>* UploadMap(grpc::CallbackServerContext* ctx,
                                                           v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* ListMaps(grpc::CallbackServerContext* ctx,
                                     const v1::ListMapsRequest* request,
                                     v1::ListMapsResponse* response) override;
  grpc::ServerUnaryReactor* GetMapInfo(grpc::CallbackServerContext* ctx,
                                       const v1::GetMapInfoRequest* request,
                                       v1::MapInfo* response) override;

 private:
  ServiceContext* svc_;
};

}  // namespace mapalign::server
