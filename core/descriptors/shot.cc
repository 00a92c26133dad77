#include <omp.h>
#include <pcl/features/shot_omp.h>
#include <pcl/search/kdtree.h>

#include "absl/strings/str_cat.h"
#include "core/descriptors/descriptor_set.h"
#include "core/descriptors/keypoint_input.h"

namespace mapalign {

absl::StatusOr<DescriptorSet> ComputeShot(const CloudConstPtr& surface,
                                          const NormalCloudConstPtr& normals,
                                          const std::vector<int>& keypoints,
                                          const DescriptorParams& params) {
  if (absl::Status s =
          internal::CheckKeypointInput("SHOT", surface, normals, keypoints, params.radius);
      !s.ok()) {
    return s;
  }
  pcl::SHOTEstimationOMP<PointT, pcl::Normal, pcl::SHOT352> est;
  est.setNumberOfThreads(params.threads > 0 ? params.threads : omp_get_max_threads());
  est.setInputCloud(surface);
  est.setIndices(std::make_shared<pcl::Indices>(keypoints.begin(), keypoints.end()));
  est.setInputNormals(normals);
  est.setSearchMethod(std::make_shared<pcl::search::KdTree<PointT>>());
  est.setRadiusSearch(params.radius);
  est.setLRFRadius(params.lrf_radius > 0 ? params.lrf_radius : params.radius);
  pcl::PointCloud<pcl::SHOT352> out;
  try {
    est.compute(out);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("SHOT failed: ", e.what()));
  }
  DescriptorSet set;
  set.kind = DescriptorKind::kShot;
  set.dim = 352;
  for (std::size_t i = 0; i < out.size() && i < keypoints.size(); ++i) {
    AppendIfFinite(set, out[i].descriptor, (*surface)[keypoints[i]].getVector3fMap(), keypoints[i]);
  }
  return set;
}

}  // namespace mapalign
