// Registration error metrics of Gawel et al. 2017 (Sec. V): translation and rotation error of the
// estimated sub-map pose against the ground truth.
#include "core/eval/metrics.h"

#include <algorithm>
#include <cmath>

namespace mapalign {

PoseError ComputePoseError(const Eigen::Isometry3d& estimate, const Eigen::Isometry3d& truth) {
  PoseError error;
  error.translation = (estimate.translation() - truth.translation()).norm();
  // Rounding can push (trace - 1) / 2 just outside [-1, 1] for near-identical or half-turn
  // rotations; clamping keeps arccos finite (0 or pi) instead of NaN.
  const double c = ((truth.linear().transpose() * estimate.linear()).trace() - 1.0) / 2.0;
  error.rotation = std::acos(std::clamp(c, -1.0, 1.0));
  return error;
}

PoseError ComputePoseErrorAt(const Eigen::Isometry3d& estimate, const Eigen::Isometry3d& truth,
                             const Eigen::Vector3d& at) {
  PoseError error = ComputePoseError(estimate, truth);
  error.translation = (estimate * at - truth * at).norm();
  return error;
}

bool IsSuccess(const PoseError& error, double max_translation, double max_rotation) {
  return error.translation <= max_translation && error.rotation <= max_rotation;
}

}  // namespace mapalign
