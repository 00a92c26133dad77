// Fast Global Registration: Zhou, Park, Koltun, "Fast Global Registration", ECCV 2016.
#pragma once

#include <cstdint>

#include "absl/status/statusor.h"
#include "core/estimation/correspondence.h"

namespace mapalign {

/// FGR parameters (names follow the paper, Sec. 3-4).
struct FgrParams {
  /// Tuple test (Sec. 3): three random correspondences are kept if all edge ratios exceed tau.
  bool tuple_test = true;
  double tuple_scale = 0.95;  ///< tau
  /// The test stops after max_tuples triples passed or 100 * pairs.size() triples were drawn, so
  /// at most 3 * max_tuples distinct correspondences survive and the cost is bounded either way.
  int max_tuples = 1000;
  /// Graduated non-convexity: mu starts at D^2, with D the diameter of the target points that
  /// passed the tuple test (bounded by their bounding-box diagonal), and is divided by
  /// division_factor every `annealing_period` iterations until it reaches
  /// max_correspondence_distance^2. Note that `iterations` also bounds the annealing: with the
  /// defaults (64, 4, 1.4) mu shrinks by 1.4^15 ~ 156, i.e. the kernel width by ~12.5, so the final
  /// width is only reached when D <= ~12.5 * max_correspondence_distance; raise `iterations` (or
  /// division_factor) to anneal further on large maps.
  double division_factor = 1.4;
  double max_correspondence_distance = 0.1;  ///< final scale of the Geman-McClure kernel [m]
  int iterations = 200;
  int annealing_period = 4;
  double inlier_threshold = 0.3;  ///< residual that counts an inlier in the returned Candidate [m]
  std::uint64_t seed = 42;
};

/// Estimates the transform mapping source onto target by minimising the scaled Geman-McClure
/// objective with Gauss-Newton on SE(3) and graduated non-convexity. Coordinates are centred and
/// scaled internally; the optimisation starts from "centroids aligned, no rotation". The returned
/// candidate carries the inliers among all pairs at inlier_threshold (it is not re-fitted on them).
/// pairs.weight is not used. Deterministic for a given seed. An empty pair set, mismatched sizes,
/// non-finite points or bad params give INVALID_ARGUMENT; fewer than 3 pairs surviving the tuple
/// test gives an identity candidate with 0 inliers.
absl::StatusOr<Candidate> EstimateFgr(const PointPairs& pairs, const FgrParams& params = {});

}  // namespace mapalign
