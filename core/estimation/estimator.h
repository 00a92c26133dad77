// One interface over the transformation estimators: correspondences in, candidate poses out.
// Each estimator keeps its own parameters (ransac.h, fgr.h, clique.h); the variant says which one
// runs, so that a new estimator is one more alternative and one more case in Estimate.
#pragma once

#include <string_view>
#include <variant>
#include <vector>

#include "absl/status/statusor.h"
#include "core/estimation/clique.h"
#include "core/estimation/correspondence.h"
#include "core/estimation/fgr.h"
#include "core/estimation/ransac.h"

namespace mapalign {

/// Transformation estimator.
enum class EstimatorKind {
  kRansac,  ///< 3-point RANSAC with pre-rejection (2-point, 4-DoF, when gravity is given)
  kFgr,     ///< Fast Global Registration (6-DoF always; gravity only pre-rotates the sub-map)
  kClique,  ///< compatibility graph + maximum clique + GNC-TLS (4-DoF when gravity is given)
};

/// The estimator's name on the command line and the wire: "ransac", "fgr" or "clique".
const char* EstimatorKindName(EstimatorKind kind);

/// The estimator named `name` (EstimatorKindName's names). Errors: INVALID_ARGUMENT naming the
/// accepted names.
absl::StatusOr<EstimatorKind> ParseEstimatorKind(std::string_view name);

/// The parameters of the estimator to run; which alternative is held says which estimator.
using EstimatorParams = std::variant<RansacParams, FgrParams, CliqueParams>;

/// The estimator that `params` runs.
EstimatorKind KindOf(const EstimatorParams& params);

/// What an estimator measured besides its candidates.
struct EstimatorStats {
  CliqueStats clique;  ///< the compatibility graph and its search (the clique estimator only)
};

/// Every estimator's answer, in one shape.
struct EstimateResult {
  /// Distinct candidate poses of the source in the target frame, best first (possibly none).
  std::vector<Candidate> candidates;
  /// The residual within which a correspondence supports a pose, as this estimator counts its
  /// inliers [m]; later stages count inliers of refined poses with it.
  double inlier_threshold = 0.0;
  EstimatorStats stats;
};

/// The inlier threshold `params` counts with [m] (EstimateResult::inlier_threshold): RANSAC's and
/// FGR's inlier_threshold, the clique estimator's inlier_threshold or, when that is 0, its
/// noise_bound.
double InlierThreshold(const EstimatorParams& params);

/// Runs the estimator of `params` on `pairs`. Fewer than 3 pairs: no candidates, without running
/// it. FGR's single answer is a candidate only when it has inliers. Errors: the estimator's own
/// (EstimateRansac, EstimateFgr, EstimateClique).
absl::StatusOr<EstimateResult> Estimate(const PointPairs& pairs, const EstimatorParams& params);

}  // namespace mapalign
