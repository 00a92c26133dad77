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
  /// Share of sub-map points within overlap_distance of a non-horizontal map surface [0,1]
  /// (OverlapScore::structure).
  double structure = 0.0;
  /// fitness / OverlapScore::near: of the sub-map points near the map at all (within
  /// near_factor x overlap_distance), the share that lies on it [0,1].
  double agreement = 0.0;
  /// Found by the cross-view grid search (CrossViewParams), not by descriptor correspondences:
  /// `inliers` then only counts the correspondences that happen to agree.
  bool from_grid = false;
  /// The cross-view grid's normalised correlation at this pose (BevCandidate::score; 0 when the
  /// grid search did not run).
  double grid_score = 0.0;
  double plane_fitness = 0.0;  ///< OverlapScore::plane_overlap of the pose
  /// The pose's 6x6 covariance (MapSurface::Covariance: ROS PoseWithCovariance order x, y, z,
  /// roll, pitch, yaw about the map's axes; m^2, rad^2), valid when has_covariance (false when
  /// fewer than 12 sub-map points lie on the map, or after ResultFromProto of a reply without one).
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  bool has_covariance = false;
};

/// A refined estimator candidate before ranking.
struct ScoredCandidate {
  Eigen::Isometry3d T_map_submap = Eigen::Isometry3d::Identity();
  int inliers = 0;
  int correspondences = 0;  ///< putative correspondences the inliers were counted among
  OverlapScore overlap;
  bool from_grid = false;  ///< a cross-view grid candidate: min_inliers does not apply
  double grid_score = 0.0;  ///< Hypothesis::grid_score
};

/// True when a and b differ by less than max_translation [m] and max_rotation [rad].
bool IsNearDuplicate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double max_translation,
                     double max_rotation);

/// Merges near-duplicates, ranks and assigns confidences; drops those below params.min_confidence
/// or (descriptor candidates) with fewer than params.min_inliers. The evidence is how the sub-map lies on the map after ICP,
/// not the descriptor inliers (right answers of cross-modal sub-maps often have no more inliers than
/// a wrong pose gets by chance). With ramp(v, a, b) = clamp((v - a) / (b - a), 0, 1):
///   q          = ramp(agreement + structure, evidence_floor, evidence_full)
///              x ramp(fitness, overlap_floor, overlap_full)
/// Agreement is high when the sub-map lies on the map wherever the map has data near it (a wrong
/// pose leaves many points a little off a surface); structure is high when walls and objects, not
/// only the ground, match. Either can be low for a right answer (a UAV map that lacks most of what
/// a robot sees indoors; an aerial tile of roofs and ground), hardly both.
///   margin     = 1 - (q_other / q)^2, q_other the best other distinct hypothesis' q (0 alone):
///                two equally good, different answers (a symmetric site) are no answer
///   confidence = q x margin; hypotheses are ranked by q (then fitness).
std::vector<Hypothesis> RankHypotheses(std::vector<ScoredCandidate> candidates,
                                       const HypothesisParams& params);

}  // namespace mapalign
