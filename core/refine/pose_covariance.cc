#include "core/refine/pose_covariance.h"

#include <Eigen/Eigenvalues>

namespace mapalign {

Eigen::Matrix<double, 6, 6> CovarianceFromInformation(
    const Eigen::Matrix<double, 6, 6>& information, double sigma2, double max_variance) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eig(information);
  Eigen::Matrix<double, 6, 1> var;
  for (int k = 0; k < 6; ++k) {
    const double lambda = eig.eigenvalues()(k);
    var(k) = lambda * max_variance > sigma2 ? sigma2 / lambda : max_variance;
  }
  const Eigen::Matrix<double, 6, 6>& V = eig.eigenvectors();
  const Eigen::Matrix<double, 6, 6> cov = V * var.asDiagonal() * V.transpose();
  return 0.5 * (cov + cov.transpose());
}

}  // namespace mapalign
