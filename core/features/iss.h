// ISS key-points: Zhong, "Intrinsic Shape Signatures", ICCV Workshops 2009 (PCL ISSKeypoint3D).
#pragma once

#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"

namespace mapalign {

/// ISS parameters; radii usually derive from the working voxel size (see pipeline/presets).
struct IssParams {
  double salient_radius = 0.6;  ///< scatter-matrix neighbourhood [m]
  double non_max_radius = 0.4;  ///< non-maximum suppression radius [m]
  double gamma_21 = 0.975;      ///< max ratio lambda2/lambda1
  double gamma_32 = 0.975;      ///< max ratio lambda3/lambda2
  int min_neighbors = 5;        ///< points needed in the salient neighbourhood
  int threads = 0;              ///< 0: all cores
};

/// Detects ISS key-points of `cloud` and returns their indices into `cloud` (sorted).
/// Errors: INVALID_ARGUMENT for an empty cloud or non-positive radii.
absl::StatusOr<std::vector<int>> DetectIssKeypoints(const CloudConstPtr& cloud,
                                                    const IssParams& params = {});

}  // namespace mapalign
