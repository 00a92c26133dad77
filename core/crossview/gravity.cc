#include "core/crossview/gravity.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

#include "core/cloud/filters.h"

namespace mapalign {
namespace {

constexpr int kMinGroundNormals = 30;
// VerticalShare thins the cloud to this many points per normal before its voxel filter.
constexpr std::size_t kSubsetPerNormal = 10;

}  // namespace

absl::StatusOr<double> VerticalShare(const Cloud& cloud, const GravityParams& p, int max_normals) {
  if (cloud.empty()) return absl::InvalidArgumentError("vertical share: empty cloud");
  if (!(p.voxel > 0) || !(p.normal_radius > 0) || max_normals < 1) {
    return absl::InvalidArgumentError("vertical share: bad parameters");
  }
  // An even subset first (a large sub-map's voxel filter would cost more than its normals): its
  // neighbourhoods at normal_radius still hold tens of points.
  const std::size_t keep = static_cast<std::size_t>(max_normals) * kSubsetPerNormal;
  const std::size_t step = std::max<std::size_t>(1, (cloud.size() + keep - 1) / keep);
  Cloud subset;
  subset.reserve(cloud.size() / step + 1);
  for (std::size_t i = 0; i < cloud.size(); i += step) {
    const PointT& q = cloud[i];
    if (std::isfinite(q.x) && std::isfinite(q.y) && std::isfinite(q.z)) subset.push_back(q);
  }
  if (subset.empty()) return absl::InvalidArgumentError("vertical share: no finite point");
  auto thin = VoxelDownsample(subset, p.voxel);
  if (!thin.ok()) return thin.status();
  NormalParams np;
  np.radius = p.normal_radius;
  np.threads = p.threads;
  np.query_stride = std::max<int>(1, static_cast<int>(((*thin)->size() + max_normals - 1) /
                                                      static_cast<std::size_t>(max_normals)));
  auto normals = EstimateNormals(*thin, np);
  if (!normals.ok()) return normals.status();
  return HorizontalNormalShare(**normals);
}

double HorizontalNormalShare(const NormalCloud& normals, const Eigen::Vector3d* up) {
  std::vector<Eigen::Vector3d> n;
  Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
  for (const pcl::Normal& q : normals.points) {
    if (!std::isfinite(q.normal_x) || !std::isfinite(q.normal_y) || !std::isfinite(q.normal_z)) {
      continue;
    }
    n.emplace_back(q.normal_x, q.normal_y, q.normal_z);
    M += n.back() * n.back().transpose();
  }
  if (n.empty()) return 0.0;
  // Without `up`: the normals' dominant axis (the ground's, or a roof-and-ground crop's),
  // whatever the cloud's frame.
  const Eigen::Vector3d axis =
      up != nullptr ? *up : Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(M).eigenvectors().col(2);
  std::size_t vertical = 0;
  for (const Eigen::Vector3d& v : n) {
    if (std::abs(v.dot(axis)) < 0.5) ++vertical;
  }
  return static_cast<double>(vertical) / static_cast<double>(n.size());
}

absl::StatusOr<GravityEstimate> EstimateGravity(const Cloud& cloud, const GravityParams& p) {
  if (cloud.empty()) return absl::InvalidArgumentError("gravity: empty cloud");
  if (!(p.voxel > 0) || !(p.normal_radius > 0) || !(p.band > 0 && p.band < M_PI / 4) ||
      !(p.wall_band > 0 && p.wall_band < M_PI / 4) || !(p.max_tilt > 0 && p.max_tilt < M_PI / 2) ||
      p.iterations < 1 || !(p.wall_weight >= 0) || p.max_normals < 1) {
    return absl::InvalidArgumentError("gravity: bad parameters");
  }
  auto thin = VoxelDownsample(cloud, p.voxel);
  if (!thin.ok()) return thin.status();
  NormalParams np;
  np.radius = p.normal_radius;
  np.threads = p.threads;
  // Each sampled normal stands for `stride` points.
  const int stride = static_cast<int>(((*thin)->size() + p.max_normals - 1) / p.max_normals);
  np.query_stride = std::max(1, stride);
  auto normals = EstimateNormals(*thin, np);
  if (!normals.ok()) return normals.status();

  // Planar normals only, sign-free.
  std::vector<Eigen::Vector3d> n;
  n.reserve((*normals)->size());
  for (const pcl::Normal& q : (*normals)->points) {
    if (!std::isfinite(q.normal_x) || !std::isfinite(q.curvature)) continue;
    if (q.curvature > p.max_curvature) continue;
    n.emplace_back(q.normal_x, q.normal_y, q.normal_z);
  }

  GravityEstimate est;
  const double cos_ground = std::cos(p.band);
  const double sin_wall = std::sin(p.wall_band);
  const double cos_tilt = std::cos(p.max_tilt);
  // up maximises  mean over ground of (g.u)^2  -  w * mean over walls of (n.u)^2: ground normals
  // pull it toward themselves, wall normals push it away (a wall in one direction leaves the
  // rotation about its normal to the ground).
  const auto solve = [&](double wall_weight, Eigen::Vector3d* out) -> absl::Status {
    Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
    for (int it = 0; it < p.iterations; ++it) {
      Eigen::Matrix3d G = Eigen::Matrix3d::Zero();
      Eigen::Matrix3d W = Eigen::Matrix3d::Zero();
      int ng = 0;
      int nw = 0;
      for (const Eigen::Vector3d& v : n) {
        const double c = std::abs(v.dot(up));
        // The first pass: the ground alone, sought within the whole allowed tilt of +z.
        if (c >= (it == 0 ? cos_tilt : cos_ground)) {
          G += v * v.transpose();
          ++ng;
        } else if (it > 0 && c <= sin_wall) {
          W += v * v.transpose();
          ++nw;
        }
      }
      // The points the sampled normals stand for.
      const int ground_points = ng * np.query_stride;
      const int wall_points = nw * np.query_stride;
      if (ground_points < kMinGroundNormals) {
        return absl::FailedPreconditionError(
            "gravity: too few planar ground normals within the allowed tilt of +z");
      }
      Eigen::Matrix3d M = G / ng;
      const bool walls = wall_weight > 0 && wall_points >= p.min_wall_normals;
      if (walls) M -= wall_weight * W / nw;
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(M);
      Eigen::Vector3d u = es.eigenvectors().col(2);  // largest eigenvalue
      if (u.z() < 0) u = -u;
      if (u.z() < cos_tilt) {
        return absl::FailedPreconditionError("gravity: the estimate leaves the allowed tilt of +z");
      }
      up = u.normalized();
      est.ground_normals = ground_points;
      if (wall_weight > 0) est.wall_normals = walls ? wall_points : 0;
    }
    *out = up;
    return absl::OkStatus();
  };
  if (absl::Status s = solve(0.0, &est.up_ground); !s.ok()) return s;
  if (absl::Status s = solve(p.wall_weight, &est.up); !s.ok()) return s;
  est.tilt = std::acos(std::clamp(est.up.z(), -1.0, 1.0));
  return est;
}

}  // namespace mapalign
