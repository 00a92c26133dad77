// RANSAC over putative correspondences with edge-length pre-rejection.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "core/estimation/correspondence.h"

namespace mapalign {

/// RANSAC parameters. Sampling is seeded per iteration (seed, iteration), so the result depends on
/// the seed only, not on the thread count or scheduling.
struct RansacParams {
  double inlier_threshold = 0.3;  ///< max residual |T*s - t| of an inlier [m]
  int max_iterations = 100000;    ///< upper bound of samples drawn
  double confidence = 0.9999;     ///< stop when the chance of a better model drops below 1 - this
  /// Pre-rejection (Buch et al. 2013): every edge length ratio of a 3-sample must exceed this.
  double edge_similarity = 0.9;
  double min_sample_edge = 0.0;       ///< reject samples with an edge shorter than this [m]
  int max_candidates = 8;             ///< distinct candidates returned, best first
  double distinct_translation = 1.0;  ///< candidates closer than this and ...
  double distinct_rotation = 0.0873;  ///< ... this [rad] are merged (kept: the better one)
  std::uint64_t seed = 42;
  int threads = 0;  ///< 0: all cores
  /// 4-DoF (gravity-aligned inputs, gravity = -z): yaw + translation from 2-point samples, which
  /// need w^2 instead of w^3 good draws. Pre-rejection then compares horizontal edge lengths
  /// (edge_similarity, min_sample_edge) and height differences (within 2 inlier_threshold plus
  /// edge length x sin(max_tilt)); re-fits stay 4-DoF (SolveYaw).
  bool yaw_only = false;
  double max_tilt = 0.035;  ///< yaw_only: tolerated tilt between the frames [rad] (2 deg)
};

/// Estimates up to max_candidates distinct transforms mapping source onto target, best
/// (most inliers) first, each re-fitted by least squares on its inliers (and re-counted).
/// Iterations run in batches (2048, doubling up to 16384); after each the iteration count for
/// `confidence` at the best inlier ratio w, log(1 - confidence) / log(1 - w^3), is updated and the
/// loop stops once it is reached (never beyond max_iterations). A bounded pool of distinct good
/// models is kept besides the best one; models closer than distinct_translation and
/// distinct_rotation are merged (more inliers kept, ties to the earlier iteration), before and
/// after the re-fit. pairs.weight is not used. Fewer than 3 pairs gives an empty list (also when
/// yaw_only). max_tilt must be in [0, pi/2).
/// Errors: INVALID_ARGUMENT for mismatched sizes (source/target, or a non-empty weight), non-finite
/// points, or bad params (inlier_threshold <= 0, max_iterations < 1, confidence or edge_similarity
/// outside [0, 1], max_candidates < 1, negative min_sample_edge, distinct_* or threads).
absl::StatusOr<std::vector<Candidate>> EstimateRansac(const PointPairs& pairs,
                                                      const RansacParams& params = {});

}  // namespace mapalign
