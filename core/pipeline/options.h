// Options of the registration pipeline: one struct per stage, filled by a named preset.
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "core/cloud/filters.h"
#include "core/descriptors/descriptor_set.h"
#include "core/estimation/fgr.h"
#include "core/estimation/ransac.h"
#include "core/features/iss.h"
#include "core/features/segmentation.h"
#include "core/matching/matcher.h"
#include "core/refine/icp.h"

namespace mapalign {

/// Where descriptors are anchored.
enum class KeypointMethod {
  kIss,       ///< ISS key-points (the paper's local features)
  kVoxel,     ///< every point of the voxelised cloud (dense, as Open3D's tutorial does)
  kSegments,  ///< Euclidean segments (the paper's "seg" configurations)
};

/// Transformation estimator.
enum class EstimatorKind { kRansac, kFgr };

/// Everything that determines the features of one side; map and sub-map use the same values, and a
/// MapIndex is valid only for the FeatureParams it was built with.
struct FeatureParams {
  double voxel_size = 0.1;  ///< working voxel size [m]; other radii derive from it in presets
  bool remove_outliers = true;
  OutlierParams outliers;
  NormalParams normals;
  bool remove_ground = false;  ///< remove the dominant RANSAC plane before key-points
  GroundParams ground;
  KeypointMethod keypoints = KeypointMethod::kIss;
  IssParams iss;
  SegmentationParams segmentation;
  DescriptorKind descriptor = DescriptorKind::kFpfh;
  DescriptorParams descriptor_params;
};

/// How candidates become ranked hypotheses and how confident they are (see docs/confidence in the
/// README: confidence = evidence x share).
struct HypothesisParams {
  int max_hypotheses = 5;        ///< at most this many returned
  int refine_candidates = 3;     ///< best pre-scored estimator candidates refined by ICP
  double refine_min_prescore = 0.3;  ///< ... if their pre-score is at least this share of the best
  double min_confidence = 0.25;  ///< hypotheses below are dropped ([0,1])
  int min_inliers = 6;           ///< fewer supporting correspondences: not a hypothesis
  double merge_translation = 1.0;  ///< hypotheses closer than this and ... [m]
  double merge_rotation = 0.0873;  ///< ... this [rad] are one hypothesis
  double overlap_distance = 0.2;   ///< a sub-map point within this of the map overlaps [m]
  double overlap_floor = 0.1;      ///< overlap at or below which evidence is zero
  double overlap_full = 0.5;       ///< overlap at or above which the overlap term is one
  double support_scale = 8.0;      ///< inliers beyond 3 + chance needed for ~63% support evidence
  /// Share of all correspondences that a wrong pose keeps as inliers by chance; measured ~0.5% on a
  /// sub-map of another site (12 of 2662), so 1% keeps that case at zero support.
  double chance_inlier_ratio = 0.01;
};

/// Complete options of one registration.
struct AlignOptions {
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
  bool refine = true;
  IcpParams icp;
  HypothesisParams hypotheses;
  int threads = 0;         ///< 0: all cores; copied into every stage
  std::uint64_t seed = 42;  ///< copied into every randomised stage
  /// Called between stages; a non-OK status stops the registration and is returned (deadlines,
  /// cancellation). Empty: never stops.
  std::function<absl::Status()> check_continue;
};

}  // namespace mapalign
