#include "core/types/alignment.h"

#include <cmath>

namespace mapalign {

absl::Status ValidateAlignRequest(const AlignRequest& request) {
  if (request.submap_gravity) {
    const Eigen::Vector3d& g = *request.submap_gravity;
    if (!g.allFinite() || !(g.norm() > 1e-9)) {
      return absl::InvalidArgumentError("gravity must be a finite, non-zero vector");
    }
  }
  if (request.prior) {
    if (!request.prior->position.allFinite()) {
      return absl::InvalidArgumentError("position prior: non-finite position");
    }
    if (!(request.prior->radius > 0.0) || !std::isfinite(request.prior->radius)) {
      return absl::InvalidArgumentError("position prior: radius must be finite and > 0");
    }
  }
  for (const Eigen::Vector3f& v : request.submap_viewpoints) {
    if (!v.allFinite()) return absl::InvalidArgumentError("a sub-map viewpoint is not finite");
  }
  return absl::OkStatus();
}

absl::Status CheckAlignRequest(const AlignRequest& request) {
  if (request.check_continue) {
    if (absl::Status s = request.check_continue(); !s.ok()) return s;
  }
  if (request.deadline && std::chrono::steady_clock::now() > *request.deadline) {
    return absl::DeadlineExceededError("the alignment's deadline passed");
  }
  return absl::OkStatus();
}

}  // namespace mapalign
