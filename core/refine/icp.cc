#include "core/refine/icp.h"

#include <cmath>

#include <omp.h>
#include <pcl/registration/correspondence_estimation.h>
#include <pcl/registration/icp.h>
#include <pcl/search/kdtree.h>

#include "absl/strings/str_cat.h"

namespace mapalign {

using PointN = pcl::PointNormal;

namespace {

// PCL's nearest-neighbour correspondence search (pcl::registration::CorrespondenceEstimation), the
// same correspondences in the same order, with the queries spread over `threads` OpenMP threads:
// PCL's runs on one, which left the other cores idle while a single candidate was refined. Inside
// an active parallel region (several candidates refined at once) it runs on the calling thread.
class ParallelCorrespondenceEstimation
    : public pcl::registration::CorrespondenceEstimation<PointN, PointN, float> {
 public:
  explicit ParallelCorrespondenceEstimation(int threads) : threads_(threads) {}

  void determineCorrespondences(pcl::Correspondences& correspondences,
                                double max_distance) override {
    if (!initCompute()) return;
    const double max_dist_sqr = max_distance * max_distance;
    const int n = static_cast<int>(indices_->size());
    std::vector<int> match(n, -1);  // per query: the match, or -1 beyond max_distance
    std::vector<float> dist(n, 0.0f);
#pragma omp parallel num_threads(threads_)
    {
      pcl::Indices index(1);
      std::vector<float> distance(1);
#pragma omp for schedule(static)
      for (int i = 0; i < n; ++i) {
        if (tree_->nearestKSearch((*input_)[(*indices_)[i]], 1, index, distance) != 1) continue;
        if (distance[0] > max_dist_sqr) continue;
        match[i] = index[0];
        dist[i] = distance[0];
      }
    }
    correspondences.clear();
    correspondences.reserve(n);
    for (int i = 0; i < n; ++i) {
      if (match[i] >= 0) correspondences.emplace_back((*indices_)[i], match[i], dist[i]);
    }
    deinitCompute();
  }

  pcl::registration::CorrespondenceEstimationBase<PointN, PointN, float>::Ptr clone()
      const override {
    return std::make_shared<ParallelCorrespondenceEstimation>(*this);
  }

 private:
  int threads_;
};

}  // namespace

struct MapSurface::Impl {
  pcl::PointCloud<PointN>::Ptr cloud;
  pcl::search::KdTree<PointN>::Ptr tree;
};

MapSurface::MapSurface() : impl_(std::make_unique<Impl>()) {}
MapSurface::~MapSurface() = default;
std::size_t MapSurface::size() const { return impl_->cloud->size(); }

absl::StatusOr<std::shared_ptr<const MapSurface>> MapSurface::Build(
    const CloudConstPtr& points, const NormalCloudConstPtr& normals) {
  if (points == nullptr || points->empty()) {
    return absl::InvalidArgumentError("map surface: empty cloud");
  }
  if (normals == nullptr || normals->size() != points->size()) {
    return absl::InvalidArgumentError("map surface: normals do not match the points");
  }
  std::shared_ptr<MapSurface> s(new MapSurface());
  s->impl_->cloud = std::make_shared<pcl::PointCloud<PointN>>();
  s->impl_->cloud->reserve(points->size());
  for (std::size_t i = 0; i < points->size(); ++i) {
    const auto& n = (*normals)[i];
    // Point-to-plane needs a normal everywhere; points without one cannot constrain ICP.
    if (!std::isfinite(n.normal_x) || !std::isfinite(n.normal_y) || !std::isfinite(n.normal_z)) {
      continue;
    }
    PointN p;
    p.getVector3fMap() = (*points)[i].getVector3fMap();
    p.getNormalVector3fMap() = n.getNormalVector3fMap();
    p.curvature = n.curvature;
    s->impl_->cloud->push_back(p);
  }
  if (s->impl_->cloud->empty()) return absl::InvalidArgumentError("map surface: no valid normal");
  s->impl_->tree = std::make_shared<pcl::search::KdTree<PointN>>();
  s->impl_->tree->setInputCloud(s->impl_->cloud);
  return std::shared_ptr<const MapSurface>(std::move(s));
}

absl::StatusOr<IcpResult> MapSurface::Refine(const Cloud& source, const Eigen::Isometry3d& init,
                                             const IcpParams& params) const {
  if (source.empty()) return absl::InvalidArgumentError("ICP: empty source");
  auto src = std::make_shared<pcl::PointCloud<PointN>>();
  src->reserve(source.size());
  for (const auto& q : source) {
    PointN p;
    p.getVector3fMap() = q.getVector3fMap();
    p.normal_x = p.normal_y = p.normal_z = 0.0f;
    src->push_back(p);
  }
  pcl::PointCloud<PointN> aligned;
  IcpResult result;
  try {
    std::unique_ptr<pcl::IterativeClosestPoint<PointN, PointN>> icp;
    if (params.point_to_plane) {
      icp = std::make_unique<pcl::IterativeClosestPointWithNormals<PointN, PointN>>();
    } else {
      icp = std::make_unique<pcl::IterativeClosestPoint<PointN, PointN>>();
    }
    icp->setCorrespondenceEstimation(std::make_shared<ParallelCorrespondenceEstimation>(
        params.threads > 0 ? params.threads : omp_get_max_threads()));
    icp->setInputSource(src);
    icp->setInputTarget(impl_->cloud);
    // The map's tree is built once; reusing it keeps a refinement independent of the map size.
    icp->setSearchMethodTarget(impl_->tree, /*force_no_recompute=*/true);
    icp->setMaxCorrespondenceDistance(params.max_correspondence_distance);
    icp->setMaximumIterations(params.max_iterations);
    icp->setTransformationEpsilon(params.transformation_epsilon);
    icp->align(aligned, init.matrix().cast<float>());
    result.converged = icp->hasConverged();
    if (params.fine_correspondence_distance > 0) {
      const Eigen::Matrix4f coarse = icp->getFinalTransformation();
      icp->setMaxCorrespondenceDistance(params.fine_correspondence_distance);
      icp->align(aligned, coarse);
      result.converged = result.converged && icp->hasConverged();
    }
    Eigen::Matrix4d m = icp->getFinalTransformation().cast<double>();
    // Re-orthonormalise: the float chain leaves the rotation slightly off SO(3).
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(m.topLeftCorner<3, 3>(),
                                          Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d r = svd.matrixU() * svd.matrixV().transpose();
    if (r.determinant() < 0) {
      Eigen::Matrix3d u = svd.matrixU();
      u.col(2) *= -1;
      r = u * svd.matrixV().transpose();
    }
    result.T_target_source.linear() = r;
    result.T_target_source.translation() = m.topRightCorner<3, 1>();
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("ICP failed: ", e.what()));
  }
  if (!result.T_target_source.matrix().allFinite()) {
    result.T_target_source = init;
    result.converged = false;
  }
  return result;
}

OverlapScore MapSurface::Score(const Cloud& source, const Eigen::Isometry3d& T_target_source,
                               double inlier_distance, double near_factor) const {
  OverlapScore score;
  if (source.empty()) return score;
  const Eigen::Isometry3f t = T_target_source.cast<float>();
  const double max_sq = inlier_distance * inlier_distance;
  const int n = static_cast<int>(source.size());
  double sum_sq = 0.0;
  const double near_sq = near_factor * near_factor * max_sq;
  int matched = 0, structure = 0, near = 0;
#pragma omp parallel reduction(+ : sum_sq, matched, structure, near)
  {
    pcl::Indices idx(1);
    std::vector<float> d(1);
#pragma omp for schedule(static)
    for (int i = 0; i < n; ++i) {
      PointN p;
      p.getVector3fMap() = t * source[i].getVector3fMap();
      if (impl_->tree->nearestKSearch(p, 1, idx, d) != 1) continue;
      near += d[0] <= near_sq ? 1 : 0;
      if (d[0] <= max_sq) {
        sum_sq += d[0];
        ++matched;
        // |n_z| < cos(45 deg): a non-horizontal surface.
        if (std::abs((*impl_->cloud)[idx[0]].normal_z) < 0.7071f) ++structure;
      }
    }
  }
  score.matched = matched;
  score.overlap = static_cast<double>(matched) / n;
  score.rmse = matched > 0 ? std::sqrt(sum_sq / matched) : 0.0;
  score.structure = static_cast<double>(structure) / n;
  score.near = static_cast<double>(std::max(near, matched)) / n;
  return score;
}

}  // namespace mapalign
