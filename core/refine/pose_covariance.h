// A pose covariance from a least-squares problem's information matrix (kept out of icp.cc: there,
// Eigen's eigen-solver changes GCC 12's inlining of PCL's ICP into a -Wuse-after-free false
// positive).
#pragma once

#include <Eigen/Core>

namespace mapalign {

/// sigma2 * information^-1 for a symmetric positive semi-definite 6x6 information matrix, by
/// eigen-decomposition: along an eigenvector whose eigenvalue is under sigma2 / max_variance (a
/// direction the data do not constrain) the variance is max_variance instead. Symmetric.
Eigen::Matrix<double, 6, 6> CovarianceFromInformation(
    const Eigen::Matrix<double, 6, 6>& information, double sigma2, double max_variance);

}  // namespace mapalign
