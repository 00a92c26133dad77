#include "server/fusion_service.h"

#include "absl/strings/str_cat.h"
#include "proto/errors.h"
#include "server/alignment_service.h"

namespace mapalign::server {

absl::StatusOr<MapSnapshot> FusedMapOf(const MapStore& maps, const ServerOptions& options,
                                       const std::string& id) {
  auto m = ReadyMap(maps, id);
  if (!m.ok()) return m.status();
  if (!WritesFusedMap(options, id)) return NotFusionOwner(options, id, "ask its owner");
  if (m->fused == nullptr) {
    return wire::WithReason(
        absl::FailedPreconditionError(absl::StrCat(
            "map '", id, "' has no fused map",
            m->fusion_error.empty() ? " (fusion is off)" : absl::StrCat(": ", m->fusion_error))),
        wire::reason::kNoFusedMap, {{"map_id", id}});
  }
  return m;
}

FusionServiceImpl::FusionServiceImpl(ServiceContext* svc) : svc_(svc), pool_(kWorkers, kMaxQueue) {}

FusionServiceImpl::~FusionServiceImpl() = default;

}  // namespace mapalign::server
