#include "core/features/segmentation.h"

#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>

#include <algorithm>

namespace mapalign {

absl::StatusOr<std::vector<Segment>> SegmentEuclidean(const CloudConstPtr& cloud,
                                                      const SegmentationParams& params) {
  if (cloud == nullptr || cloud->empty()) {
    return absl::InvalidArgumentError("segmentation: empty cloud");
  }
  if (!(params.cluster_tolerance > 0) || params.min_points < 1 ||
      params.max_points < params.min_points) {
    return absl::InvalidArgumentError("segmentation: bad parameters");
  }
  auto tree = std::make_shared<pcl::search::KdTree<PointT>>();
  tree->setInputCloud(cloud);
  pcl::EuclideanClusterExtraction<PointT> ec;
  ec.setClusterTolerance(params.cluster_tolerance);
  ec.setMinClusterSize(params.min_points);
  ec.setMaxClusterSize(params.max_points);
  ec.setSearchMethod(tree);
  ec.setInputCloud(cloud);
  std::vector<pcl::PointIndices> clusters;
  ec.extract(clusters);
  std::vector<Segment> segments;
  segments.reserve(clusters.size());
  for (const auto& c : clusters) {
    Segment s;
    s.indices.assign(c.indices.begin(), c.indices.end());
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (int i : s.indices) sum += (*cloud)[i].getVector3fMap().cast<double>();
    s.centroid = (sum / static_cast<double>(s.indices.size())).cast<float>();
    segments.push_back(std::move(s));
  }
  // PCL returns clusters sorted by size already; keep that explicit and stable.
  std::stable_sort(segments.begin(), segments.end(), [](const Segment& a, const Segment& b) {
    return a.indices.size() > b.indices.size();
  });
  return segments;
}

}  // namespace mapalign
