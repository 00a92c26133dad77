// Options of the registration pipeline: one struct per stage, filled by a named preset.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "core/cloud/filters.h"
#include "core/crossview/bev.h"
#include "core/crossview/gravity.h"
#include "core/descriptors/descriptor_set.h"
#include "core/estimation/estimator.h"
#include "core/features/iss.h"
#include "core/features/segmentation.h"
#include "core/matching/matcher.h"
#include "core/refine/icp.h"
#include "core/types/alignment.h"

namespace mapalign {

/// Where descriptors are anchored.
enum class KeypointMethod {
  kIss,       ///< ISS key-points (the paper's local features)
  kVoxel,     ///< every point of the voxelised cloud (dense, as Open3D's tutorial does)
  kSegments,  ///< Euclidean segments (the paper's "seg" configurations)
};

/// Everything that determines the features of one side; map and sub-map use the same values, and a
/// MapIndex is valid only for the FeatureParams it was built with.
struct FeatureParams {
  double voxel_size = 0.1;  ///< working voxel size [m]; other radii derive from it in presets
  bool remove_outliers = true;
  OutlierParams outliers;
  NormalParams normals;
  /// Normal signs on the map side (MapIndex::Build); the sub-map side always points toward its
  /// viewpoints (AlignRequest::submap_viewpoints, else its origin). kUp suits a UAV survey.
  NormalOrientation map_normals = NormalOrientation::kViewpoint;
  bool remove_ground = false;  ///< remove the dominant RANSAC plane before key-points
  GroundParams ground;
  KeypointMethod keypoints = KeypointMethod::kIss;
  IssParams iss;
  SegmentationParams segmentation;
  DescriptorKind descriptor = DescriptorKind::kFpfh;
  DescriptorParams descriptor_params;
};

/// Features of the confidence model, in the order of HypothesisParams::confidence_weights: 1,
/// fitness, agreement, structure, plane_fitness (Hypothesis), rmse / overlap_distance (capped at
/// 1), and above_top's excess over the request's cleanest placement (RankStats). How the sub-map
/// lies on the map, not which search found the pose, its grid score (there is no grid for a small
/// sub-map) or its descriptor inliers (on repeated structure the mutual check gives one of two
/// identical places all of them).
inline constexpr int kConfidenceFeatures = 7;

/// How candidates become ranked hypotheses and how confident they are (RankHypotheses in
/// core/pipeline/hypotheses.h; the README's "Confidence").
struct HypothesisParams {
  int max_hypotheses = 5;            ///< at most this many returned
  int refine_candidates = 3;         ///< best pre-scored estimator candidates refined by ICP
  double refine_min_prescore = 0.3;  ///< ... if their pre-score is at least this share of the best
  /// Hypotheses whose probability is below this are dropped ([0,1]; docs/evaluation.md,
  /// "Calibration").
  double min_confidence = 0.3;
  int min_inliers = 6;  ///< fewer supporting correspondences: not a hypothesis
  /// Hypotheses closer than this and ... [m]
  double merge_translation = 3.0;
  /// ... this [rad] are one answer: the success radius (3 m / 5 deg), so that two hypotheses
  /// that are both right do not split one answer's probability between them.
  double merge_rotation = 0.0873;
  double overlap_distance = 0.2;  ///< a sub-map point within this of the map overlaps [m]
  /// "Near the map" is within near_factor x overlap_distance (Hypothesis::agreement).
  double near_factor = 2.5;
  /// A sub-map point this far above the map's top surface is in space the aerial sensor saw empty
  /// (Hypothesis::above_top) [m]: the aerial map's vertical noise and a refined pose's error.
  double above_top_margin = 1.0;
  /// Weights of the logit of a hypothesis (features: kConfidenceFeatures), against 0 for "none
  /// of these". Fitted by `python3 scripts/fit_confidence.py docs/results/calibration --cpp` on
  /// the simulated sites' runs only (camera-made and airborne LiDAR maps, in two stages: the
  /// script says why); tested on other seeds, the airborne tile and its photogrammetry-like map
  /// (docs/evaluation.md, "Calibration").
  std::array<double, kConfidenceFeatures> confidence_weights = {
      -21.4417, 9.1088, 17.3617, 11.6660, 6.8493, -19.0910, -42.7193};
};

/// When the bird's-eye-view search (core/crossview/bev.h) adds candidates.
enum class CrossViewMode {
  kOff,   ///< never; the map index holds no grid
  kAuto,  ///< when the index has a grid and the sub-map spans at least min_extent
  kOnly,  ///< always, and the descriptor stages are skipped (faster; needs a gravity-aligned map)
};

/// The cross-view search: both clouds as gravity-aligned grids of height above terrain, searched
/// exhaustively over (x, y, yaw) by FFT correlation; its candidates are verified and refined in 3-D
/// with the descriptors' candidates and ranked with them. The map is gravity-aligned (+z up, as a
/// UAV map is); the sub-map's gravity is AlignRequest::submap_gravity or estimated (gravity).
struct CrossViewParams {
  CrossViewMode mode = CrossViewMode::kAuto;
  /// Map side (MapIndex::Build): grid cell [m]; 0: ChooseBevCell from the map's point density.
  double cell = 0.0;
  BevGridParams grid;
  /// Map side: sub-map points farther than this from the sub-map's centre (xy) are not used [m].
  double max_submap_radius = 60.0;
  /// Sub-maps narrower than this (the larger side of their xy bounding box) are not searched in
  /// kAuto [m]: a grid of a few cells carries no pattern.
  double min_extent = 20.0;
  BevSearchParams search;
  GravityParams gravity;
  /// The search's best this-many candidates get ICP's first pass (point-to-point at
  /// icp_distance_cells grid cells, which pulls in the grid's quantisation; on the small pre-score
  /// probe) and a 3-D pre-score; the best wide_candidates of them by that score get ICP's wide
  /// pass and the pre-score again; the best refine_candidates of those get the narrow pass. In the
  /// Autzen tile's suburb of similar houses the grid score ranked the right pose 9th and 21st, the
  /// 3-D score after the first pass first (docs/eval/crossview-probe/). Measured: wider first
  /// passes (4 cells, then halved) let ground-dominated sub-maps slide off on the Autzen runs.
  int prescore_candidates = 48;
  /// At least refine_candidates. Half of the 48: on the cross-view evaluation's 110 grid-alone
  /// registrations the same successes as the wide pass for all 48, and no answer turned between
  /// right and wrong (docs/benchmarks.md, "Per request, the wide pass for the best half").
  int wide_candidates = 24;
  int refine_candidates = 8;
  double icp_distance_cells = 2.0;
  /// ICP may move a grid candidate at most this many cells (at the sub-map's centroid) and this far
  /// in rotation [rad] from the grid's pose; a pass that goes farther is undone (the grid's pose is
  /// kept).
  double trust_cells = 3.0;
  double trust_rotation = 6.0 * M_PI / 180.0;
  /// kAuto: the descriptors' candidates are refined and ranked alone first. When their best has at
  /// least this probability, ICP goes only to the search's rival_candidates best candidates at
  /// another placement (the sub-map's centroid more than trust_cells cells away, or its yaw more
  /// than twice trust_rotation off): what could rival the answer is a second copy of the site,
  /// among the search's best peaks; the other candidates would cost seconds of ICP, on pairs the
  /// descriptors solve (same-sensor scans, dense sites), to lose. Above 1: every candidate.
  double confident_probability = 0.9;
  int rival_candidates = 4;
  /// kAuto: a map whose MapIndexInfo::vertical_share is under this was seen from above (airborne
  /// LiDAR, drone photogrammetry: roofs, crowns and ground, walls only where obliques saw them),
  /// and a sub-map the search takes (min_extent across or more) that shows more than view_contrast
  /// times the map's vertical share (VerticalShare: a ground robot's view, with the walls and
  /// trunks such a map shows little of) skips the descriptor stages, as in kOnly: its descriptors
  /// have little to match there. A sub-map seen from above too (another flight's crop), and a
  /// request with a position prior (only the descriptors' matching reads it), keep them. Maps seen
  /// from above measured 0.003-0.12, maps made on the ground 0.26-0.58 (docs/evaluation.md, "Maps
  /// seen from above"); 0: never.
  double top_down_vertical_share = 0.2;
  double view_contrast = 2.0;  ///< a ground view shows more than this times the map's share
  /// VerticalShare of the sub-map on at most this many normals (an even subset).
  int view_normals = 2000;
};

/// The tuning of a registration: every stage's parameters, filled by a preset (MakePreset). What a
/// request adds (gravity, prior, cancellation, deadline) is an AlignRequest (core/types).
struct AlignParams {
  std::string preset = "default";
  FeatureParams features;
  /// The sub-map's descriptors are computed on a cloud voxelised this coarse [m] (normal radius
  /// scaled alike); 0: features.voxel_size. A speed/recall trade: at 1.5 voxels the sub-map's
  /// features cost ~1/3, but 6 of 10 synthetic cross-modal sites registered instead of 9 of 10, so
  /// it is off by default. ICP and scoring keep the sub-map at features.voxel_size.
  double submap_descriptor_voxel = 0.0;
  MatchParams matching;
  EstimatorKind estimator = EstimatorKind::kRansac;
  RansacParams ransac;
  FgrParams fgr;
  CliqueParams clique;
  /// With estimator kClique, each sub-map descriptor keeps its this-many nearest map descriptors
  /// (at least matching.k; each pair still passes the mutual check against the target's as many
  /// nearest sub-map descriptors). The compatibility graph tolerates the extra outliers that a
  /// second candidate brings; RANSAC does not. It gains true pairs whose counterpart is only the
  /// second-nearest map descriptor (docs/evaluation.md measures it; clique.max_correspondences
  /// leaves room for the doubled pairs). 1..16.
  int clique_match_k = 2;
  /// With a prior, each sub-map descriptor's prior_candidates nearest map descriptors are fetched
  /// and the nearest inside the region is kept (then the mutual check); a descriptor whose
  /// candidates all lie outside gets no match. 1: plain matching, then dropping outside targets.
  /// Lowe's ratio test (MatchParams::ratio) is not applied when a prior is given.
  int prior_candidates = 4;
  bool refine = true;
  IcpParams icp;
  /// Sub-map points (an even thinning) ICP refines each candidate on; the confidence is always
  /// scored on 2000. Measured (docs/evaluation.md): 1000 halves refinement (-105 to -125 ms a
  /// request, same median error) but lost 2 of 42 outdoor full-map successes, so 2000 stays.
  int icp_points = 2000;
  /// > 0 (with icp.fine_correspondence_distance > 0): ICP's wide first pass runs on this many
  /// sub-map points, the narrow second pass on icp_points; 0: both on icp_points. Measured
  /// (docs/evaluation.md): 500 cuts refinement from 185-222 to 105-122 ms a request on the
  /// outdoor full map, with the same successes and errors.
  int icp_coarse_points = 500;
  HypothesisParams hypotheses;
  CrossViewParams crossview;
  /// Threads of every stage; 0: all cores. Align and MapIndex::Build hand it to each stage (the
  /// stages' own `threads` fields above are overwritten with it).
  int threads = 0;
  /// Seed of every randomised stage; Align hands it to each (their own `seed` fields above are
  /// overwritten with it).
  std::uint64_t seed = 42;
};

}  // namespace mapalign
