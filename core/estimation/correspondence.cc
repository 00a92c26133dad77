// Closed-form rigid alignment of matched point sets.
//
// Both solvers are the Kabsch/Umeyama construction (Umeyama, "Least-squares estimation of
// transformation parameters between two point patterns", PAMI 1991) without the scale term: the
// optimal translation maps the (weighted) source centroid onto the target centroid, and the optimal
// rotation is obtained from the SVD of the cross-covariance of the centred sets. The sign
// correction S = diag(1, 1, det(V U^T)) of Umeyama's Lemma keeps the result a proper rotation even
// when the unconstrained orthogonal optimum is a reflection (planar, nearly collinear or noisy
// data), which a plain V U^T would return.
#include "core/estimation/correspondence.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

namespace mapalign {
namespace {

// Rotation minimising sum w |R (s - cs) - (t - ct)|^2 given the cross-covariance
// H = sum w (s - cs)(t - ct)^T = U D V^T: R = V S U^T (Kabsch; Umeyama's Lemma for the sign S).
Eigen::Matrix3d RotationFromCovariance(const Eigen::Matrix3d& cov) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Matrix3d& u = svd.matrixU();
  const Eigen::Matrix3d& v = svd.matrixV();
  Eigen::Vector3d s(1.0, 1.0, 1.0);
  // The smallest singular value comes last in Eigen's SVD, so flipping that axis changes the
  // objective the least when the orthogonal optimum is a reflection.
  if ((v * u.transpose()).determinant() < 0.0) s.z() = -1.0;
  return v * s.asDiagonal() * u.transpose();
}

Eigen::Isometry3d Compose(const Eigen::Matrix3d& rotation, const Eigen::Vector3d& source_centroid,
                          const Eigen::Vector3d& target_centroid) {
  Eigen::Isometry3d transform = Eigen::Isometry3d::Identity();
  transform.linear() = rotation;
  transform.translation() = target_centroid - rotation * source_centroid;
  return transform;
}

}  // namespace

Eigen::Isometry3d SolveRigid(const PointPairs& pairs, const std::vector<int>& idx) {
  const std::size_t n_all = std::min(pairs.source.size(), pairs.target.size());
  const std::size_t n = idx.empty() ? n_all : idx.size();
  if (n < 3) return Eigen::Isometry3d::Identity();
  auto at = [&](std::size_t k) -> std::size_t {
    return idx.empty() ? k : static_cast<std::size_t>(idx[k]);
  };

  // Two passes (centroids, then centred covariance) instead of the one-pass sum s t^T - n cs ct^T,
  // which loses digits to cancellation when the points are far from the origin (map coordinates).
  Eigen::Vector3d cs = Eigen::Vector3d::Zero();
  Eigen::Vector3d ct = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < n; ++k) {
    cs += pairs.source[at(k)];
    ct += pairs.target[at(k)];
  }
  cs /= static_cast<double>(n);
  ct /= static_cast<double>(n);
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (std::size_t k = 0; k < n; ++k) {
    cov.noalias() += (pairs.source[at(k)] - cs) * (pairs.target[at(k)] - ct).transpose();
  }
  return Compose(RotationFromCovariance(cov), cs, ct);
}

Eigen::Isometry3d SolveRigidWeighted(const PointPairs& pairs, const std::vector<double>& weights) {
  const std::size_t n = std::min(pairs.source.size(), pairs.target.size());
  if (weights.size() != n) return Eigen::Isometry3d::Identity();

  double total = 0.0;
  std::size_t positive = 0;
  Eigen::Vector3d cs = Eigen::Vector3d::Zero();
  Eigen::Vector3d ct = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const double w = weights[i];
    if (!(w > 0.0) || !std::isfinite(w)) continue;  // negative, NaN or infinite weights: ignored
    total += w;
    ++positive;
    cs += w * pairs.source[i];
    ct += w * pairs.target[i];
  }
  if (positive < 3 || !(total > 0.0)) return Eigen::Isometry3d::Identity();
  cs /= total;
  ct /= total;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const double w = weights[i];
    if (!(w > 0.0) || !std::isfinite(w)) continue;
    cov.noalias() += w * (pairs.source[i] - cs) * (pairs.target[i] - ct).transpose();
  }
  return Compose(RotationFromCovariance(cov), cs, ct);
}

Eigen::Isometry3d SolveYaw(const PointPairs& pairs, const std::vector<int>& idx,
                           const std::vector<double>& weights) {
  const std::size_t n_all = std::min(pairs.source.size(), pairs.target.size());
  if (!weights.empty() && weights.size() != n_all) return Eigen::Isometry3d::Identity();
  const std::size_t n = idx.empty() ? n_all : idx.size();
  auto at = [&](std::size_t k) -> std::size_t {
    return idx.empty() ? k : static_cast<std::size_t>(idx[k]);
  };
  auto weight = [&](std::size_t i) {
    if (weights.empty()) return 1.0;
    const double w = weights[i];
    return (w > 0.0 && std::isfinite(w)) ? w : 0.0;
  };
  double total = 0.0;
  std::size_t positive = 0;
  Eigen::Vector3d cs = Eigen::Vector3d::Zero();
  Eigen::Vector3d ct = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t i = at(k);
    const double w = weight(i);
    if (w <= 0.0) continue;
    total += w;
    ++positive;
    cs += w * pairs.source[i];
    ct += w * pairs.target[i];
  }
  if (positive < 2 || !(total > 0.0)) return Eigen::Isometry3d::Identity();
  cs /= total;
  ct /= total;
  // max_theta sum w <R(theta) a, b> over centred xy: theta = atan2(sum w a x b, sum w a . b).
  double sin_sum = 0.0;
  double cos_sum = 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t i = at(k);
    const double w = weight(i);
    if (w <= 0.0) continue;
    const Eigen::Vector2d a = (pairs.source[i] - cs).head<2>();
    const Eigen::Vector2d b = (pairs.target[i] - ct).head<2>();
    sin_sum += w * (a.x() * b.y() - a.y() * b.x());
    cos_sum += w * a.dot(b);
  }
  const double yaw = std::atan2(sin_sum, cos_sum);
  const Eigen::Matrix3d rotation =
      Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return Compose(rotation, cs, ct);
}

}  // namespace mapalign
