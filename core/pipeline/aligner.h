// Registration of a sub-map into a precomputed map (the paper's pipeline, Sec. III).
#pragma once

#include <cstddef>
#include <vector>

#include "absl/status/statusor.h"
#include "core/pipeline/hypotheses.h"
#include "core/pipeline/map_index.h"

namespace mapalign {

/// Counts that explain a result.
struct AlignDiagnostics {
  std::size_t submap_points = 0;   ///< finite input points
  std::size_t voxel_points = 0;    ///< after cleaning and the voxel filter
  std::size_t keypoints = 0;       ///< key-points or segments
  std::size_t descriptors = 0;
  std::size_t correspondences = 0;  ///< after the mutual / ratio filters
  std::size_t candidates = 0;       ///< estimator candidates refined and scored
};

/// Ranked distinct hypotheses (possibly none: "no confident answer") and time per stage.
struct AlignResult {
  std::vector<Hypothesis> hypotheses;
  StageTimings timings_ms;
  AlignDiagnostics diagnostics;
};

/// Registers `submap` (finite points, sub-map frame) into `map`. The options' feature parameters
/// must be those the index was built with. Errors: INVALID_ARGUMENT for an empty or degenerate
/// sub-map; FAILED_PRECONDITION when options and index disagree; whatever check_continue returns.
absl::StatusOr<AlignResult> Align(const MapIndex& map, const Cloud& submap,
                                  const AlignOptions& options);

}  // namespace mapalign
