// Point correspondences between a source (sub-map) and a target (map), and closed-form alignment.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

namespace mapalign {

/// Matched 3D positions: source[i] is believed to correspond to target[i].
struct PointPairs {
  std::vector<Eigen::Vector3d> source;  ///< in the source (sub-map) frame [m]
  std::vector<Eigen::Vector3d> target;  ///< in the target (map) frame [m]
  std::vector<double> weight;           ///< optional per-pair weight (empty: all 1)
  std::size_t size() const { return source.size(); }
};

/// A transform proposed by an estimator, with its support among the correspondences.
struct Candidate {
  Eigen::Isometry3d T_target_source = Eigen::Isometry3d::Identity();
  int inliers = 0;                  ///< correspondences within the inlier threshold
  double inlier_rmse = 0.0;         ///< RMS residual of the inliers [m]
  std::vector<int> inlier_indices;  ///< indices into the PointPairs
};

/// Least-squares rigid transform (Kabsch/Umeyama without scale) mapping source[idx] onto
/// target[idx]; uses every pair when `idx` is empty. Returns identity when fewer than 3 pairs.
/// Always a proper rotation (det +1), also when the best orthogonal fit would be a reflection.
/// Ignores pairs.weight (see SolveRigidWeighted). Indices must be valid (not checked).
Eigen::Isometry3d SolveRigid(const PointPairs& pairs, const std::vector<int>& idx = {});

/// Weighted least-squares rigid transform; weights must be >= 0 and have pairs.size() entries.
/// Non-positive or non-finite weights drop their pair; returns identity when the weight count is
/// wrong or fewer than 3 pairs have positive weight.
Eigen::Isometry3d SolveRigidWeighted(const PointPairs& pairs, const std::vector<double>& weights);

/// Weighted least-squares transform restricted to a rotation about z plus a translation (4-DoF:
/// both frames gravity-aligned, gravity = -z): the yaw maximises the weighted 2D Procrustes
/// objective of the centred xy coordinates, the translation maps the weighted source centroid onto
/// the target's (z included). `weights` empty: all 1; otherwise one per pair, non-positive or
/// non-finite ones drop their pair. `idx` empty: every pair. Returns identity when fewer than 2
/// pairs remain or the weight count is wrong. Indices must be valid (not checked).
Eigen::Isometry3d SolveYaw(const PointPairs& pairs, const std::vector<int>& idx = {},
                           const std::vector<double>& weights = {});

}  // namespace mapalign
