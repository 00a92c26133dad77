// mapalign.v1.FusionService (callback API): the fused OctoMap and its traversability. Handlers:
// get_octomap.cc, watch_octomap.cc, get_traversability.cc. Serialisation and grid computation run
// on the service's own small bounded pool, never on gRPC's threads and never queued behind
// alignments.
#pragma once

#include <atomic>

#include "mapalign/v1/mapalign.grpc.pb.h"
#include "server/service_context.h"
#include "server/worker_pool.h"

namespace mapalign::server {

/// A READY map that has a fused map this replica writes. Errors: NOT_FOUND (unknown map),
/// FAILED_PRECONDITION (map LOADING or FAILED, no fused map: fusion off or failed, or another
/// replica owns it: --fusion-maps).
absl::StatusOr<MapSnapshot> FusedMapOf(const MapStore& maps, const ServerOptions& options,
                                       const std::string& id);

class FusionServiceImpl final : public v1::FusionService::CallbackService {
 public:
  static constexpr int kWorkers = 1;      ///< threads serialising maps and computing grids
  static constexpr int kMaxQueue = 16;    ///< requests waiting for them; more: RESOURCE_EXHAUSTED
  static constexpr int kMaxWatches = 64;  ///< WatchOctoMap streams at once

  explicit FusionServiceImpl(ServiceContext* svc);
  ~FusionServiceImpl() override;

  grpc::ServerWriteReactor<v1::GetOctoMapResponse>* GetOctoMap(
      grpc::CallbackServerContext* ctx, const v1::GetOctoMapRequest* request) override;
  grpc::ServerWriteReactor<v1::OctoMapUpdate>* WatchOctoMap(
      grpc::CallbackServerContext* ctx, const v1::WatchOctoMapRequest* request) override;
  grpc::ServerUnaryReactor* GetTraversability(grpc::CallbackServerContext* ctx,
                                              const v1::GetTraversabilityRequest* request,
                                              v1::GetTraversabilityResponse* response) override;

 private:
  ServiceContext* svc_;
  WorkerPool pool_;
  std::atomic<int> watches_{0};
};

}  // namespace mapalign::server
