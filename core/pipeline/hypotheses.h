// Ranked, distinct SE(3) hypotheses with a confidence derived from evidence.
#pragma once

#include <vector>

#include <Eigen/Geometry>

#include "core/pipeline/options.h"
#include "core/refine/icp.h"

namespace mapalign {

/// One answer: where the sub-map lies in the map, and how much to believe it.
struct Hypothesis {
  Eigen::Isometry3d T_map_submap = Eigen::Isometry3d::Identity();
  double confidence = 0.0;  ///< [0,1], see RankHypotheses
  int inliers = 0;          ///< descriptor correspondences consistent with the pose
  double fitness = 0.0;     ///< share of sub-map points within overlap_distance of the map [0,1]
  double rmse = 0.0;        ///< RMS distance of those points [m]
};

/// A refined estimator candidate before ranking.
struct ScoredCandidate {
  Eigen::Isometry3d T_map_submap = Eigen::Isometry3d::Identity();
  int inliers = 0;
  int correspondences = 0;  ///< putative correspondences the inliers were counted among
  OverlapScore overlap;
};

/// True when a and b differ by less than max_translation [m] and max_rotation [rad].
bool IsNearDuplicate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double max_translation,
                     double max_rotation);

/// Merges near-duplicates, ranks by score and assigns confidences; drops those below
/// params.min_confidence or with fewer than params.min_inliers. With
///   chance   = chance_inlier_ratio x correspondences   (inliers a wrong pose gets by luck)
///   support  = 1 - exp(-(inliers - 3 - chance) / support_scale), 0 when negative
///   overlap  = clamp((fitness - overlap_floor) / (overlap_full - overlap_floor), 0, 1)
///   score    = matched points x support
///   share    = score^2 / (score^2 + best other score^2)    (1 when alone, 1/2 when tied)
/// confidence = overlap x support x share.
std::vector<Hypothesis> RankHypotheses(std::vector<ScoredCandidate> candidates,
                                       const HypothesisParams& params);

}  // namespace mapalign
