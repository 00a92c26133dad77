// ICP refinement (point-to-plane, PCL) and overlap scoring against a fixed map surface.
#pragma once

#include <Eigen/Geometry>
#include <functional>
#include <memory>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"

namespace mapalign {

/// ICP parameters.
struct IcpParams {
  double max_correspondence_distance = 1.0;  ///< pairs farther apart are ignored [m]
  int max_iterations = 30;
  /// Stop when a step's translation is under the square root of this [m^2] (PCL's
  /// transformation epsilon) and its rotation under rotation_epsilon.
  double transformation_epsilon = 1e-6;
  /// A step's rotation counts as small when its angle's cosine exceeds 1 - this (1e-6: 0.08 deg).
  double rotation_epsilon = 1e-6;
  bool point_to_plane = true;  ///< false: point-to-point
  /// > 0: a second pass at this distance after the first converges [m]. A wide first pass pulls in
  /// a coarse pose; on partial overlap it then slides to gain overlap, and a narrow pass that only
  /// sees the true overlap takes that back.
  double fine_correspondence_distance = 0.0;
  /// Threads for the correspondence search (0: OpenMP's default). Inside an active parallel
  /// region (several candidates refined at once) the search runs on the calling thread.
  int threads = 0;
  /// When set, whether a pose (T_target_source) is one the caller would use: ICP stops at the
  /// first iteration whose pose it rejects (IcpResult::left_region), since iterating on from there
  /// only matters to a caller that keeps the pose anyway. Unset (the default): no such stop.
  std::function<bool(const Eigen::Isometry3d&)> region;
};

/// Result of ICP: the refined pose and whether PCL reports convergence.
struct IcpResult {
  Eigen::Isometry3d T_target_source = Eigen::Isometry3d::Identity();
  bool converged = false;
  bool left_region = false;  ///< stopped because IcpParams::region rejected the pose
};

/// How well a transformed source cloud lies on the target surface.
struct OverlapScore {
  double overlap = 0.0;  ///< share of source points with a target point within the distance [0,1]
  double rmse = 0.0;     ///< RMS distance of those points [m]
  int matched = 0;       ///< number of those points
  /// Share of source points matched to a map point whose normal is within 45 deg of horizontal
  /// (walls, objects: not ground or roofs) [0,1]. A wrong pose that only lays ground on ground
  /// scores high overlap but low structure.
  double structure = 0.0;
  /// Share of source points with a map point within near_factor times the distance [0,1]
  /// (>= overlap): where the map has data at all near the transformed source.
  double near = 0.0;
  /// Share of source points within near_factor times the distance of a map point and within the
  /// distance of that point's tangent plane [0,1]: as `overlap`, but not capped by the map's
  /// sampling (a right pose on a map sampled every 0.7 m leaves most points 0.2-0.4 m from the
  /// nearest map point, on its surface).
  double plane_overlap = 0.0;
};

/// What MapSurface::Covariance counts and how it bounds the result.
struct PoseCovarianceParams {
  double max_distance = 0.5;  ///< source points farther from the surface are left out [m]
  double min_sigma = 0.01;    ///< floor of the residuals' standard deviation [m]
  double max_variance = 1e4;  ///< cap per unconstrained direction [m^2 or rad^2]
};

/// A target surface (points, normals, kd-tree) built once and shared by many refinements; immutable
/// after Build and safe to use from several threads.
class MapSurface {
 public:
  /// Builds the surface. Errors: INVALID_ARGUMENT when empty or normals do not match the points.
  static absl::StatusOr<std::shared_ptr<const MapSurface>> Build(
      const CloudConstPtr& points, const NormalCloudConstPtr& normals);
  ~MapSurface();
  MapSurface(const MapSurface&) = delete;
  MapSurface& operator=(const MapSurface&) = delete;

  /// Refines `init` (T_target_source) by ICP of `source` onto this surface.
  /// Errors: INVALID_ARGUMENT for an empty source.
  absl::StatusOr<IcpResult> Refine(const Cloud& source, const Eigen::Isometry3d& init,
                                   const IcpParams& params) const;

  /// Scores `source` transformed by T_target_source against this surface: points within
  /// `inlier_distance` [m] of it, and (OverlapScore::near) within near_factor times that.
  OverlapScore Score(const Cloud& source, const Eigen::Isometry3d& T_target_source,
                     double inlier_distance /* [m] */, double near_factor = 2.5) const;

  /// The 6x6 covariance of the pose T_target_source from point-to-plane ICP's information at it:
  /// each source point within params.max_distance of the surface gives the row
  /// J = [n^T, ((T p - t) x n)^T] (n the surface normal, t the pose's translation), and
  /// cov = s^2 (sum J^T J)^-1 with s^2 the residuals' variance (the plane distances, N - 6
  /// degrees of freedom, at least min_sigma^2). Order and units as ROS PoseWithCovariance: x, y,
  /// z [m] of the pose's translation in the target frame, then rotations about the target's x, y,
  /// z axes [rad] at it. A direction the surface does not constrain (flat ground: x, y and yaw)
  /// gets the variance max_variance instead of an unbounded one. Points are taken as independent,
  /// which they are not (neighbours share a surface and its error): the result is a lower bound.
  /// Errors: FAILED_PRECONDITION when fewer than 12 points lie within max_distance.
  absl::StatusOr<Eigen::Matrix<double, 6, 6>> Covariance(const Cloud& source,
                                                         const Eigen::Isometry3d& T_target_source,
                                                         const PoseCovarianceParams& params) const;

  std::size_t size() const;

 private:
  MapSurface();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapalign
