// PCL peer: SampleConsensusPrerejective on FPFH (this file includes no Open3D header).
#include <pcl/features/fpfh_omp.h>
#include <pcl/features/normal_3d_omp.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/sample_consensus_prerejective.h>

#include <chrono>
#include <cstdlib>

#include "bench/peers.h"

namespace mapalign::bench {
namespace {

using PointNT = pcl::PointNormal;
using CloudNT = pcl::PointCloud<PointNT>;
using FeatureT = pcl::FPFHSignature33;
using FeatureCloud = pcl::PointCloud<FeatureT>;
using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

struct Prepared {
  CloudNT::Ptr cloud;
  FeatureCloud::Ptr features;
};

// The tutorial's steps: voxel grid, normals (OMP, radius 2 leaf), FPFH (OMP, radius 5 leaf).
Prepared Preprocess(const Points& points, double voxel) {
  CloudNT::Ptr raw(new CloudNT);
  raw->reserve(points.size());
  for (const Eigen::Vector3d& p : points) {
    PointNT q;
    q.x = static_cast<float>(p.x());
    q.y = static_cast<float>(p.y());
    q.z = static_cast<float>(p.z());
    raw->push_back(q);
  }
  Prepared out;
  out.cloud.reset(new CloudNT);
  pcl::VoxelGrid<PointNT> grid;
  const float leaf = static_cast<float>(voxel);
  grid.setLeafSize(leaf, leaf, leaf);
  grid.setInputCloud(raw);
  grid.filter(*out.cloud);

  pcl::NormalEstimationOMP<PointNT, PointNT> nest;
  nest.setRadiusSearch(2.0 * voxel);
  nest.setInputCloud(out.cloud);
  nest.compute(*out.cloud);

  out.features.reset(new FeatureCloud);
  pcl::FPFHEstimationOMP<PointNT, PointNT, FeatureT> fest;
  fest.setRadiusSearch(5.0 * voxel);
  fest.setInputCloud(out.cloud);
  fest.setInputNormals(out.cloud);
  fest.compute(*out.features);
  return out;
}

}  // namespace

PeerResult RunPclPrerejective(const Points& source, const Points& target, double voxel,
                              unsigned seed) {
  PeerResult r;
  r.method = "pcl-prerejective-fpfh";
  // SampleConsensusPrerejective draws its samples with std::rand().
  std::srand(seed);
  const auto t0 = Clock::now();
  const Prepared src = Preprocess(source, voxel);
  r.source_preprocessing_ms = MsSince(t0);
  const Prepared tgt = Preprocess(target, voxel);
  r.preprocessing_ms = MsSince(t0);
  r.source_points = src.cloud->size();
  r.target_points = tgt.cloud->size();

  const auto t1 = Clock::now();
  pcl::SampleConsensusPrerejective<PointNT, PointNT, FeatureT> align;
  align.setInputSource(src.cloud);
  align.setSourceFeatures(src.features);
  align.setInputTarget(tgt.cloud);
  align.setTargetFeatures(tgt.features);
  align.setMaximumIterations(50000);
  align.setNumberOfSamples(3);
  align.setCorrespondenceRandomness(5);
  align.setSimilarityThreshold(0.9f);
  align.setMaxCorrespondenceDistance(2.5f * static_cast<float>(voxel));
  align.setInlierFraction(0.25f);
  CloudNT aligned;
  align.align(aligned);
  r.registration_ms = MsSince(t1);
  r.total_ms = r.preprocessing_ms + r.registration_ms;
  if (align.hasConverged()) {
    r.ok = true;
    r.T_target_source = align.getFinalTransformation().cast<double>();
    r.fitness = src.cloud->empty() ? 0.0
                                   : static_cast<double>(align.getInliers().size()) /
                                         static_cast<double>(src.cloud->size());
  } else {
    r.error = "did not converge (inlier fraction < 0.25)";
  }
  return r;
}

}  // namespace mapalign::bench
