// Registration error metrics as defined in Gawel et al. (Sec. V).
#pragma once

#include <Eigen/Geometry>

namespace mapalign {

/// Pose error between an estimate and the ground truth.
struct PoseError {
  double translation = 0.0;  ///< e_t = ||t_est - t_gt|| [m]
  double rotation = 0.0;     ///< e_r = arccos((trace(R_gt^T R_est) - 1) / 2) [rad]
};

/// Computes e_t and e_r of `estimate` against `truth` (both T_map_submap).
PoseError ComputePoseError(const Eigen::Isometry3d& estimate, const Eigen::Isometry3d& truth);

/// As ComputePoseError, but e_t is the displacement of the sub-map point `at` (sub-map frame [m]),
/// for frames whose origin lies far from the data: there e_t above grows with the lever arm (a
/// 0.01 deg rotation error moves an origin 40 km away by 7 m while every point is right).
PoseError ComputePoseErrorAt(const Eigen::Isometry3d& estimate, const Eigen::Isometry3d& truth,
                             const Eigen::Vector3d& at);

/// True when e_t <= max_translation [m] and e_r <= max_rotation [rad].
bool IsSuccess(const PoseError& error, double max_translation, double max_rotation);

}  // namespace mapalign
