// What an alignment answers, as plain data: ranked hypotheses with their evidence and covariance,
// the time per stage, and the position prior a request may give. Eigen only, so that the robot-side
// client library (client/robot_client.h) returns the same types as the core pipeline.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace mapalign {

/// An approximate position of the sub-map in the map (GNSS, last known pose).
struct PositionPrior {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  ///< map frame [m]; z is not used
  /// Map key-points farther than this from `position`, measured in xy (the map is gravity-aligned
  /// and a GNSS height is poor), are not matched [m]; must be > 0. It must cover the sub-map's
  /// extent around the position plus the prior's error.
  double radius = 0.0;
};

/// Wall-clock time per stage [ms].
struct StageTimings {
  double preprocessing = 0.0;  ///< cleaning, voxel filter, normals, ground removal
  double keypoints = 0.0;
  double descriptors = 0.0;
  double matching = 0.0;
  double estimation = 0.0;
  double refinement = 0.0;
  double total = 0.0;
};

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
  /// Share of the sub-map's points above the map's top surface (AboveTopShare in
  /// core/crossview/bev.h: in space the aerial sensor saw empty) [0,1]; 0 without a grid.
  double above_top = 0.0;
  /// Share of the sub-map's points on cells the map observed (what above_top is over) [0,1].
  double above_top_support = 0.0;
  /// The pose's 6x6 covariance (MapSurface::Covariance: ROS PoseWithCovariance order x, y, z,
  /// roll, pitch, yaw about the map's axes; m^2, rad^2), valid when has_covariance (false when
  /// fewer than 12 sub-map points lie on the map, or after ResultFromProto of a reply without one).
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  bool has_covariance = false;
};

}  // namespace mapalign
