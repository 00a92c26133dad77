#include "core/features/iss.h"

#include <omp.h>
#include <pcl/keypoints/iss_3d.h>
#include <pcl/search/kdtree.h>

#include <algorithm>

#include "absl/strings/str_cat.h"

namespace mapalign {

absl::StatusOr<std::vector<int>> DetectIssKeypoints(const CloudConstPtr& cloud,
                                                    const IssParams& params) {
  if (cloud == nullptr || cloud->empty()) {
    return absl::InvalidArgumentError("ISS: empty cloud");
  }
  if (!(params.salient_radius > 0) || !(params.non_max_radius > 0)) {
    return absl::InvalidArgumentError(absl::StrCat("ISS: radii must be positive, got ",
                                                   params.salient_radius, " and ",
                                                   params.non_max_radius));
  }
  pcl::ISSKeypoint3D<PointT, PointT> iss;
  auto tree = std::make_shared<pcl::search::KdTree<PointT>>();
  iss.setSearchMethod(tree);
  iss.setSalientRadius(params.salient_radius);
  iss.setNonMaxRadius(params.non_max_radius);
  iss.setThreshold21(params.gamma_21);
  iss.setThreshold32(params.gamma_32);
  iss.setMinNeighbors(params.min_neighbors);
  iss.setNumberOfThreads(params.threads > 0 ? params.threads : omp_get_max_threads());
  iss.setInputCloud(cloud);
  Cloud keypoints;
  try {
    iss.compute(keypoints);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("ISS failed: ", e.what()));
  }
  const auto kp_indices = iss.getKeypointsIndices();
  std::vector<int> out(kp_indices->indices.begin(), kp_indices->indices.end());
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace mapalign
