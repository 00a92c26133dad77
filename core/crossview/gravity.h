// Gravity from a ground robot's sub-map alone: the ground's normals point up, and walls, trunks and
// poles are vertical whatever the slope they stand on.
#pragma once

#include <Eigen/Core>
#include <cmath>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"

namespace mapalign {

/// Parameters of EstimateGravity.
struct GravityParams {
  double voxel = 0.4;          ///< the sub-map is thinned to this voxel first [m]
  double normal_radius = 1.2;  ///< PCA neighbourhood of a normal [m]
  /// Up is sought within this angle of the sub-map frame's +z [rad]: a robot knows roughly how its
  /// LiDAR is mounted, not its attitude on a slope.
  double max_tilt = 35.0 * M_PI / 180.0;
  /// A normal within this angle of up is ground [rad].
  double band = 20.0 * M_PI / 180.0;
  /// After a first estimate from the ground alone, a normal within this angle of horizontal is a
  /// wall [rad]: narrow, so that steep slopes (embankments, rubble) do not pass for walls.
  double wall_band = 6.0 * M_PI / 180.0;
  /// Surfaces flatter than this PCA curvature (smallest eigenvalue / sum) count; rubble and
  /// foliage, whose normals say little, do not.
  double max_curvature = 0.04;
  /// Walls weigh this many times the ground in the estimate: a wall's verticality does not depend
  /// on the slope of the terrain, the ground's normal does.
  double wall_weight = 4.0;
  int min_wall_normals = 100;  ///< fewer wall normals: the ground alone decides
  int iterations = 3;          ///< re-classify ground and walls against the new up this often
  /// At most this many points of the thinned sub-map get a normal (an even subset; their
  /// neighbourhoods use every point): the estimate is a mean over normals, which a few thousand
  /// fix, while a normal for every point of a large sub-map would be most of its time. Counts
  /// (min_wall_normals, ground_normals, wall_normals) are of the points the sampled normals
  /// stand for.
  int max_normals = 6000;
  int threads = 0;  ///< 0: all cores
};

/// Where up is in the sub-map frame, and what decided it.
struct GravityEstimate {
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ();  ///< unit; gravity is -up
  /// The same estimate from the ground alone (wall_weight 0): on a slope it leans with the
  /// slope, while `up` can be pulled off by steep surfaces that are not walls. Where they differ,
  /// a caller can try both and let 3-D verification decide.
  Eigen::Vector3d up_ground = Eigen::Vector3d::UnitZ();
  double tilt = 0.0;       ///< angle between up and the sub-map frame's +z [rad]
  int ground_normals = 0;  ///< planar normals classified as ground in the last iteration
  int wall_normals = 0;    ///< ... as walls (used when >= min_wall_normals)
};

/// The share of `cloud`'s normals (any frame) within 30 deg of perpendicular to
/// their dominant axis (up, for a cloud whose ground or roofs are most of it): walls, trunks and
/// fronts, which a ground robot sees and a map seen from above mostly lacks.
/// An even subset of the cloud (ten points per normal wanted) is thinned to params.voxel, and at
/// most `max_normals` of its points (an even subset) get a normal at params.normal_radius;
/// non-finite points are left out. 0 when no normal is found. Errors: INVALID_ARGUMENT for an
/// empty cloud or a subset with no finite point, voxel or normal_radius <= 0, max_normals < 1,
/// and VoxelDownsample's.
absl::StatusOr<double> VerticalShare(const Cloud& cloud, const GravityParams& params,
                                     int max_normals);

/// The share of `normals` (non-finite ones left out) within 30 deg of perpendicular to `up` (unit;
/// null: their dominant axis): walls, trunks and fronts. 0 when none is finite.
double HorizontalNormalShare(const NormalCloud& normals, const Eigen::Vector3d* up = nullptr);

/// Estimates up from `cloud` (finite points, sub-map frame, +z roughly up). Errors:
/// INVALID_ARGUMENT for an empty cloud or bad parameters; FAILED_PRECONDITION when too few planar
/// ground normals are found within max_tilt of +z (no ground to go by).
absl::StatusOr<GravityEstimate> EstimateGravity(const Cloud& cloud,
                                                const GravityParams& params = {});

}  // namespace mapalign
