// Open3D peers (this file includes no PCL header; see peers.h).
#include <open3d/geometry/KDTreeFlann.h>
#include <open3d/geometry/KDTreeSearchParam.h>
#include <open3d/geometry/PointCloud.h>
#include <open3d/pipelines/registration/CorrespondenceChecker.h>
#include <open3d/pipelines/registration/FastGlobalRegistration.h>
#include <open3d/pipelines/registration/Feature.h>
#include <open3d/pipelines/registration/Registration.h>
#include <open3d/pipelines/registration/TransformationEstimation.h>
#include <open3d/utility/Logging.h>
#include <open3d/utility/Random.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <functional>
#include <memory>

#include "bench/peers.h"

namespace mapalign::bench {
namespace {

namespace reg = open3d::pipelines::registration;
using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

struct Prepared {
  std::shared_ptr<open3d::geometry::PointCloud> down;
  std::shared_ptr<reg::Feature> fpfh;
};

// The tutorial's preprocess_point_cloud.
Prepared Preprocess(const Points& points, double voxel) {
  open3d::geometry::PointCloud cloud(points);
  Prepared p;
  p.down = cloud.VoxelDownSample(voxel);
  p.down->EstimateNormals(open3d::geometry::KDTreeSearchParamHybrid(2.0 * voxel, 30));
  p.fpfh =
      reg::ComputeFPFHFeature(*p.down, open3d::geometry::KDTreeSearchParamHybrid(5.0 * voxel, 100));
  return p;
}

// Median nearest-neighbour distance of `cloud`: up to 20000 evenly strided points queried against
// the whole cloud (the median of a stride is the median of the cloud up to sampling noise).
double MedianSpacing(const open3d::geometry::PointCloud& cloud) {
  const std::size_t n = cloud.points_.size();
  if (n < 2) return 0.0;
  open3d::geometry::KDTreeFlann tree(cloud);
  const std::size_t stride = std::max<std::size_t>(1, n / 20000);
  std::vector<double> d;
  d.reserve(n / stride + 1);
  std::vector<int> idx;
  std::vector<double> dist2;
  for (std::size_t i = 0; i < n; i += stride) {
    if (tree.SearchKNN(cloud.points_[i], 2, idx, dist2) == 2) d.push_back(std::sqrt(dist2[1]));
  }
  if (d.empty()) return 0.0;
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  return d[d.size() / 2];
}

// The tuned recipe's features at voxel V (normals 2.5V, FPFH 7.5V).
Prepared PreprocessTuned(const open3d::geometry::PointCloud& cloud, double V) {
  Prepared p;
  p.down = cloud.VoxelDownSample(V);
  p.down->EstimateNormals(open3d::geometry::KDTreeSearchParamHybrid(2.5 * V, 30));
  p.fpfh =
      reg::ComputeFPFHFeature(*p.down, open3d::geometry::KDTreeSearchParamHybrid(7.5 * V, 100));
  return p;
}

// RANSAC on mutual FPFH matches with the tutorial's checkers (edge length 0.9, distance
// `distance`), point-to-point without scale, 3 samples, `iterations` at most.
reg::RegistrationResult RansacFpfh(const Prepared& src, const Prepared& tgt, double distance,
                                   int iterations) {
  reg::CorrespondenceCheckerBasedOnEdgeLength edge(0.9);
  reg::CorrespondenceCheckerBasedOnDistance dist(distance);
  return reg::RegistrationRANSACBasedOnFeatureMatching(
      *src.down, *tgt.down, *src.fpfh, *tgt.fpfh, /*mutual_filter=*/true, distance,
      reg::TransformationEstimationPointToPoint(false), 3, {std::cref(edge), std::cref(dist)},
      reg::RANSACConvergenceCriteria(iterations, 0.999));
}

}  // namespace

PeerResult RunOpen3dTuned(const Points& source, const Points& target, double voxel, int seed) {
  open3d::utility::SetVerbosityLevel(open3d::utility::VerbosityLevel::Error);
  open3d::utility::random::Seed(seed);
  PeerResult r;
  r.method = "open3d-ransac-fpfh-tuned";
  try {
    const auto t0 = Clock::now();
    const open3d::geometry::PointCloud src_raw(source);
    r.spacing = MedianSpacing(src_raw);
    const double V = std::max(voxel, 4.0 * r.spacing);
    r.feature_voxel = V;
    const Prepared src = PreprocessTuned(src_raw, V);
    const auto src_fine = src_raw.VoxelDownSample(voxel);
    const double src_ms = MsSince(t0);
    const auto t_tgt = Clock::now();
    const open3d::geometry::PointCloud tgt_raw(target);
    const Prepared tgt = PreprocessTuned(tgt_raw, V);
    const auto tgt_fine = tgt_raw.VoxelDownSample(voxel);
    tgt_fine->EstimateNormals(open3d::geometry::KDTreeSearchParamHybrid(2.0 * voxel, 30));
    r.preprocessing_ms = src_ms + MsSince(t_tgt);
    r.source_preprocessing_ms = src_ms;
    r.source_points = src.down->points_.size();
    r.target_points = tgt.down->points_.size();

    const double distance = 1.5 * V;
    const auto t1 = Clock::now();
    const reg::RegistrationResult rr = RansacFpfh(src, tgt, distance, 200000);
    const auto t2 = Clock::now();
    reg::RegistrationResult icp = reg::RegistrationICP(
        *src_fine, *tgt_fine, distance, rr.transformation_,
        reg::TransformationEstimationPointToPlane(), reg::ICPConvergenceCriteria(1e-6, 1e-6, 30));
    if (V > voxel) {
      icp = reg::RegistrationICP(*src_fine, *tgt_fine, 1.5 * voxel, icp.transformation_,
                                 reg::TransformationEstimationPointToPlane(),
                                 reg::ICPConvergenceCriteria(1e-6, 1e-6, 30));
    }
    r.refinement_ms = MsSince(t2);
    r.registration_ms = MsSince(t1);
    r.total_ms = r.preprocessing_ms + r.registration_ms;
    r.T_target_source = icp.transformation_;
    r.fitness = icp.fitness_;
    r.ok = true;
  } catch (const std::exception& e) {
    r.error = e.what();
  }
  return r;
}

std::vector<PeerResult> RunOpen3dPeers(const Points& source, const Points& target, double voxel,
                                       int seed) {
  open3d::utility::SetVerbosityLevel(open3d::utility::VerbosityLevel::Error);
  open3d::utility::random::Seed(seed);
  PeerResult ransac;
  ransac.method = "open3d-ransac-fpfh";
  PeerResult fgr;
  fgr.method = "open3d-fgr-fpfh";
  try {
    const auto t0 = Clock::now();
    const Prepared src = Preprocess(source, voxel);
    const double src_ms = MsSince(t0);
    const Prepared tgt = Preprocess(target, voxel);
    const double pre_ms = MsSince(t0);
    for (PeerResult* r : {&ransac, &fgr}) {
      r->preprocessing_ms = pre_ms;
      r->source_preprocessing_ms = src_ms;
      r->source_points = src.down->points_.size();
      r->target_points = tgt.down->points_.size();
      r->feature_voxel = voxel;
    }

    const double distance = 1.5 * voxel;
    const auto t1 = Clock::now();
    const reg::RegistrationResult rr = RansacFpfh(src, tgt, distance, 100000);
    ransac.registration_ms = MsSince(t1);
    ransac.total_ms = pre_ms + ransac.registration_ms;
    ransac.T_target_source = rr.transformation_;
    ransac.fitness = rr.fitness_;
    ransac.ok = true;

    const auto t2 = Clock::now();
    reg::FastGlobalRegistrationOption option;
    option.maximum_correspondence_distance_ = 0.5 * voxel;
    const reg::RegistrationResult fr = reg::FastGlobalRegistrationBasedOnFeatureMatching(
        *src.down, *tgt.down, *src.fpfh, *tgt.fpfh, option);
    fgr.registration_ms = MsSince(t2);
    fgr.total_ms = pre_ms + fgr.registration_ms;
    fgr.T_target_source = fr.transformation_;
    fgr.fitness = fr.fitness_;
    fgr.ok = true;
  } catch (const std::exception& e) {
    for (PeerResult* r : {&ransac, &fgr}) {
      if (!r->ok) r->error = e.what();
    }
  }
  return {ransac, fgr};
}

}  // namespace mapalign::bench
