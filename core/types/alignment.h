// What an alignment is asked and answers, as plain data: the request (gravity, position prior,
// cancellation, deadline), ranked hypotheses with their evidence and covariance, and the time per
// stage. Eigen and absl only, so that the robot-side client library (client/robot_client.h) uses
// the same types and the same validation as the core pipeline.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <chrono>
#include <functional>
#include <optional>
#include <vector>

#include "absl/status/status.h"

namespace mapalign {

/// An approximate position of the sub-map in the map (GNSS, last known pose).
struct PositionPrior {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  ///< map frame [m]; z is not used
  /// Map key-points farther than this from `position`, measured in xy (the map is gravity-aligned
  /// and a GNSS height is poor), are not matched [m]; must be > 0. It must cover the sub-map's
  /// extent around the position plus the prior's error.
  double radius = 0.0;
};

/// What one registration is given beyond its parameters (AlignParams): what the robot knows about
/// the sub-map, and when to stop.
struct AlignRequest {
  /// Gravity direction in the sub-map frame (any length > 0; the map's gravity is -z). When set,
  /// the sub-map is first rotated so that its gravity is -z and RANSAC and the clique estimator
  /// search yaw + translation only (4-DoF); ICP stays 6-DoF and absorbs the IMU's tilt error.
  /// Tolerated tilt error: ransac.max_tilt / clique.max_tilt (2 deg by default) in the estimate;
  /// beyond that the inlier support of far correspondences shrinks (a point r metres from the
  /// sub-map centre moves r x tilt vertically). Zero length or non-finite: INVALID_ARGUMENT.
  std::optional<Eigen::Vector3d> submap_gravity;
  /// The sensor positions the sub-map was seen from, in the sub-map frame [m] (a robot's scan
  /// origins); its normals point toward the nearest. Empty: the sub-map frame's origin.
  std::vector<Eigen::Vector3f> submap_viewpoints;
  /// Restricts the map side used in matching (see PositionPrior). Radius <= 0 or non-finite:
  /// INVALID_ARGUMENT.
  std::optional<PositionPrior> prior;
  /// Called between stages; a non-OK status stops the registration and is returned
  /// (cancellation). Empty: never stops.
  std::function<absl::Status()> check_continue;
  /// Past this instant the registration stops between stages with DEADLINE_EXCEEDED. Unset: none.
  std::optional<std::chrono::steady_clock::time_point> deadline;
};

/// The one check of a request, wherever it is made (core, server, client tools). Errors:
/// INVALID_ARGUMENT for a gravity that is non-finite or shorter than 1e-9, a prior with a
/// non-finite position or a radius that is not finite and > 0, or a non-finite viewpoint.
absl::Status ValidateAlignRequest(const AlignRequest& request);

/// check_continue's status, then DEADLINE_EXCEEDED when the deadline has passed; OK otherwise.
absl::Status CheckAlignRequest(const AlignRequest& request);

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
  /// Localize only: the session shows this placement sure because it stayed put over its last
  /// alignments (HypothesisTrackerParams' stable_* rule), so `confidence` is that rule's
  /// probability rather than the Bayes belief.
  bool settled = false;
};

}  // namespace mapalign
