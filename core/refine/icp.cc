#include "core/refine/icp.h"

#include <omp.h>
#include <pcl/registration/correspondence_estimation.h>
#include <pcl/registration/icp.h>
#include <pcl/search/kdtree.h>

#include <algorithm>
#include <cmath>
#include <flann/flann.hpp>
#include <limits>

#include "absl/strings/str_cat.h"
#include "core/refine/cycle_convergence.h"
#include "core/refine/pose_covariance.h"

namespace mapalign {

using PointN = pcl::PointNormal;

namespace {

// The nearest point within a bound, for FLANN's tree search: a point replaces the best only when
// strictly nearer (as FLANN's own k = 1 result set), and the bound prunes the search from the
// start.
class NearestWithin : public flann::ResultSet<float> {
 public:
  explicit NearestWithin(float bound) : best_(bound) {}
  bool full() const override { return true; }
  void addPoint(float dist, std::size_t index) override {
    if (dist < best_) {
      best_ = dist;
      index_ = index;
    }
  }
  float worstDist() const override { return best_; }
  std::size_t index() const { return index_; }
  float dist() const { return best_; }
  bool found() const { return index_ != kNone; }

  static constexpr std::size_t kNone = static_cast<std::size_t>(-1);

 private:
  float best_;
  std::size_t index_ = kNone;
};

// Nearest map point of each query, by a FLANN kd-tree built as PCL's KdTreeFLANN builds its own
// (the xyz rows of the same cloud, at most 15 points per leaf, exact search), so the answers are
// PCL's, ties included; but one batch for all queries, on `threads` cores, instead of one call
// per query through PCL's wrapper (which copies each query and opens an OpenMP region).
class NearestPoints {
 public:
  explicit NearestPoints(const pcl::PointCloud<PointN>& cloud) : xyz_(cloud.size() * 3) {
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      xyz_[3 * i] = cloud[i].x;
      xyz_[3 * i + 1] = cloud[i].y;
      xyz_[3 * i + 2] = cloud[i].z;
    }
    index_ = std::make_unique<Index>(flann::Matrix<float>(xyz_.data(), cloud.size(), 3),
                                     flann::KDTreeSingleIndexParams(15));
    index_->buildIndex();
  }

  // For each of the n queries (xyz, row-major): the nearest point's index and squared distance,
  // when that distance is at most max_distance [m] (or a little more); else the index is
  // NearestWithin::kNone and the distance infinite. The bound only prunes the tree's search,
  // whose order it does not change: a point within it is the unbounded search's answer, ties
  // included (the first found). Inside an active parallel region the search runs on the calling
  // thread.
  void Find(const std::vector<float>& queries, int threads, double max_distance,
            std::vector<std::size_t>* index, std::vector<float>* sq_distance) const {
    const int n = static_cast<int>(queries.size() / 3);
    index->assign(n, NearestWithin::kNone);
    sq_distance->assign(n, std::numeric_limits<float>::infinity());
    // A point strictly inside the bound is found; the callers keep one at exactly their distance,
    // so the bound is a little wider (they test their own), and above 0 for a query on a point.
    const auto widen = [](float sq) { return sq * (1.0f + 1e-5f) + 1e-12f; };
    const float bound = widen(static_cast<float>(max_distance * max_distance));
    const flann::SearchParams params(flann::FLANN_CHECKS_UNLIMITED, 0.0f);
#pragma omp parallel for schedule(static) num_threads(threads)
    for (int i = 0; i < n; ++i) {
      NearestWithin result(bound);
      index_->findNeighbors(result, &queries[3 * static_cast<std::size_t>(i)], params);
      if (result.found()) {
        (*index)[i] = result.index();
        (*sq_distance)[i] = result.dist();
      }
    }
  }

 private:
  using Index = flann::KDTreeSingleIndex<flann::L2_Simple<float>>;
  std::vector<float> xyz_;  // FLANN keeps a pointer to it
  std::unique_ptr<Index> index_;
};

// PCL's nearest-neighbour correspondence search (pcl::registration::CorrespondenceEstimation): the
// same correspondences in the same order, from NearestPoints on `threads` cores (PCL's runs on one,
// one query at a time, which left the other cores idle while a single candidate was refined).
class ParallelCorrespondenceEstimation
    : public pcl::registration::CorrespondenceEstimation<PointN, PointN, float> {
 public:
  ParallelCorrespondenceEstimation(const NearestPoints* nearest, int threads)
      : nearest_(nearest), threads_(threads) {}

  void determineCorrespondences(pcl::Correspondences& correspondences,
                                double max_distance) override {
    if (!initCompute()) return;
    const double max_dist_sqr = max_distance * max_distance;
    const std::size_t n = indices_->size();
    std::vector<float> queries(3 * n);
    for (std::size_t i = 0; i < n; ++i) {
      const PointN& p = (*input_)[(*indices_)[i]];
      queries[3 * i] = p.x;
      queries[3 * i + 1] = p.y;
      queries[3 * i + 2] = p.z;
    }
    std::vector<std::size_t> match;
    std::vector<float> dist;
    nearest_->Find(queries, threads_, max_distance, &match, &dist);
    correspondences.clear();
    correspondences.reserve(n);
    for (std::size_t i = 0; i < n; ++i) {
      if (dist[i] > max_dist_sqr) continue;
      correspondences.emplace_back((*indices_)[i], static_cast<int>(match[i]), dist[i]);
    }
    deinitCompute();
  }

  pcl::registration::CorrespondenceEstimationBase<PointN, PointN, float>::Ptr clone()
      const override {
    return std::make_shared<ParallelCorrespondenceEstimation>(*this);
  }

 private:
  const NearestPoints* nearest_;
  int threads_;
};

// PCL's ICP (Base: point-to-point or point-to-plane) with CycleAwareConvergence.
template <typename Base>
class CycleAwareIcp : public Base {
 public:
  CycleAwareIcp()
      : criteria_(std::make_shared<CycleAwareConvergence>(
            this->nr_iterations_, this->transformation_, *this->correspondences_)) {
    this->convergence_criteria_ = criteria_;
  }
  CycleAwareConvergence& criteria() { return *criteria_; }

 private:
  std::shared_ptr<CycleAwareConvergence> criteria_;
};

// PCL's ICP of the requested kind, and its stopping rule.
struct Icp {
  std::unique_ptr<pcl::IterativeClosestPoint<PointN, PointN>> icp;
  CycleAwareConvergence* criteria = nullptr;
};

Icp MakeIcp(bool point_to_plane) {
  Icp out;
  if (point_to_plane) {
    auto icp =
        std::make_unique<CycleAwareIcp<pcl::IterativeClosestPointWithNormals<PointN, PointN>>>();
    out.criteria = &icp->criteria();
    out.icp = std::move(icp);
  } else {
    auto icp = std::make_unique<CycleAwareIcp<pcl::IterativeClosestPoint<PointN, PointN>>>();
    out.criteria = &icp->criteria();
    out.icp = std::move(icp);
  }
  return out;
}

// ICP's align() from `guess`, stopping where params.region rejects the pose.
void Align(const Icp& icp, const IcpParams& params, const Eigen::Matrix4f& guess,
           pcl::PointCloud<PointN>* aligned) {
  icp.criteria->SetRegion(guess, &params.region);
  icp.icp->align(*aligned, guess);
}

}  // namespace

struct MapSurface::Impl {
  pcl::PointCloud<PointN>::Ptr cloud;
  pcl::search::KdTree<PointN>::Ptr tree;  // PCL's ICP needs one (built once, force_no_recompute)
  std::unique_ptr<NearestPoints> nearest;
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
  s->impl_->nearest = std::make_unique<NearestPoints>(*s->impl_->cloud);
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
    const Icp made = MakeIcp(params.point_to_plane);
    pcl::IterativeClosestPoint<PointN, PointN>* icp = made.icp.get();
    icp->setCorrespondenceEstimation(std::make_shared<ParallelCorrespondenceEstimation>(
        impl_->nearest.get(), params.threads > 0 ? params.threads : omp_get_max_threads()));
    icp->setInputSource(src);
    icp->setInputTarget(impl_->cloud);
    // The map's tree is built once; reusing it keeps a refinement independent of the map size.
    icp->setSearchMethodTarget(impl_->tree, /*force_no_recompute=*/true);
    icp->setMaxCorrespondenceDistance(params.max_correspondence_distance);
    icp->setMaximumIterations(params.max_iterations);
    icp->setTransformationEpsilon(params.transformation_epsilon);
    icp->setTransformationRotationEpsilon(1.0 - params.rotation_epsilon);
    Align(made, params, init.matrix().cast<float>(), &aligned);
    result.converged = icp->hasConverged();
    result.left_region = made.criteria->left_region();
    if (params.fine_correspondence_distance > 0 && !result.left_region) {
      const Eigen::Matrix4f coarse = icp->getFinalTransformation();
      icp->setMaxCorrespondenceDistance(params.fine_correspondence_distance);
      Align(made, params, coarse, &aligned);
      result.converged = result.converged && icp->hasConverged();
      result.left_region = made.criteria->left_region();
    }
    if (result.left_region) result.converged = false;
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

namespace {

// The source's points moved by T, as x, y, z triples (NearestPoints' queries).
std::vector<float> Transformed(const Cloud& source, const Eigen::Isometry3d& T) {
  const Eigen::Isometry3f t = T.cast<float>();
  std::vector<float> out(3 * source.size());
  for (std::size_t i = 0; i < source.size(); ++i) {
    Eigen::Map<Eigen::Vector3f> q(&out[3 * i]);
    q = t * source[i].getVector3fMap();
  }
  return out;
}

}  // namespace

absl::StatusOr<Eigen::Matrix<double, 6, 6>> MapSurface::Covariance(
    const Cloud& source, const Eigen::Isometry3d& T_target_source,
    const PoseCovarianceParams& params) const {
  std::vector<float> queries = Transformed(source, T_target_source);
  std::vector<std::size_t> idx;
  std::vector<float> d;
  if (!source.empty()) {
    impl_->nearest->Find(queries, omp_get_max_threads(), params.max_distance, &idx, &d);
  }
  const double max_sq = params.max_distance * params.max_distance;
  const Eigen::Vector3d origin = T_target_source.translation();
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  double sum_sq = 0.0;
  int n = 0;
  for (std::size_t i = 0; i < source.size(); ++i) {  // in order: the same sums on any threads
    if (!(d[i] <= max_sq)) continue;
    const auto& m = (*impl_->cloud)[idx[i]];
    const Eigen::Vector3d nrm(m.normal_x, m.normal_y, m.normal_z);
    if (!nrm.allFinite() || nrm.squaredNorm() < 0.25) continue;
    const Eigen::Vector3d y = Eigen::Vector3f(&queries[3 * i]).cast<double>();
    Eigen::Matrix<double, 6, 1> J;
    J.head<3>() = nrm;
    J.tail<3>() = (y - origin).cross(nrm);
    H.noalias() += J * J.transpose();
    const double r = nrm.dot(y - m.getVector3fMap().cast<double>());
    sum_sq += r * r;
    ++n;
  }
  if (n < 12) {
    return absl::FailedPreconditionError(absl::StrCat("covariance: ", n, " points within ",
                                                      params.max_distance, " m of the map (< 12)"));
  }
  const double s2 = std::max(sum_sq / (n - 6), params.min_sigma * params.min_sigma);
  return CovarianceFromInformation(H, s2, params.max_variance);
}

OverlapScore MapSurface::Score(const Cloud& source, const Eigen::Isometry3d& T_target_source,
                               double inlier_distance, double near_factor) const {
  OverlapScore score;
  if (source.empty()) return score;
  const double max_sq = inlier_distance * inlier_distance;
  const int n = static_cast<int>(source.size());
  double sum_sq = 0.0;
  const double near_sq = near_factor * near_factor * max_sq;
  int matched = 0, structure = 0, near = 0, on_plane = 0;
  std::vector<float> queries = Transformed(source, T_target_source);
  std::vector<std::size_t> idx;
  std::vector<float> d;
  impl_->nearest->Find(queries, omp_get_max_threads(),
                       std::max(inlier_distance, near_factor * inlier_distance), &idx, &d);
  for (int i = 0; i < n; ++i) {  // in order: the same sums on any number of threads
    near += d[i] <= near_sq ? 1 : 0;
    if (d[i] <= near_sq) {
      const auto& m = (*impl_->cloud)[idx[i]];
      const Eigen::Vector3f nrm(m.normal_x, m.normal_y, m.normal_z);
      const Eigen::Vector3f q(&queries[3 * i]);
      if (nrm.allFinite() && std::abs(nrm.dot(q - m.getVector3fMap())) <= inlier_distance)
        ++on_plane;
    }
    if (d[i] <= max_sq) {
      sum_sq += d[i];
      ++matched;
      // |n_z| < cos(45 deg): a non-horizontal surface.
      if (std::abs((*impl_->cloud)[idx[i]].normal_z) < 0.7071f) ++structure;
    }
  }
  score.matched = matched;
  score.overlap = static_cast<double>(matched) / n;
  score.rmse = matched > 0 ? std::sqrt(sum_sq / matched) : 0.0;
  score.structure = static_cast<double>(structure) / n;
  score.near = static_cast<double>(std::max(near, matched)) / n;
  score.plane_overlap = static_cast<double>(on_plane) / n;
  return score;
}

}  // namespace mapalign
