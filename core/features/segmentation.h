// Euclidean segmentation into segments (Rusu 2009; PCL EuclideanClusterExtraction).
#pragma once

#include <Eigen/Core>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"

namespace mapalign {

/// Parameters of Euclidean clustering; run it on a cloud without ground, else all is one segment.
struct SegmentationParams {
  double cluster_tolerance = 0.3;  ///< max gap between points of one segment [m]
  int min_points = 30;             ///< smaller clusters are dropped
  int max_points = 200000;         ///< larger clusters are dropped
};

/// A segment: its points (indices into the segmented cloud) and their centroid.
struct Segment {
  Eigen::Vector3f centroid = Eigen::Vector3f::Zero();
  std::vector<int> indices;
};

/// Splits `cloud` into Euclidean clusters, largest first. Errors: INVALID_ARGUMENT on an empty
/// cloud or bad params.
absl::StatusOr<std::vector<Segment>> SegmentEuclidean(const CloudConstPtr& cloud,
                                                      const SegmentationParams& params = {});

}  // namespace mapalign
