// Open3D peers (this file includes no PCL header; see peers.h).
#include <open3d/geometry/KDTreeSearchParam.h>
#include <open3d/geometry/PointCloud.h>
#include <open3d/pipelines/registration/CorrespondenceChecker.h>
#include <open3d/pipelines/registration/FastGlobalRegistration.h>
#include <open3d/pipelines/registration/Feature.h>
#include <open3d/pipelines/registration/Registration.h>
#include <open3d/pipelines/registration/TransformationEstimation.h>
#include <open3d/utility/Logging.h>
#include <open3d/utility/Random.h>

#include <chrono>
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

}  // namespace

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
    }

    const double distance = 1.5 * voxel;
    const auto t1 = Clock::now();
    reg::CorrespondenceCheckerBasedOnEdgeLength edge(0.9);
    reg::CorrespondenceCheckerBasedOnDistance dist(distance);
    const reg::RegistrationResult rr = reg::RegistrationRANSACBasedOnFeatureMatching(
        *src.down, *tgt.down, *src.fpfh, *tgt.fpfh, /*mutual_filter=*/true, distance,
        reg::TransformationEstimationPointToPoint(false), 3, {std::cref(edge), std::cref(dist)},
        reg::RANSACConvergenceCriteria(100000, 0.999));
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
