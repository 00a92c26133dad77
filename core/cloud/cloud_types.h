// Point-cloud types shared by every core module.
#pragma once

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

namespace mapalign {

using PointT = pcl::PointXYZ;
using Cloud = pcl::PointCloud<pcl::PointXYZ>;
using CloudPtr = Cloud::Ptr;
using CloudConstPtr = Cloud::ConstPtr;
using NormalCloud = pcl::PointCloud<pcl::Normal>;
using NormalCloudPtr = NormalCloud::Ptr;
using NormalCloudConstPtr = NormalCloud::ConstPtr;

}  // namespace mapalign
