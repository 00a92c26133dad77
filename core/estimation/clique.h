// Compatibility-graph estimation: pairwise length consistency, a maximum clique, then a robust
// (truncated least squares) solve.
//
// A rigid transform preserves distances, so two correct correspondences (s_i, t_i), (s_j, t_j)
// satisfy | |s_i - s_j| - |t_i - t_j| | <= 2 beta when each residual is at most beta (the noise
// bound). Correspondences are the vertices of a graph with an edge for every consistent pair; the
// inliers form a clique, outliers rarely do. The largest clique is taken as the inlier set (Yang,
// Shi, Carlone, "TEASER: Fast and Certifiable Point Cloud Registration", T-RO 2021, Sec. 5; the
// idea of scoring a correspondence by its consistent neighbours is from Chen et al., "SC2-PCR:
// A Second Order Spatial Compatibility for Efficient and Robust Point Cloud Registration",
// CVPR 2022), and the pose is solved on it by GNC-TLS (Yang, Antonante, Tzoumas, Carlone,
// "Graduated Non-Convexity for Robust Spatial Perception", RA-L 2020) with a weighted SVD, then
// re-fitted on every correspondence within the inlier threshold.
//
// Bounds (both deterministic, so the result does not depend on time or thread count):
// - At most max_correspondences vertices (default 6000): the best by pairs.weight (higher first;
//   the pipeline puts the descriptor similarity there), or an even stride when there are no
//   weights. The graph is a dense bit matrix, N^2 / 8 bytes (4.5 MB at 6000) built from N^2 / 2
//   length tests (18 M). 6000 holds the two candidates per descriptor that the pipeline feeds it
//   (AlignParams::clique_match_k) for sub-maps of up to ~15k voxels; at 3000 the cap cut true
//   pairs and outdoor successes fell. Measured (mapalign_pipeline_bench BM_Estimator, 95 %
//   outliers, 2 cores): 1.6 ms at 1000 pairs, 12 ms at 3000, 57 ms at 6000, 303 ms at 40000 (capped
//   to 6000, but 300 inliers make every greedy clique long); ~90 ms on a real 6000-pair sub-map.
//   Other memory is O(N) (greedy cliques keep only their sizes).
// - The exact branch and bound (greedy-colouring bound, Tomita-style, on the degeneracy order as in
//   PMC, Rossi et al. 2015) visits at most max_search_nodes nodes (default 200000) and spends at
//   most max_search_words word operations (default 2e8, ~0.1-0.3 s; a node costs about
//   2 x candidates x N / 64 of them). The second bound matters when cliques are large: a structured
//   synthetic site with a 434-pair clique spent 14.6 s in 200 000 nodes before it existed. When a
//   budget runs out the best clique found so far is used (it is at least the greedy one) and
//   CliqueStats::exact is false. In the synthetic runs (clique_test, the 95 %-outlier timings) the
//   greedy clique already met the colouring bound.
//
// Gravity-aware (yaw_only): both sides gravity-aligned (gravity = -z), the transform is a yaw and a
// translation. Consistency is then tested separately on the horizontal lengths and on the height
// differences (a yaw keeps both), which is stronger than the 3D length; both tests are widened by
// what a tilt up to max_tilt can change (height difference: D sin(tilt); horizontal length:
// |dz| sin(tilt) + D (1 - cos(tilt)), D the edge length) so that an IMU tilt error within max_tilt
// does not split the inlier clique. The solve is the 4-DoF weighted Procrustes (SolveYaw).
#pragma once

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "core/estimation/correspondence.h"

namespace mapalign {

/// Compatibility-graph estimator parameters.
struct CliqueParams {
  /// beta: bound on a correct correspondence's residual [m]. Pairs are consistent when their
  /// lengths differ by at most 2 beta; also the TLS threshold of the robust solve.
  double noise_bound = 0.2;
  /// Residual that counts an inlier in the returned candidates and their re-fit [m] (as RANSAC's);
  /// 0: noise_bound.
  double inlier_threshold = 0.3;
  int max_correspondences = 6000;          ///< vertex cap (see the header comment)
  std::int64_t max_search_nodes = 200000;  ///< branch-and-bound budget (see the header comment)
  /// ... and its work budget in 64-bit word operations (see the header comment).
  std::int64_t max_search_words = 200000000;
  /// Cliques smaller than this are not solved (3: the minimum that fixes a 6-DoF pose; 2 suffices
  /// for yaw_only, but 3 keeps a lone consistent pair from becoming a candidate).
  int min_clique = 3;
  int max_candidates = 8;             ///< distinct candidates returned, most inliers first
  double distinct_translation = 1.0;  ///< candidates closer than this [m] and ...
  double distinct_rotation = 0.0873;  ///< ... this [rad] are merged (the better one kept)
  bool yaw_only = false;              ///< 4-DoF: rotation about z only (gravity-aligned inputs)
  double max_tilt = 0.035;            ///< yaw_only: tolerated tilt between the frames [rad] (2 deg)
  int gnc_max_iterations = 100;       ///< GNC-TLS outer iterations
  double gnc_factor = 1.4;  ///< GNC-TLS: mu grows by this each iteration (the paper's 1.4)
  int threads = 0;          ///< graph construction; 0: all cores
};

/// What the estimator did (for diagnostics and the bounded-cost test).
struct CliqueStats {
  int vertices = 0;               ///< correspondences in the graph (after the cap)
  std::int64_t edges = 0;         ///< consistent pairs
  int degeneracy = 0;             ///< max core number (max clique size <= degeneracy + 1)
  int max_clique = 0;             ///< size of the largest clique found
  std::int64_t search_nodes = 0;  ///< branch-and-bound nodes visited
  bool exact = false;             ///< the search finished within the budget (clique is maximum)
};

/// Candidates and statistics of one EstimateClique call.
struct CliqueResult {
  std::vector<Candidate> candidates;  ///< best (most inliers) first; inlier indices into `pairs`
  CliqueStats stats;
};

/// Estimates up to max_candidates distinct transforms mapping source onto target from the largest
/// cliques of the compatibility graph (the maximum one first, then greedy cliques that share less
/// than half their members with a better one), each solved by GNC-TLS on its clique and re-fitted
/// on all pairs within inlier_threshold. Deterministic: the same input gives the same output for
/// any thread count. Fewer than min_clique pairs gives no candidate. Errors: INVALID_ARGUMENT for
/// mismatched sizes (source/target, or a non-empty weight), non-finite points or weights, or bad
/// params (noise_bound <= 0, negative inlier_threshold or max_tilt, max_correspondences < 3,
/// max_search_nodes or max_search_words < 0, min_clique < 2, max_candidates < 1, gnc_factor <= 1,
/// gnc_max_iterations < 1, negative distinct_* or threads).
absl::StatusOr<CliqueResult> EstimateClique(const PointPairs& pairs,
                                            const CliqueParams& params = {});

}  // namespace mapalign
