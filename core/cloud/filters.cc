#include "core/cloud/filters.h"

#include <omp.h>
#include <pcl/ModelCoefficients.h>
#include <pcl/PointIndices.h>
#include <pcl/features/normal_3d.h>
#include <pcl/features/normal_3d_omp.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <exception>
#include <flann/flann.hpp>
#include <functional>
#include <limits>
#include <memory>
#include <new>
#include <utility>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace mapalign {
namespace {

struct VoxelKey {
  std::int64_t x, y, z;
  bool operator==(const VoxelKey& o) const { return x == o.x && y == o.y && z == o.z; }
  template <typename H>
  friend H AbslHashValue(H h, const VoxelKey& k) {
    return H::combine(std::move(h), k.x, k.y, k.z);
  }
};

// std::floor for |v| <= 2^62, as an integer. Without SSE4.1 (the portable build) std::floor is a
// libm call, three per point. With the flat hash map and the last-voxel shortcut below, the voxel
// filter of the 313k-point 3DMatch scan went from 5.2 to 4.2 ms.
inline std::int64_t FloorToInt(double v) {
  const auto t = static_cast<std::int64_t>(v);  // toward zero
  return static_cast<double>(t) > v ? t - 1 : t;
}

struct VoxelSum {
  double x = 0, y = 0, z = 0;
  std::size_t n = 0;
};

bool IsFinite(const PointT& p) {
  return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z);
}

// PCL's kd-tree trusts is_dense and indexes NaN points when it is set; a cloud that claims to be
// dense but is not is therefore passed on as a shallow copy with the flag corrected.
CloudConstPtr WithHonestDenseFlag(const CloudConstPtr& cloud) {
  if (!cloud->is_dense) return cloud;
  for (const PointT& p : *cloud) {
    if (!IsFinite(p)) {
      auto copy = std::make_shared<Cloud>(*cloud);
      copy->is_dense = false;
      return copy;
    }
  }
  return cloud;
}

absl::Status PclFailure(absl::string_view where, const std::exception& e) {
  if (dynamic_cast<const std::bad_alloc*>(&e) != nullptr) {
    return absl::ResourceExhaustedError(absl::StrCat(where, ": out of memory"));
  }
  return absl::InternalError(absl::StrCat(where, ": ", e.what()));
}

}  // namespace

absl::StatusOr<CloudPtr> VoxelDownsample(const Cloud& cloud, double leaf_size) {
  if (!(leaf_size > 0.0) || !std::isfinite(leaf_size)) {
    return absl::InvalidArgumentError(absl::StrCat("voxel leaf size must be > 0, got ", leaf_size));
  }
  // Keys beyond 2^62 would overflow the int64 conversion (undefined behaviour).
  constexpr double kMaxKey = 4.6e18;
  const double inv_leaf = 1.0 / leaf_size;
  // Not reserved for cloud.size(): a dense scan has far fewer voxels than points, and a table that
  // large costs more to allocate and touch than the rehashes it saves.
  absl::flat_hash_map<VoxelKey, std::size_t> slot_of;
  std::vector<VoxelSum> sums;  // in order of first appearance, so the output is deterministic
  // Consecutive points of a scan or a tile mostly share a voxel: the last one is remembered.
  VoxelKey last_key{0, 0, 0};
  std::size_t last_slot = std::numeric_limits<std::size_t>::max();
  for (const PointT& p : cloud) {
    if (!IsFinite(p)) return absl::InvalidArgumentError("voxel downsampling: non-finite point");
    const double sx = p.x * inv_leaf;
    const double sy = p.y * inv_leaf;
    const double sz = p.z * inv_leaf;
    if (std::abs(sx) > kMaxKey || std::abs(sy) > kMaxKey || std::abs(sz) > kMaxKey) {
      return absl::InvalidArgumentError(
          absl::StrCat("voxel leaf ", leaf_size, " is too small for the cloud's extent"));
    }
    const VoxelKey key{FloorToInt(sx), FloorToInt(sy), FloorToInt(sz)};
    if (last_slot == std::numeric_limits<std::size_t>::max() || !(key == last_key)) {
      const auto [it, inserted] = slot_of.try_emplace(key, sums.size());
      if (inserted) sums.emplace_back();
      last_key = key;
      last_slot = it->second;
    }
    VoxelSum& s = sums[last_slot];
    s.x += p.x;
    s.y += p.y;
    s.z += p.z;
    ++s.n;
  }
  auto out = std::make_shared<Cloud>();
  out->header = cloud.header;
  out->reserve(sums.size());
  for (const VoxelSum& s : sums) {
    const double inv_n = 1.0 / static_cast<double>(s.n);
    out->push_back(PointT(static_cast<float>(s.x * inv_n), static_cast<float>(s.y * inv_n),
                          static_cast<float>(s.z * inv_n)));
  }
  out->is_dense = true;
  return out;
}

namespace {

// For each finite point of `cloud`, the mean distance to its mean_k nearest other points
// (*distances, and *valid = 1; both sized to the cloud). The tree PCL's KdTreeFLANN builds (the
// finite points' xyz, at most 15 per leaf) and its k search (unlimited checks, FLANN's simple k
// result set), so the distances and their order are PCL's; but FLANN is called directly, which
// saves PCL's per-query copy and the OpenMP region FLANN opens for each query (most of the
// filter's time on a large sub-map). Throws what FLANN throws.
void MeanNeighbourDistances(const Cloud& cloud, int mean_k, int threads_wanted,
                            std::vector<float>* distances, std::vector<char>* valid) {
  std::vector<float> xyz;
  xyz.reserve(3 * cloud.size());
  for (const PointT& p : cloud.points) {
    if (!IsFinite(p)) continue;
    xyz.insert(xyz.end(), {p.x, p.y, p.z});
  }
  const std::size_t finite = xyz.size() / 3;
  if (finite == 0) return;
  flann::KDTreeSingleIndex<flann::L2_Simple<float>> tree(
      flann::Matrix<float>(xyz.data(), finite, 3), flann::KDTreeSingleIndexParams(15));
  tree.buildIndex();
  // PCL's count: k clamped to the tree's size, and every one of them found (checks unlimited).
  const int k = static_cast<int>(std::min<std::size_t>(mean_k + 1, finite));
  if (k < 2) return;
  const flann::SearchParams search(flann::FLANN_CHECKS_UNLIMITED, 0.0f);
  const int threads = threads_wanted > 0 ? threads_wanted : omp_get_max_threads();
  const int n = static_cast<int>(cloud.size());
#pragma omp parallel num_threads(threads)
  {
    flann::KNNSimpleResultSet<float> result(k);
    std::vector<std::size_t> idx(k);
    std::vector<float> d2(k);
#pragma omp for schedule(static)
    for (int i = 0; i < n; ++i) {
      const PointT& q = cloud[i];
      if (!IsFinite(q)) continue;
      const float query[3] = {q.x, q.y, q.z};
      result.clear();
      tree.findNeighbors(result, query, search);
      result.copy(idx.data(), d2.data(), k, /*sorted=*/true);
      // The query point is among the results (its own nearest, at distance 0): leave out the
      // smallest distance.
      double sum = 0.0;
      float smallest = std::numeric_limits<float>::max();
      for (int j = 0; j < k; ++j) {
        sum += std::sqrt(d2[j]);
        smallest = std::min(smallest, d2[j]);
      }
      (*distances)[i] = static_cast<float>((sum - std::sqrt(smallest)) / (k - 1));
      (*valid)[i] = 1;
    }
  }
}

}  // namespace

absl::StatusOr<CloudPtr> RemoveStatisticalOutliers(const CloudConstPtr& cloud,
                                                   const OutlierParams& params) {
  if (cloud == nullptr) return absl::InvalidArgumentError("outlier removal: null cloud");
  if (params.mean_k < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("outlier removal: mean_k must be >= 1, got ", params.mean_k));
  }
  if (!std::isfinite(params.stddev_mul) || params.stddev_mul < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("outlier removal: stddev_mul must be >= 0, got ", params.stddev_mul));
  }
  auto out = std::make_shared<Cloud>();
  if (cloud->empty()) {
    out->header = cloud->header;
    return out;
  }
  // PCL's StatisticalOutlierRemoval, computed the same way but with the k-nearest searches spread
  // over the cores (PCL's runs them on one: 8 ms of a 5,000-point sub-map's 14 ms preprocessing).
  // Non-finite points get distance 0 and are kept, as in PCL; a cloud with at most mean_k points
  // uses all the others as neighbours (PCL would read past its result there).
  const int n = static_cast<int>(cloud->size());
  std::vector<float> distances(n, 0.0f);
  std::vector<char> valid(n, 0);
  try {
    MeanNeighbourDistances(*cloud, params.mean_k, params.threads, &distances, &valid);
  } catch (const std::exception& e) {
    return PclFailure("outlier removal", e);
  }
  double sum = 0.0, sq_sum = 0.0;
  int valid_distances = 0;
  for (int i = 0; i < n; ++i) {
    sum += distances[i];
    sq_sum += static_cast<double>(distances[i]) * distances[i];
    valid_distances += valid[i];
  }
  out->header = cloud->header;
  if (valid_distances < 2) {
    *out = *cloud;
    return out;
  }
  const double mean = sum / valid_distances;
  const double variance = (sq_sum - sum * sum / valid_distances) / (valid_distances - 1);
  const double threshold = mean + params.stddev_mul * std::sqrt(std::max(0.0, variance));
  out->reserve(cloud->size());
  for (int i = 0; i < n; ++i) {
    if (distances[i] <= threshold) out->push_back((*cloud)[i]);
  }
  out->is_dense = cloud->is_dense;
  return out;
}

namespace {

// Flips each finite normal to follow params.orientation (PCL oriented them toward the origin).
void OrientNormals(const Cloud& cloud, const NormalParams& params, NormalCloud& normals) {
  const bool up = params.orientation == NormalOrientation::kUp;
  if (!up && params.viewpoints.empty()) return;
  const std::vector<Eigen::Vector3f>& vps = params.viewpoints;
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t i = 0; i < static_cast<std::ptrdiff_t>(cloud.size()); ++i) {
    Eigen::Map<Eigen::Vector3f> n = normals[i].getNormalVector3fMap();
    if (!n.allFinite()) continue;
    const Eigen::Vector3f p = cloud[i].getVector3fMap();
    Eigen::Vector3f toward = Eigen::Vector3f::UnitZ();
    if (!up) {
      float best = std::numeric_limits<float>::infinity();
      for (const Eigen::Vector3f& v : vps) {
        const float d = (v - p).squaredNorm();
        if (d < best) {
          best = d;
          toward = v - p;
        }
      }
    }
    if (n.dot(toward) < 0.0f) n = -n;
  }
}

}  // namespace

absl::StatusOr<NormalCloudPtr> EstimateNormals(const CloudConstPtr& cloud,
                                               const NormalParams& params) {
  if (cloud == nullptr || cloud->empty()) {
    return absl::InvalidArgumentError("normal estimation: empty cloud");
  }
  if (params.k <= 0 && !(params.radius > 0.0 && std::isfinite(params.radius))) {
    return absl::InvalidArgumentError(
        absl::StrCat("normal estimation: radius must be > 0, got ", params.radius));
  }
  if (params.threads < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("normal estimation: threads must be >= 0, got ", params.threads));
  }
  if (params.query_stride < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("normal estimation: query_stride must be >= 1, got ", params.query_stride));
  }
  auto normals = std::make_shared<NormalCloud>();
  auto queries = std::make_shared<pcl::Indices>();
  if (params.query_stride > 1) {
    for (std::size_t i = 0; i < cloud->size(); i += params.query_stride) {
      queries->push_back(static_cast<pcl::index_t>(i));
    }
  }
  try {
    pcl::NormalEstimationOMP<PointT, pcl::Normal> ne(params.threads == 0 ? omp_get_max_threads()
                                                                         : params.threads);
    ne.setInputCloud(WithHonestDenseFlag(cloud));
    if (!queries->empty()) ne.setIndices(queries);
    ne.setSearchMethod(std::make_shared<pcl::search::KdTree<PointT>>());
    if (params.k > 0) {
      ne.setKSearch(params.k);
    } else {
      ne.setRadiusSearch(params.radius);
    }
    ne.setViewPoint(0.0f, 0.0f, 0.0f);
    ne.compute(*normals);
  } catch (const std::exception& e) {
    return PclFailure("normal estimation", e);
  }
  if (!queries->empty() && normals->size() == queries->size()) {
    // Back in place: NaN for the points that were not queried.
    pcl::Normal none;
    none.normal_x = none.normal_y = none.normal_z = none.curvature =
        std::numeric_limits<float>::quiet_NaN();
    auto full = std::make_shared<NormalCloud>(cloud->width, cloud->height, none);
    for (std::size_t i = 0; i < queries->size(); ++i) (*full)[(*queries)[i]] = (*normals)[i];
    normals = full;
  }
  if (normals->size() != cloud->size()) {
    return absl::InternalError("normal estimation: output size differs from input");
  }
  OrientNormals(*cloud, params, *normals);
  return normals;
}

absl::StatusOr<Neighbourhoods> SearchNeighbourhoods(const CloudConstPtr& cloud, double radius,
                                                    int threads) {
  if (cloud == nullptr || cloud->empty()) {
    return absl::InvalidArgumentError("neighbourhood search: empty cloud");
  }
  if (!(radius > 0.0) || !std::isfinite(radius)) {
    return absl::InvalidArgumentError(
        absl::StrCat("neighbourhood search: radius must be > 0, got ", radius));
  }
  if (threads < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("neighbourhood search: threads must be >= 0, got ", threads));
  }
  Neighbourhoods out;
  out.radius = radius;
  const std::ptrdiff_t n = static_cast<std::ptrdiff_t>(cloud->size());
  out.indices.resize(n);
  out.sq_distances.resize(n);
  try {
    pcl::KdTreeFLANN<PointT> tree(/*sorted=*/false);
    tree.setInputCloud(WithHonestDenseFlag(cloud));
#pragma omp parallel for num_threads(threads > 0 ? threads : omp_get_max_threads()) \
    schedule(dynamic, 64)
    for (std::ptrdiff_t i = 0; i < n; ++i) {
      if (IsFinite((*cloud)[i])) {
        tree.radiusSearch((*cloud)[i], radius, out.indices[i], out.sq_distances[i]);
      }
    }
  } catch (const std::exception& e) {
    return PclFailure("neighbourhood search", e);
  }
  return out;
}

absl::StatusOr<double> MedianPointSpacing(const CloudConstPtr& cloud, std::size_t max_queries) {
  if (cloud == nullptr) return absl::InvalidArgumentError("point spacing: no cloud");
  if (max_queries < 1) return absl::InvalidArgumentError("point spacing: max_queries must be >= 1");
  std::vector<std::size_t> finite;
  finite.reserve(cloud->size());
  for (std::size_t i = 0; i < cloud->size(); ++i) {
    if (IsFinite((*cloud)[i])) finite.push_back(i);
  }
  if (finite.size() < 2) {
    return absl::InvalidArgumentError("point spacing: fewer than two finite points");
  }
  std::vector<double> nearest;
  try {
    pcl::KdTreeFLANN<PointT> tree(/*sorted=*/true);
    tree.setInputCloud(WithHonestDenseFlag(cloud));
    const std::size_t step =
        std::max<std::size_t>(1, (finite.size() + max_queries - 1) / max_queries);
    // A few neighbours: the first may be the point itself or its exact duplicates.
    constexpr int kK = 4;
    std::vector<int> idx(kK);
    std::vector<float> d2(kK);
    for (std::size_t q = 0; q < finite.size(); q += step) {
      const int found = tree.nearestKSearch((*cloud)[finite[q]], kK, idx, d2);
      for (int j = 0; j < found; ++j) {
        if (d2[j] > 0.0f) {
          nearest.push_back(std::sqrt(static_cast<double>(d2[j])));
          break;
        }
      }
    }
  } catch (const std::exception& e) {
    return PclFailure("point spacing", e);
  }
  if (nearest.empty()) return absl::InvalidArgumentError("point spacing: all points coincide");
  auto mid = nearest.begin() + static_cast<std::ptrdiff_t>(nearest.size() / 2);
  std::nth_element(nearest.begin(), mid, nearest.end());
  return *mid;
}

absl::StatusOr<NormalCloudPtr> EstimateNormalsFrom(const CloudConstPtr& cloud,
                                                   const Neighbourhoods& neighbourhoods,
                                                   const NormalParams& params) {
  if (cloud == nullptr || cloud->empty()) {
    return absl::InvalidArgumentError("normal estimation: empty cloud");
  }
  if (params.k > 0) {
    return absl::InvalidArgumentError("normal estimation from neighbourhoods: needs a radius");
  }
  if (!(params.radius > 0.0) || !(params.radius <= neighbourhoods.radius)) {
    return absl::InvalidArgumentError(
        absl::StrCat("normal estimation from neighbourhoods: radius ", params.radius,
                     " must be > 0 and <= the neighbourhoods' ", neighbourhoods.radius));
  }
  if (params.threads < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("normal estimation: threads must be >= 0, got ", params.threads));
  }
  const std::ptrdiff_t n = static_cast<std::ptrdiff_t>(cloud->size());
  if (neighbourhoods.indices.size() != cloud->size() ||
      neighbourhoods.sq_distances.size() != cloud->size()) {
    return absl::InvalidArgumentError(
        "normal estimation from neighbourhoods: they were searched on another cloud");
  }
  // What pcl::NormalEstimationOMP does with a sorted radius search: the neighbours FLANN keeps at
  // this radius (squared in double, compared in float, strictly less), in FLANN's sorted order
  // (distance, then index), into pcl::computePointNormal, then flipped toward the origin. The
  // distances are those the kd-tree computes for any radius, so the normals are identical.
  const float max_sq = static_cast<float>(params.radius * params.radius);
  auto normals = std::make_shared<NormalCloud>();
  normals->resize(cloud->size());
  normals->is_dense = true;
  bool dense = true;
  const int threads = params.threads > 0 ? params.threads : omp_get_max_threads();
#pragma omp parallel num_threads(threads) reduction(&& : dense)
  {
    std::vector<std::pair<float, int>> near;
    pcl::Indices sorted;
#pragma omp for schedule(dynamic, 64)
    for (std::ptrdiff_t i = 0; i < n; ++i) {
      pcl::Normal& out = (*normals)[i];
      const std::vector<int>& idx = neighbourhoods.indices[i];
      const std::vector<float>& d2 = neighbourhoods.sq_distances[i];
      near.clear();
      for (std::size_t j = 0; j < idx.size() && j < d2.size(); ++j) {
        if (d2[j] < max_sq) near.emplace_back(d2[j], idx[j]);
      }
      std::sort(near.begin(), near.end());
      sorted.resize(near.size());
      for (std::size_t j = 0; j < near.size(); ++j) sorted[j] = near[j].second;
      Eigen::Vector4f plane;
      if (!IsFinite((*cloud)[i]) || sorted.empty() ||
          !pcl::computePointNormal(*cloud, sorted, plane, out.curvature)) {
        out.normal_x = out.normal_y = out.normal_z = out.curvature =
            std::numeric_limits<float>::quiet_NaN();
        dense = false;
        continue;
      }
      out.normal_x = plane[0];
      out.normal_y = plane[1];
      out.normal_z = plane[2];
      pcl::flipNormalTowardsViewpoint((*cloud)[i], 0.0f, 0.0f, 0.0f, out.normal_x, out.normal_y,
                                      out.normal_z);
    }
  }
  normals->is_dense = dense;
  normals->header = cloud->header;
  OrientNormals(*cloud, params, *normals);
  return normals;
}

absl::StatusOr<GroundRemoval> RemoveGround(const CloudConstPtr& cloud, const GroundParams& params) {
  if (cloud == nullptr || cloud->empty()) {
    return absl::InvalidArgumentError("ground removal: empty cloud");
  }
  if (!(params.distance_threshold > 0.0) || !std::isfinite(params.distance_threshold)) {
    return absl::InvalidArgumentError("ground removal: distance_threshold must be > 0");
  }
  if (params.max_iterations < 1) {
    return absl::InvalidArgumentError("ground removal: max_iterations must be >= 1");
  }
  const bool constrained = !params.axis.isZero();
  if (constrained &&
      (!params.axis.allFinite() || !(params.max_angle > 0.0) || !std::isfinite(params.max_angle))) {
    return absl::InvalidArgumentError("ground removal: need a finite axis and max_angle > 0");
  }
  if (!(params.min_inlier_fraction >= 0.0 && params.min_inlier_fraction <= 1.0)) {
    return absl::InvalidArgumentError("ground removal: min_inlier_fraction must be in [0, 1]");
  }

  GroundRemoval result;
  pcl::PointIndices inliers;
  pcl::ModelCoefficients coefficients;
  try {
    // random = false seeds PCL's generator with a constant, so the plane found is reproducible;
    // RANSAC stays single-threaded (PCL's default) for the same reason.
    pcl::SACSegmentation<PointT> seg(/*random=*/false);
    seg.setOptimizeCoefficients(true);
    seg.setModelType(constrained ? pcl::SACMODEL_PERPENDICULAR_PLANE : pcl::SACMODEL_PLANE);
    seg.setMethodType(pcl::SAC_RANSAC);
    seg.setMaxIterations(params.max_iterations);
    seg.setDistanceThreshold(params.distance_threshold);
    if (constrained) {
      seg.setAxis(params.axis.normalized());
      seg.setEpsAngle(params.max_angle);
    }
    seg.setInputCloud(cloud);
    seg.segment(inliers, coefficients);
  } catch (const std::exception& e) {
    return PclFailure("ground removal", e);
  }

  const double needed = params.min_inlier_fraction * static_cast<double>(cloud->size());
  if (inliers.indices.empty() || coefficients.values.size() != 4 ||
      static_cast<double>(inliers.indices.size()) < needed) {
    result.non_ground = std::make_shared<Cloud>(*cloud);
    return result;
  }

  Eigen::Vector4f plane(coefficients.values[0], coefficients.values[1], coefficients.values[2],
                        coefficients.values[3]);
  // RANSAC's normal sign is arbitrary; pointing it along the axis (or +z) makes "above" positive.
  const Eigen::Vector3f up = constrained ? params.axis : Eigen::Vector3f::UnitZ();
  if (plane.head<3>().dot(up) < 0.0f) plane = -plane;
  result.plane = plane;

  std::vector<bool> is_ground(cloud->size(), false);
  for (const pcl::index_t i : inliers.indices) is_ground[static_cast<std::size_t>(i)] = true;
  result.non_ground = std::make_shared<Cloud>();
  result.non_ground->header = cloud->header;
  result.non_ground->reserve(cloud->size() - inliers.indices.size());
  for (std::size_t i = 0; i < cloud->size(); ++i) {
    if (!is_ground[i]) result.non_ground->push_back((*cloud)[i]);
  }
  result.non_ground->is_dense = cloud->is_dense;
  result.removed = cloud->size() - result.non_ground->size();
  return result;
}

}  // namespace mapalign
