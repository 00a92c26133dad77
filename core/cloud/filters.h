// Cloud filters: voxel downsampling, statistical outlier removal, normals, ground removal.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"

namespace mapalign {

/// Replaces the points of each occupied voxel by their centroid. Uses a hash of voxel keys, so it
/// does not overflow on large extents with small leaves (PCL's VoxelGrid does).
/// Errors: INVALID_ARGUMENT for leaf_size <= 0 or a non-finite point.
absl::StatusOr<CloudPtr> VoxelDownsample(const Cloud& cloud, double leaf_size /* [m] */);

/// Parameters of statistical outlier removal (as PCL's StatisticalOutlierRemoval).
struct OutlierParams {
  int mean_k = 16;          ///< neighbours used for the mean distance
  double stddev_mul = 2.0;  ///< points beyond mean + stddev_mul * sigma are removed
  int threads = 0;          ///< 0: all cores
};

/// The median distance from a point of `cloud` to its nearest other point [m], over an even
/// subset of at most `max_queries` finite points (exact duplicates are not counted as neighbours).
/// Errors: INVALID_ARGUMENT for fewer than two distinct finite points or max_queries < 1.
absl::StatusOr<double> MedianPointSpacing(const CloudConstPtr& cloud,
                                          std::size_t max_queries = 20000);

/// Removes points whose mean neighbour distance is an outlier. Errors: INVALID_ARGUMENT on bad
/// params.
absl::StatusOr<CloudPtr> RemoveStatisticalOutliers(const CloudConstPtr& cloud,
                                                   const OutlierParams& params = {});

/// Parameters of normal estimation (PCL NormalEstimationOMP).
/// How normal signs are chosen. PCA leaves a normal's sign open, and FPFH and SHOT change with it,
/// so both clouds of a registration must follow rules that agree: pointing out of solids into the
/// free space their sensor looked through.
enum class NormalOrientation {
  kViewpoint,  ///< toward the nearest of NormalParams::viewpoints (the origin when empty)
  kUp,         ///< n.z >= 0: a gravity-aligned map seen from above (a UAV survey)
};

struct NormalParams {
  double radius = 0.3;  ///< neighbourhood radius [m]
  int k = 0;            ///< if > 0, use the k nearest neighbours instead of the radius
  int threads = 0;      ///< 0: all cores
  NormalOrientation orientation = NormalOrientation::kViewpoint;
  /// Sensor positions in the cloud's frame [m] (a robot's scan origins); empty: the origin.
  std::vector<Eigen::Vector3f> viewpoints;
  /// Only every query_stride-th point gets a normal (the others NaN), its neighbours still taken
  /// from every point: for callers that need a sample of the surface's normals, not all of them.
  int query_stride = 1;
};

/// Estimates unit normals; points whose neighbourhood is too small get a NaN normal (kept in place,
/// so indices stay aligned with `cloud`). Errors: INVALID_ARGUMENT for an empty cloud or radius <=
/// 0.
absl::StatusOr<NormalCloudPtr> EstimateNormals(const CloudConstPtr& cloud,
                                               const NormalParams& params = {});

/// Every point's neighbours within `radius`, in the order the kd-tree finds them, with their
/// squared distances; a non-finite point has none. One search shared by normals and FPFH.
struct Neighbourhoods {
  double radius = 0.0;                           ///< [m]
  std::vector<std::vector<int>> indices;         ///< per point of the cloud
  std::vector<std::vector<float>> sq_distances;  ///< [m^2], aligned with indices
};

/// Radius search of every point of `cloud` (PCL's kd-tree, on `threads` cores, 0: all).
/// Errors: INVALID_ARGUMENT for an empty cloud or a radius that is not finite and > 0.
absl::StatusOr<Neighbourhoods> SearchNeighbourhoods(const CloudConstPtr& cloud, double radius,
                                                    int threads = 0);

/// EstimateNormals by radius, taking each point's neighbours from `neighbourhoods` (searched at a
/// radius >= params.radius) instead of searching: the same normals, bit for bit. Errors:
/// INVALID_ARGUMENT when params ask for k neighbours, the radius exceeds the neighbourhoods', or
/// they were not searched on this cloud.
absl::StatusOr<NormalCloudPtr> EstimateNormalsFrom(const CloudConstPtr& cloud,
                                                   const Neighbourhoods& neighbourhoods,
                                                   const NormalParams& params);

/// Parameters of ground removal (RANSAC plane, PCL SACSegmentation).
struct GroundParams {
  double distance_threshold = 0.2;  ///< max point-to-plane distance of a ground point [m]
  int max_iterations = 500;
  /// If non-zero, the plane normal must be within max_angle of this axis (gravity known).
  Eigen::Vector3f axis = Eigen::Vector3f::Zero();
  double max_angle = 0.26;            ///< [rad], used only when axis is non-zero
  double min_inlier_fraction = 0.05;  ///< a plane supported by fewer points is not removed
};

/// Result of ground removal: the remaining cloud and the plane found (if any).
struct GroundRemoval {
  CloudPtr non_ground;
  /// ax+by+cz+d=0 with (a,b,c) a unit normal pointing along GroundParams::axis (or +z if unset);
  /// zero if none removed.
  Eigen::Vector4f plane = Eigen::Vector4f::Zero();
  std::size_t removed = 0;
};

/// Removes the dominant plane (the ground) found by RANSAC. If none is supported, returns the
/// input. Deterministic (fixed seed). Errors: INVALID_ARGUMENT for an empty cloud or bad params.
absl::StatusOr<GroundRemoval> RemoveGround(const CloudConstPtr& cloud,
                                           const GroundParams& params = {});

}  // namespace mapalign
