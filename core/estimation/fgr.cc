// Fast Global Registration (Zhou, Park, Koltun, ECCV 2016), written from the paper's description.
//
// FGR needs no sampling loop: it minimises a robust objective over all putative correspondences,
//   E(T) = sum_i rho(|T p_i - q_i|),  rho(x) = mu x^2 / (mu + x^2)   (scaled Geman-McClure, Eq. 6),
// by the Black-Rangarajan duality (Eq. 7-9): with a line process l_i per correspondence,
// E(T, L) = sum_i l_i |T p_i - q_i|^2 + mu (sqrt(l_i) - 1)^2, whose minimiser in l_i is
// l_i = (mu / (mu + r_i^2))^2. Alternating that closed-form update with one Gauss-Newton step of
// the weighted least-squares problem in T (linearised on SE(3) by a 6-vector twist, Sec. 3.2) gives
// the algorithm. Graduated non-convexity (Sec. 3.3) starts with a wide kernel (mu = D^2), where E
// is close to least squares and has a broad basin, and narrows it step by step, so no initial
// guess is needed. The tuple test (Sec. 3, "Correspondences") removes most outliers first.
#include "core/estimation/fgr.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/util/hash.h"

namespace mapalign {
namespace {

// Tuple trials per correspondence: the bound on the tuple test's sampling loop (see FgrParams).
constexpr std::int64_t kTrialsPerPair = 100;
// Stop once the kernel reached its final width and the twist update is below this (normalised
// units, i.e. relative to the extent of the point sets): further steps change nothing measurable.
constexpr double kConvergedStep = 1e-12;

absl::Status Validate(const PointPairs& pairs, const FgrParams& params) {
  if (pairs.source.empty() && pairs.target.empty()) {
    return absl::InvalidArgumentError("EstimateFgr: no correspondences");
  }
  if (pairs.source.size() != pairs.target.size()) {
    return absl::InvalidArgumentError("EstimateFgr: source and target sizes differ");
  }
  if (!pairs.weight.empty() && pairs.weight.size() != pairs.source.size()) {
    return absl::InvalidArgumentError("EstimateFgr: weight size differs from the pair count");
  }
  if (pairs.size() > static_cast<std::size_t>(std::numeric_limits<int>::max())) {
    return absl::InvalidArgumentError("EstimateFgr: too many pairs for int indices");
  }
  if (!(params.tuple_scale > 0.0 && params.tuple_scale <= 1.0)) {
    return absl::InvalidArgumentError("EstimateFgr: tuple_scale must be in (0, 1]");
  }
  if (params.tuple_test && params.max_tuples < 1) {
    return absl::InvalidArgumentError("EstimateFgr: max_tuples must be >= 1");
  }
  if (!(params.division_factor > 1.0) || !std::isfinite(params.division_factor)) {
    return absl::InvalidArgumentError("EstimateFgr: division_factor must be finite and > 1");
  }
  if (!(params.max_correspondence_distance > 0.0) ||
      !std::isfinite(params.max_correspondence_distance)) {
    return absl::InvalidArgumentError(
        "EstimateFgr: max_correspondence_distance must be finite and > 0");
  }
  if (params.iterations < 0 || params.annealing_period < 1) {
    return absl::InvalidArgumentError(
        "EstimateFgr: iterations must be >= 0 and annealing_period >= 1");
  }
  if (!(params.inlier_threshold > 0.0) || !std::isfinite(params.inlier_threshold)) {
    return absl::InvalidArgumentError("EstimateFgr: inlier_threshold must be finite and > 0");
  }
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if (!pairs.source[i].allFinite() || !pairs.target[i].allFinite()) {
      return absl::InvalidArgumentError("EstimateFgr: non-finite point in the pairs");
    }
  }
  return absl::OkStatus();
}

// Tuple test (Sec. 3): a rigid motion preserves distances, so three correspondences whose source
// and target triangles differ by more than the ratio tau in any edge cannot all be inliers.
// Triples are drawn until max_tuples pass or kTrialsPerPair * n were tried; the surviving
// correspondences are returned once each, in index order.
std::vector<int> TupleTest(const PointPairs& pairs, const FgrParams& params) {
  const std::size_t n = pairs.size();
  std::vector<char> keep(n, 0);
  const auto n32 = static_cast<std::uint32_t>(n);
  const double tau2 = params.tuple_scale * params.tuple_scale;
  const std::int64_t trials = kTrialsPerPair * static_cast<std::int64_t>(n);
  SplitMixStream rng(params.seed);
  int accepted = 0;
  for (std::int64_t trial = 0; trial < trials && accepted < params.max_tuples; ++trial) {
    const std::uint32_t idx[3] = {rng.Below(n32), rng.Below(n32), rng.Below(n32)};
    if (idx[0] == idx[1] || idx[1] == idx[2] || idx[0] == idx[2]) continue;
    bool ok = true;
    for (int e = 0; e < 3 && ok; ++e) {
      const std::uint32_t a = idx[e];
      const std::uint32_t b = idx[(e + 1) % 3];
      const double ls = (pairs.source[a] - pairs.source[b]).squaredNorm();
      const double lt = (pairs.target[a] - pairs.target[b]).squaredNorm();
      // tau < ls / lt < 1 / tau, on squared lengths; coincident points (0 > 0) fail.
      ok = std::min(ls, lt) > tau2 * std::max(ls, lt);
    }
    if (!ok) continue;
    ++accepted;
    for (std::uint32_t k : idx) keep[k] = 1;
  }
  std::vector<int> out;
  for (std::size_t i = 0; i < n; ++i) {
    if (keep[i] != 0) out.push_back(static_cast<int>(i));
  }
  return out;
}

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return m;
}

// The correspondences the optimisation uses: the tuple test's survivors, or all of them when the
// test is off or there are fewer than 3.
std::vector<int> KeptPairs(const PointPairs& pairs, const FgrParams& params) {
  const std::size_t n = pairs.size();
  std::vector<int> kept;
  if (params.tuple_test && n >= 3) {
    kept = TupleTest(pairs, params);
  } else {
    kept.resize(n);
    for (std::size_t i = 0; i < n; ++i) kept[i] = static_cast<int>(i);
  }
  return kept;
}

// The kept correspondences in normalised units, p[k] (source) and q[k] (target), and how to undo
// that: each set's centroid (cs, ct) and their common extent; lo and hi bound the q.
struct NormalisedPairs {
  Eigen::Vector3d cs = Eigen::Vector3d::Zero();
  Eigen::Vector3d ct = Eigen::Vector3d::Zero();
  double extent = 0.0;
  std::vector<Eigen::Vector3d> p;
  std::vector<Eigen::Vector3d> q;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
};

// Conditioning (the paper normalises scale): centre each set on its own centroid and divide by
// one common extent, so that the twist's rotation and translation parts have similar magnitude
// and the Gauss-Newton normal equations are well scaled whatever the map coordinates are.
NormalisedPairs Normalise(const PointPairs& pairs, const std::vector<int>& kept) {
  const std::size_t m = kept.size();
  NormalisedPairs out;
  Eigen::Vector3d& cs = out.cs;
  Eigen::Vector3d& ct = out.ct;
  for (int i : kept) {
    cs += pairs.source[static_cast<std::size_t>(i)];
    ct += pairs.target[static_cast<std::size_t>(i)];
  }
  cs /= static_cast<double>(m);
  ct /= static_cast<double>(m);
  double& extent = out.extent;
  for (int i : kept) {
    extent = std::max(extent, (pairs.source[static_cast<std::size_t>(i)] - cs).norm());
    extent = std::max(extent, (pairs.target[static_cast<std::size_t>(i)] - ct).norm());
  }
  if (!(extent > 0.0)) extent = 1.0;  // all points coincide: nothing to normalise
  out.p.resize(m);
  out.q.resize(m);
  for (std::size_t k = 0; k < m; ++k) {
    const auto i = static_cast<std::size_t>(kept[k]);
    out.p[k] = (pairs.source[i] - cs) / extent;
    out.q[k] = (pairs.target[i] - ct) / extent;
    out.lo = out.lo.cwiseMin(out.q[k]);
    out.hi = out.hi.cwiseMax(out.q[k]);
  }
  return out;
}

// One Gauss-Newton step on sum_i l_i |r_i|^2 with the line processes l_i held at their optimum
// for the current T = (rotation, translation) and kernel width mu (Eq. 9), with a left-multiplied
// twist xi = (omega, v): r_i(xi) ~ r_i + [-[x_i]_x  I] xi, x_i = R p_i + t. False (and *xi
// unset) when the normal equations cannot be solved.
bool GaussNewtonStep(const NormalisedPairs& pairs, const Eigen::Matrix3d& rotation,
                     const Eigen::Vector3d& translation, double mu,
                     Eigen::Matrix<double, 6, 1>* xi) {
  Eigen::Matrix<double, 6, 6> jtj = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> jtr = Eigen::Matrix<double, 6, 1>::Zero();
  for (std::size_t k = 0; k < pairs.p.size(); ++k) {
    const Eigen::Vector3d x = rotation * pairs.p[k] + translation;
    const Eigen::Vector3d r = x - pairs.q[k];
    const double s = mu / (mu + r.squaredNorm());
    const double l = s * s;
    Eigen::Matrix<double, 3, 6> j;
    j.leftCols<3>() = -Skew(x);
    j.rightCols<3>().setIdentity();
    jtj.noalias() += l * j.transpose() * j;
    jtr.noalias() += l * j.transpose() * r;
  }
  const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(jtj);
  if (ldlt.info() != Eigen::Success) return false;
  *xi = -ldlt.solve(jtr);
  return true;
}

// Graduated non-convexity (Sec. 3.3) from identity ("centroids aligned"): the normalised-frame
// transform q ~ R p + t into *rotation and *translation.
void Optimise(const NormalisedPairs& pairs, const FgrParams& params, Eigen::Matrix3d* rotation,
              Eigen::Vector3d* translation) {
  // mu from D^2 (D: diameter of the target set, bounded here by its bounding-box diagonal) down
  // to the final kernel width, all in normalised units.
  const double mu_final = std::pow(params.max_correspondence_distance / pairs.extent, 2);
  double mu = std::max((pairs.hi - pairs.lo).squaredNorm(), mu_final);
  *rotation = Eigen::Matrix3d::Identity();
  *translation = Eigen::Vector3d::Zero();
  for (int it = 0; it < params.iterations; ++it) {
    if (it > 0 && it % params.annealing_period == 0) {
      mu = std::max(mu / params.division_factor, mu_final);
    }
    Eigen::Matrix<double, 6, 1> xi;
    if (!GaussNewtonStep(pairs, *rotation, *translation, mu, &xi)) break;
    if (!xi.allFinite()) break;  // rank-deficient (e.g. collinear survivors): keep the last T
    const Eigen::Vector3d omega = xi.head<3>();
    const double angle = omega.norm();
    const Eigen::Matrix3d step = angle > 0.0
                                     ? Eigen::AngleAxisd(angle, omega / angle).toRotationMatrix()
                                     : Eigen::Matrix3d::Identity();
    *rotation = step * *rotation;
    *translation = step * *translation + xi.tail<3>();
    if (mu <= mu_final && xi.squaredNorm() < kConvergedStep * kConvergedStep) break;
  }
}

// The pairs within `inlier_threshold` under result->T_target_source: their indices, count and
// RMSE into *result.
void CountInliers(const PointPairs& pairs, double inlier_threshold, Candidate* result) {
  const double threshold2 = inlier_threshold * inlier_threshold;
  double sum2 = 0.0;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const double e2 = (result->T_target_source * pairs.source[i] - pairs.target[i]).squaredNorm();
    if (e2 < threshold2) {
      result->inlier_indices.push_back(static_cast<int>(i));
      sum2 += e2;
    }
  }
  result->inliers = static_cast<int>(result->inlier_indices.size());
  result->inlier_rmse = result->inliers > 0 ? std::sqrt(sum2 / result->inliers) : 0.0;
}

}  // namespace

absl::StatusOr<Candidate> EstimateFgr(const PointPairs& pairs, const FgrParams& params) {
  if (absl::Status status = Validate(pairs, params); !status.ok()) return status;
  const std::vector<int> kept = KeptPairs(pairs, params);
  if (kept.size() < 3) return Candidate{};
  const NormalisedPairs normalised = Normalise(pairs, kept);
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  Optimise(normalised, params, &rotation, &translation);

  // Back to input coordinates: q = (t_in - ct) / e and p = (s_in - cs) / e give
  // t_in = R s_in + (e t + ct - R cs).
  Candidate result;
  result.T_target_source.linear() = rotation;
  result.T_target_source.translation() =
      normalised.extent * translation + normalised.ct - rotation * normalised.cs;
  CountInliers(pairs, params.inlier_threshold, &result);
  return result;
}

}  // namespace mapalign
