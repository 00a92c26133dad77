// The stages of one registration, in the order Align (aligner.h) runs them:
//
//   PrepareSubmap -> MatchSubmap -> Estimate (core/estimation/estimator.h) -> SearchGrid
//     -> SelectForRefinement -> RefineAndScore -> RankHypotheses (hypotheses.h) -> AddCovariances
//
// Each is a free function of its inputs and a params struct, and returns its result with what it
// measured, so that a stage can be run and tested alone. Align only wires them together, checks
// for cancellation between them and fills AlignResult.
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <functional>
#include <optional>
#include <vector>

#include "absl/status/statusor.h"
#include "core/crossview/bev.h"
#include "core/estimation/estimator.h"
#include "core/pipeline/extract.h"
#include "core/pipeline/hypotheses.h"
#include "core/pipeline/map_index.h"
#include "core/pipeline/options.h"

namespace mapalign {

// --- PrepareSubmap --------------------------------------------------------------------------

/// How the sub-map is prepared.
struct PrepareParams {
  /// The map index's feature parameters (the sub-map's normals always point to its viewpoints).
  FeatureParams features;
  /// The descriptors are computed on a cloud voxelised this coarse [m]; 0: features.voxel_size
  /// (AlignParams::submap_descriptor_voxel).
  double descriptor_voxel = 0.0;
  bool descriptors = true;  ///< key-points and descriptors; false: the geometry alone
  /// Gravity in the sub-map frame (any length > 0): the sub-map is rotated so that it is -z.
  std::optional<Eigen::Vector3d> gravity;
  std::vector<Eigen::Vector3f> viewpoints;       ///< sensor positions, sub-map frame [m]
  std::function<absl::Status()> check_continue;  ///< called between feature stages
};

/// The sub-map, ready to be matched, searched and scored. Everything is in the aligned frame: the
/// sub-map frame rotated by R_aligned_submap.
struct PreparedSubmap {
  /// The gravity pre-rotation (identity without PrepareParams::gravity).
  Eigen::Matrix3d R_aligned_submap = Eigen::Matrix3d::Identity();
  bool gravity_aligned = false;
  /// Key-points and descriptors (empty without PrepareParams::descriptors).
  SideFeatures features;
  /// Cleaned and voxelised at features.voxel_size: what ICP and the scores work on.
  CloudPtr geometry;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();  ///< of geometry [m]
  std::vector<Eigen::Vector3d> viewpoints;             ///< PrepareParams::viewpoints, rotated [m]
  StageTimings timings;  ///< preprocessing, keypoints, descriptors [ms]
};

/// The rotation that turns `gravity` (sub-map frame, non-zero) into -z, leaving yaw arbitrary but
/// fixed (the shortest rotation). Errors: INVALID_ARGUMENT for zero length or non-finite values.
absl::StatusOr<Eigen::Matrix3d> GravityAlignment(const Eigen::Vector3d& gravity);

/// A copy of `cloud` with its points rotated by `rotation` (about the origin).
CloudPtr RotatePoints(const Cloud& cloud, const Eigen::Matrix3d& rotation);

/// Rotates `submap` to gravity (when given), extracts its features and its geometry. Errors:
/// INVALID_ARGUMENT for an empty or too small sub-map or a bad gravity; check_continue's status.
absl::StatusOr<PreparedSubmap> PrepareSubmap(const Cloud& submap, const PrepareParams& params);

// --- MatchSubmap ----------------------------------------------------------------------------

/// How sub-map descriptors are matched to the map's.
struct MatchStageParams {
  MatchParams matching;
  /// Only map descriptors in the prior's region are matched (AlignRequest::prior).
  std::optional<PositionPrior> prior;
  int prior_candidates = 4;  ///< AlignParams::prior_candidates
  /// Weight each pair 1 / (1 + descriptor distance): the clique estimator's vertex cap keeps the
  /// most similar first.
  bool weights = false;
};

/// The matched key-point positions, and what matching saw.
struct MatchStageResult {
  PointPairs pairs;                       ///< source: the sub-map (aligned frame), target: the map
  std::size_t prior_map_descriptors = 0;  ///< map descriptors inside the prior's region
  double ms = 0.0;                        ///< time taken [ms]
};

/// True when map point `p` lies in the prior's region: xy distance to prior.position <= radius.
bool InPriorRegion(const PositionPrior& prior, const Eigen::Vector3d& p);

/// Matches `submap`'s descriptors to the map index's (MatchDescriptors, or MatchInRegion with a
/// prior). No descriptors on either side: no pairs. Errors: INVALID_ARGUMENT for descriptor kinds
/// that differ.
absl::StatusOr<MatchStageResult> MatchSubmap(const MapIndex& map, const DescriptorSet& submap,
                                             const MatchStageParams& params);

// --- SearchGrid -----------------------------------------------------------------------------

/// How the cross-view search runs.
struct GridSearchParams {
  CrossViewParams crossview;
  /// The prepared sub-map is already gravity-aligned (PrepareParams::gravity): no estimate.
  bool gravity_given = false;
  /// Threads of the gravity estimate and the search where their own params say 0 (0: all cores).
  int threads = 0;
};

/// The cross-view search's candidates as poses of the prepared sub-map's frame in the map, and
/// what scores a pose on the grid later.
struct GridSearch {
  /// One searched orientation: the sub-map prepared in a gravity-aligned frame.
  struct Frame {
    BevSubmap sub;
    Eigen::Isometry3d T_aligned_geometry = Eigen::Isometry3d::Identity();
  };
  std::vector<Eigen::Isometry3d> poses;  ///< best first, the frames' candidates in turn
  std::vector<double> scores;            ///< each pose's BevCandidate::score
  std::vector<Frame> frames;
  bool gravity_estimated = false;  ///< gravity was estimated from the sub-map ...
  double gravity_tilt = 0.0;       ///< ... tilted this far from its frame's +z [rad]
  std::size_t found = 0;           ///< candidates the search found over all frames
  BevSearchStats stats;

  /// The best grid score of pose `T_map_geometry` over the searched frames (0 without a search).
  double Score(const MapIndex& map, const Eigen::Isometry3d& T_map_geometry) const;
};

/// The larger side of the xy bounding box of `cloud`'s finite points rotated by R [m]; 0 for none.
/// What kAuto compares with CrossViewParams::min_extent.
double XyExtent(const Cloud& cloud, const Eigen::Matrix3f& R = Eigen::Matrix3f::Identity());

/// Searches the map's grid for `sub` (its geometry) over (x, y, yaw), in one or two
/// gravity-aligned frames (given gravity; or estimated, from walls and ground and from the ground
/// alone when they disagree). No candidates when the map has no grid, the sub-map is too narrow
/// (kAuto), or it shows no ground to estimate gravity from. Errors: those of the search.
absl::StatusOr<GridSearch> SearchGrid(const MapIndex& map, const PreparedSubmap& sub,
                                      const GridSearchParams& params);

// --- SelectForRefinement, RefineAndScore, AddCovariances --------------------------------------

/// The sub-map's thinnings that refinement and scoring work on.
struct Probes {
  CloudPtr prescore;    ///< 500 points: the pre-scores
  CloudPtr score;       ///< 2000 points: the confidence features and the covariance
  CloudPtr icp;         ///< ICP's narrow pass (AlignParams::icp_points)
  CloudPtr icp_coarse;  ///< ICP's wide pass (AlignParams::icp_coarse_points)
};

/// Even thinnings of `geometry`; icp_points / icp_coarse_points <= 0: all points. Probes of one
/// size share one cloud.
Probes MakeProbes(const Cloud& geometry, int icp_points, int icp_coarse_points);

/// The estimator's candidates worth refining, best first: pre-scored by overlap on the small
/// probe times inliers, at most params.refine_candidates, and none below
/// params.refine_min_prescore times the best (the margin term is squared, so they cannot end up
/// confident).
std::vector<Eigen::Isometry3d> SelectForRefinement(const MapIndex& map, const Probes& probes,
                                                   const std::vector<Candidate>& candidates,
                                                   const HypothesisParams& params);

/// How candidates are refined and scored.
struct RefineParams {
  bool refine = true;  ///< ICP; false: candidates are scored where they are
  IcpParams icp;       ///< icp.threads 0: `threads`
  HypothesisParams hypotheses;
  /// icp_distance_cells (the grid candidates' first pass), refine_candidates (how many of them
  /// get the narrow pass), trust_cells and trust_rotation (how far ICP may move them).
  CrossViewParams crossview;
  int threads = 0;  ///< 0: all cores
};

/// What RefineAndScore scores against, besides the map.
struct RefineInputs {
  const PreparedSubmap& submap;
  const Probes& probes;
  const PointPairs& pairs;  ///< the estimator's correspondences (inliers are counted on them)
  double inlier_threshold;  ///< EstimateResult::inlier_threshold [m]
  const GridSearch& grid;   ///< grid scores (an empty search scores 0)
};

/// Counts of one refinement.
struct RefineStats {
  std::size_t candidates = 0;            ///< refined and scored
  std::size_t duplicate_candidates = 0;  ///< dropped: converged onto a better pre-scored one
  std::size_t grid_refined = 0;          ///< grid candidates given to the refinement
};

/// Refined, scored candidates (unranked) and how many.
struct RefineResult {
  std::vector<ScoredCandidate> scored;
  RefineStats stats;
};

/// Refines `descriptor_poses` (SelectForRefinement) and `grid_poses` by ICP on the map's surface
/// and scores them. A grid candidate first gets a point-to-point pass at icp_distance_cells cells
/// and the wide pass, then a 3-D pre-score keeps the best crossview.refine_candidates; ICP may not
/// move it beyond the trust region (its grid pose is kept). With two ICP passes, a candidate that
/// converges onto a better pre-scored one is dropped. Errors: ICP's.
absl::StatusOr<RefineResult> RefineAndScore(const MapIndex& map, const RefineInputs& inputs,
                                            const std::vector<Eigen::Isometry3d>& descriptor_poses,
                                            const std::vector<Eigen::Isometry3d>& grid_poses,
                                            const RefineParams& params);

/// Fills each hypothesis's covariance from `probe` at its pose (PoseCovarianceParams with
/// max_distance). A hypothesis whose information matrix is degenerate keeps has_covariance false.
/// Errors: other than FAILED_PRECONDITION, the covariance's.
absl::Status AddCovariances(const MapIndex& map, const Cloud& probe, double max_distance,
                            std::vector<Hypothesis>* hypotheses);

/// Whether poses a and b put the sub-map in one place: `point` (its centroid) moved at most
/// max_translation [m] and the rotation between them at most max_rotation [rad].
bool SamePlacement(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b,
                   const Eigen::Vector3d& point, double max_translation, double max_rotation);

// --- From AlignParams ----------------------------------------------------------------------

/// The estimator's params of `options` (its kind; yaw_only: the 4-DoF search, when the request
/// gives gravity).
EstimatorParams EstimatorParamsFor(const AlignParams& options, bool yaw_only);

}  // namespace mapalign
