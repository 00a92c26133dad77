// Point-cloud types shared by every core module.
#pragma once

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <vector>

namespace mapalign {

using PointT = pcl::PointXYZ;
using Cloud = pcl::PointCloud<pcl::PointXYZ>;
using CloudPtr = Cloud::Ptr;
using CloudConstPtr = Cloud::ConstPtr;
using NormalCloud = pcl::PointCloud<pcl::Normal>;
using NormalCloudPtr = NormalCloud::Ptr;
using NormalCloudConstPtr = NormalCloud::ConstPtr;

/// A copy of the xyz of `cloud` as packed points.
inline std::vector<Eigen::Vector3f> ToPoints(const Cloud& cloud) {
  std::vector<Eigen::Vector3f> out;
  out.reserve(cloud.size());
  for (const PointT& p : cloud) out.emplace_back(p.x, p.y, p.z);
  return out;
}

}  // namespace mapalign
