// mapalign.v1.AlignmentService (callback API). Handlers: align.cc, localize.cc.
#pragma once

#include "mapalign/v1/mapalign.grpc.pb.h"
#include "server/service_context.h"

namespace mapalign::server {

/// A READY map, or why it cannot be aligned against (NOT_FOUND, FAILED_PRECONDITION).
absl::StatusOr<MapSnapshot> ReadyMap(const MapStore& maps, const std::string& id);

/// What one Align or Localize request runs with: the tuning (the map's preset and feature
/// parameters unless restated, the request's selection of hypotheses and estimator) and the
/// request proper (gravity, the prior in the index's recentred frame; wire::AlignRequestFromProto).
struct RequestedAlignment {
  AlignParams params;
  AlignRequest request;
};

/// The request's alignment. Errors: FAILED_PRECONDITION (PARAMS_MISMATCH) when the feature
/// parameters differ from the map's, or for grid_mode ONLY on a map indexed without the grid;
/// INVALID_ARGUMENT (BAD_PARAMS) for bad values.
absl::StatusOr<RequestedAlignment> RequestAlignment(const v1::AlignParams& p,
                                                    const MapSnapshot& map,
                                                    const ServerOptions& server);

class AlignmentServiceImpl final : public v1::AlignmentService::CallbackService {
 public:
  explicit AlignmentServiceImpl(ServiceContext* svc) : svc_(svc) {}

  grpc::ServerReadReactor<v1::AlignRequest>* Align(grpc::CallbackServerContext* ctx,
                                                   v1::AlignResponse* response) override;
  grpc::ServerBidiReactor<v1::LocalizeRequest, v1::LocalizeResponse>* Localize(
      grpc::CallbackServerContext* ctx) override;

 private:
  ServiceContext* svc_;
};

}  // namespace mapalign::server
