// RANSAC (Fischler & Bolles 1981) over putative correspondences, with the polygonal edge-length
// pre-rejection of Buch et al., "Pose Estimation using Local Structure-Specific Shape and
// Appearance Context", ICRA 2013: a rigid transform preserves distances, so a 3-sample whose
// source and target triangles have dissimilar edges cannot be all-inlier and is dropped before the
// (expensive) inlier count. Gawel et al. 2017 register with exactly this kind of 3-point RANSAC.
//
// Determinism: iteration i draws its sample from its own generator seeded by (seed, i), iterations
// run in fixed-size batches, and everything that depends on the order of results (best count,
// model pool, early termination) is reduced serially in iteration order after each batch. The
// outcome is therefore a function of the seed alone, whatever the thread count or scheduling.
#include "core/estimation/ransac.h"

#include <omp.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <mutex>
#include <numeric>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/util/hash.h"

namespace mapalign {
namespace {

// Iterations per deterministic batch: the first batch is small, so that easy problems stop early,
// and each following one doubles up to kMaxBatch. Every batch ends in a barrier plus a serial
// reduction; on a loaded machine a barrier can cost a scheduler time slice (ms) when one worker
// was preempted, so hard problems (tens of thousands of iterations) should need few of them.
// A batch never runs past the iteration count required when it starts.
constexpr std::int64_t kFirstBatch = 2048;
constexpr std::int64_t kMaxBatch = 16384;
// Least-squares re-fits per candidate (fit on inliers, recount, repeat): the inlier set of a
// 3-point model is biased by the sample's noise; two or three rounds settle it in practice.
constexpr int kRefitRounds = 3;
// A sample is degenerate when the sine of its triangle's angle at the first vertex,
// |e1 x e2| / (|e1| |e2|), is below ~sin(3 deg): the three points are then nearly collinear and the
// rotation about their common line is decided by noise.
constexpr double kMinSinAngle = 0.05;
// Extra pool slots beyond max_candidates, so that merging and the final re-fit (which can reorder
// models) still leave max_candidates distinct ones to return.
constexpr int kPoolFactor = 4;
constexpr int kPoolExtra = 8;

// Counter-based stream for one RANSAC iteration: no state is shared between iterations, so any
// thread may run any iteration and draw the same sample.
class IterationRng : public SplitMixStream {
 public:
  IterationRng(std::uint64_t seed, std::uint64_t iteration)
      : SplitMixStream(SplitMix64(SplitMix64(seed) ^ iteration)) {}
};

struct Model {
  Eigen::Isometry3d transform = Eigen::Isometry3d::Identity();
  int inliers = 0;
  std::int64_t iteration = 0;  // tie-break: the earlier iteration wins
};

bool Better(const Model& a, const Model& b) {
  return a.inliers != b.inliers ? a.inliers > b.inliers : a.iteration < b.iteration;
}

double RotationAngle(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const double c = ((a.transpose() * b).trace() - 1.0) / 2.0;
  return std::acos(std::clamp(c, -1.0, 1.0));
}

bool Close(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, const RansacParams& params) {
  return (a.translation() - b.translation()).norm() < params.distinct_translation &&
         RotationAngle(a.linear(), b.linear()) < params.distinct_rotation;
}

// Pre-rejection of a 3-sample (Buch et al. 2013) plus degeneracy checks; squared lengths throughout
// (min/max >= r  <=>  min^2 >= r^2 max^2).
bool AcceptSample(const Eigen::Vector3d s[3], const Eigen::Vector3d t[3], double similarity2,
                  double min_edge2) {
  for (int e = 0; e < 3; ++e) {
    const int f = (e + 1) % 3;
    const double ls = (s[e] - s[f]).squaredNorm();
    const double lt = (t[e] - t[f]).squaredNorm();
    const double lo = std::min(ls, lt);
    const double hi = std::max(ls, lt);
    if (lo < min_edge2 || lo < similarity2 * hi) return false;
  }
  // Collinear or coincident points: |e1 x e2|^2 <= sin^2 * |e1|^2 |e2|^2 (also rejects zero edges).
  constexpr double kMinSin2 = kMinSinAngle * kMinSinAngle;
  const Eigen::Vector3d s1 = s[1] - s[0];
  const Eigen::Vector3d s2 = s[2] - s[0];
  if (s1.cross(s2).squaredNorm() <= kMinSin2 * s1.squaredNorm() * s2.squaredNorm()) return false;
  const Eigen::Vector3d t1 = t[1] - t[0];
  const Eigen::Vector3d t2 = t[2] - t[0];
  if (t1.cross(t2).squaredNorm() <= kMinSin2 * t1.squaredNorm() * t2.squaredNorm()) return false;
  return true;
}

// Kabsch on exactly three pairs, without the allocations of SolveRigid (this runs in the hot loop).
Eigen::Isometry3d SolveThree(const Eigen::Vector3d s[3], const Eigen::Vector3d t[3]) {
  const Eigen::Vector3d cs = (s[0] + s[1] + s[2]) / 3.0;
  const Eigen::Vector3d ct = (t[0] + t[1] + t[2]) / 3.0;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (int k = 0; k < 3; ++k) cov.noalias() += (s[k] - cs) * (t[k] - ct).transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d sign(1.0, 1.0, 1.0);
  if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0.0) sign.z() = -1.0;
  Eigen::Isometry3d transform = Eigen::Isometry3d::Identity();
  transform.linear() = svd.matrixV() * sign.asDiagonal() * svd.matrixU().transpose();
  transform.translation() = ct - transform.linear() * cs;
  return transform;
}

int CountInliers(const PointPairs& pairs, const Eigen::Isometry3d& transform, double threshold2) {
  const Eigen::Matrix3d r = transform.linear();
  const Eigen::Vector3d p = transform.translation();
  const std::size_t n = pairs.size();
  int count = 0;
  for (std::size_t i = 0; i < n; ++i) {
    count += ((r * pairs.source[i] + p - pairs.target[i]).squaredNorm() < threshold2) ? 1 : 0;
  }
  return count;
}

std::vector<int> InlierIndices(const PointPairs& pairs, const Eigen::Isometry3d& transform,
                               double threshold2) {
  const Eigen::Matrix3d r = transform.linear();
  const Eigen::Vector3d p = transform.translation();
  std::vector<int> idx;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if ((r * pairs.source[i] + p - pairs.target[i]).squaredNorm() < threshold2) {
      idx.push_back(static_cast<int>(i));
    }
  }
  return idx;
}

// Bounded set of good, mutually distinct models. Insertion is serial and in iteration order, so
// the content is deterministic.
class ModelPool {
 public:
  ModelPool(const RansacParams& params, std::size_t capacity)
      : params_(params), capacity_(capacity) {}

  void Offer(const Model& model) {
    // Merge with the best nearby model: keep whichever has more support.
    int near = -1;
    for (std::size_t k = 0; k < models_.size(); ++k) {
      if (Close(models_[k].transform, model.transform, params_) &&
          (near < 0 || Better(models_[k], models_[static_cast<std::size_t>(near)]))) {
        near = static_cast<int>(k);
      }
    }
    if (near >= 0) {
      Model& existing = models_[static_cast<std::size_t>(near)];
      if (Better(model, existing)) existing = model;
      return;
    }
    if (models_.size() < capacity_) {
      models_.push_back(model);
      return;
    }
    auto worst = std::min_element(models_.begin(), models_.end(),
                                  [](const Model& a, const Model& b) { return Better(b, a); });
    if (Better(model, *worst)) *worst = model;
  }

  const std::vector<Model>& models() const { return models_; }

 private:
  const RansacParams& params_;
  std::size_t capacity_;
  std::vector<Model> models_;
};

// Iterations needed so that an all-inlier sample has been drawn with probability `confidence`
// given the inlier ratio w: N = log(1 - confidence) / log(1 - w^s) for s-point samples (Hartley &
// Zisserman, Sec. 4.7).
std::int64_t RequiredIterations(double inlier_ratio, double confidence, std::int64_t cap,
                                int sample_size) {
  if (confidence >= 1.0) return cap;
  if (inlier_ratio >= 1.0) return 1;
  const double good_sample =
      sample_size == 2 ? inlier_ratio * inlier_ratio : inlier_ratio * inlier_ratio * inlier_ratio;
  if (good_sample <= 0.0) return cap;
  const double denom = std::log1p(-good_sample);
  if (!(denom < 0.0)) return cap;
  const double needed = std::ceil(std::log(1.0 - confidence) / denom);
  if (!(needed < static_cast<double>(cap))) return cap;
  return std::max<std::int64_t>(1, static_cast<std::int64_t>(needed));
}

absl::Status Validate(const PointPairs& pairs, const RansacParams& params) {
  if (pairs.source.size() != pairs.target.size()) {
    return absl::InvalidArgumentError("EstimateRansac: source and target sizes differ");
  }
  if (!pairs.weight.empty() && pairs.weight.size() != pairs.source.size()) {
    return absl::InvalidArgumentError("EstimateRansac: weight size differs from the pair count");
  }
  if (pairs.size() > static_cast<std::size_t>(std::numeric_limits<int>::max())) {
    return absl::InvalidArgumentError("EstimateRansac: too many pairs for int indices");
  }
  if (!(params.inlier_threshold > 0.0) || !std::isfinite(params.inlier_threshold)) {
    return absl::InvalidArgumentError("EstimateRansac: inlier_threshold must be finite and > 0");
  }
  if (params.max_iterations < 1) {
    return absl::InvalidArgumentError("EstimateRansac: max_iterations must be >= 1");
  }
  if (!(params.confidence >= 0.0 && params.confidence <= 1.0)) {
    return absl::InvalidArgumentError("EstimateRansac: confidence must be in [0, 1]");
  }
  if (!(params.edge_similarity >= 0.0 && params.edge_similarity <= 1.0)) {
    return absl::InvalidArgumentError("EstimateRansac: edge_similarity must be in [0, 1]");
  }
  if (!(params.min_sample_edge >= 0.0) || !std::isfinite(params.min_sample_edge)) {
    return absl::InvalidArgumentError("EstimateRansac: min_sample_edge must be finite and >= 0");
  }
  if (params.max_candidates < 1) {
    return absl::InvalidArgumentError("EstimateRansac: max_candidates must be >= 1");
  }
  if (!(params.distinct_translation >= 0.0) || !(params.distinct_rotation >= 0.0)) {
    return absl::InvalidArgumentError("EstimateRansac: distinct_* must be >= 0");
  }
  if (params.threads < 0) {
    return absl::InvalidArgumentError("EstimateRansac: threads must be >= 0");
  }
  if (!(params.max_tilt >= 0.0) || !(params.max_tilt < M_PI / 2)) {
    return absl::InvalidArgumentError("EstimateRansac: max_tilt must be in [0, pi/2)");
  }
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if (!pairs.source[i].allFinite() || !pairs.target[i].allFinite()) {
      return absl::InvalidArgumentError("EstimateRansac: non-finite point in the pairs");
    }
  }
  return absl::OkStatus();
}

// 2-point sample of the 4-DoF model: horizontal edges must agree in length (as Buch et al.'s
// ratio) and the height differences within the noise and the tolerated tilt.
bool AcceptYawSample(const Eigen::Vector3d& ds, const Eigen::Vector3d& dt, double similarity2,
                     double min_edge2, double dz_tol, double sin_tilt) {
  const double ls = ds.head<2>().squaredNorm();
  const double lt = dt.head<2>().squaredNorm();
  const double lo = std::min(ls, lt);
  const double hi = std::max(ls, lt);
  if (lo <= 0.0 || lo < min_edge2 || lo < similarity2 * hi) return false;
  return std::abs(ds.z() - dt.z()) <=
         dz_tol + sin_tilt * std::sqrt(std::max(ds.squaredNorm(), dt.squaredNorm()));
}

// Yaw and translation of two pairs: the yaw turns the horizontal source edge onto the target's,
// the translation maps the source midpoint onto the target midpoint.
Eigen::Isometry3d SolveTwoYaw(const Eigen::Vector3d s[2], const Eigen::Vector3d t[2]) {
  const Eigen::Vector2d a = (s[1] - s[0]).head<2>();
  const Eigen::Vector2d b = (t[1] - t[0]).head<2>();
  const double yaw = std::atan2(a.x() * b.y() - a.y() * b.x(), a.dot(b));
  Eigen::Isometry3d transform = Eigen::Isometry3d::Identity();
  transform.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  transform.translation() = 0.5 * (t[0] + t[1]) - transform.linear() * (0.5 * (s[0] + s[1]));
  return transform;
}

// Least-squares re-fit on the inliers, repeated while the support does not shrink.
Candidate Refit(const PointPairs& pairs, const Model& model, double threshold2, bool yaw_only) {
  Candidate best;
  best.T_target_source = model.transform;
  best.inlier_indices = InlierIndices(pairs, model.transform, threshold2);
  for (int round = 0; round < kRefitRounds && best.inlier_indices.size() >= 3; ++round) {
    const Eigen::Isometry3d refit =
        yaw_only ? SolveYaw(pairs, best.inlier_indices) : SolveRigid(pairs, best.inlier_indices);
    std::vector<int> idx = InlierIndices(pairs, refit, threshold2);
    if (idx.size() < best.inlier_indices.size()) break;
    const bool unchanged = idx == best.inlier_indices;
    best.T_target_source = refit;
    best.inlier_indices = std::move(idx);
    if (unchanged) break;
  }
  best.inliers = static_cast<int>(best.inlier_indices.size());
  double sum2 = 0.0;
  for (int i : best.inlier_indices) {
    const auto k = static_cast<std::size_t>(i);
    sum2 += (best.T_target_source * pairs.source[k] - pairs.target[k]).squaredNorm();
  }
  best.inlier_rmse = best.inliers > 0 ? std::sqrt(sum2 / best.inliers) : 0.0;
  return best;
}

// What every iteration of one EstimateRansac call shares, derived from its params.
struct RansacSetup {
  int threads = 0;
  double threshold2 = 0.0;
  double similarity2 = 0.0;
  double min_edge2 = 0.0;
  std::uint32_t n32 = 0;
  std::int64_t max_iterations = 0;
  bool yaw_only = false;
  int sample_size = 3;
  double dz_tol = 0.0;
  double sin_tilt = 0.0;
};

// The shared settings of a run over `n` pairs.
RansacSetup MakeSetup(std::size_t n, const RansacParams& params) {
  RansacSetup setup;
  setup.threads = params.threads > 0 ? params.threads : omp_get_max_threads();
  setup.threshold2 = params.inlier_threshold * params.inlier_threshold;
  setup.similarity2 = params.edge_similarity * params.edge_similarity;
  setup.min_edge2 = params.min_sample_edge * params.min_sample_edge;
  setup.n32 = static_cast<std::uint32_t>(n);
  setup.max_iterations = static_cast<std::int64_t>(params.max_iterations);
  setup.yaw_only = params.yaw_only;
  setup.sample_size = setup.yaw_only ? 2 : 3;
  setup.dz_tol = 2.0 * params.inlier_threshold;
  setup.sin_tilt = std::sin(params.max_tilt);
  return setup;
}

// Iterations [begin, end) in parallel: appends to *found_out the model of every sample that passes
// pre-rejection and fits at least 3 inliers, in no particular order (*mu guards *found_out).
void RunBatch(const PointPairs& pairs, const RansacParams& params, const RansacSetup& setup,
              std::int64_t begin, std::int64_t end, std::vector<Model>* found_out, std::mutex* mu) {
  // Local copies, so that the parallel region sees the settings as plain constants.
  const int threads = setup.threads;
  const double threshold2 = setup.threshold2;
  const double similarity2 = setup.similarity2;
  const double min_edge2 = setup.min_edge2;
  const std::uint32_t n32 = setup.n32;
  const bool yaw_only = setup.yaw_only;
  const double dz_tol = setup.dz_tol;
  const double sin_tilt = setup.sin_tilt;
  std::vector<Model>& found = *found_out;
  std::mutex& found_mu = *mu;
#pragma omp parallel num_threads(threads)
  {
    // Only the few samples that pass pre-rejection and fit produce a model: collect them per
    // thread and merge after the loop (sorted by iteration, so the order is scheduling-free).
    std::vector<Model> local;
#pragma omp for schedule(dynamic, 64) nowait
    for (std::int64_t it = begin; it < end; ++it) {
      IterationRng rng(params.seed, static_cast<std::uint64_t>(it));
      const std::uint32_t a = rng.Below(n32);
      std::uint32_t b = rng.Below(n32);
      while (b == a) b = rng.Below(n32);
      if (yaw_only) {
        const Eigen::Vector3d s2[2] = {pairs.source[a], pairs.source[b]};
        const Eigen::Vector3d t2[2] = {pairs.target[a], pairs.target[b]};
        if (!AcceptYawSample(s2[1] - s2[0], t2[1] - t2[0], similarity2, min_edge2, dz_tol,
                             sin_tilt)) {
          continue;
        }
        const Eigen::Isometry3d transform = SolveTwoYaw(s2, t2);
        const int inliers = CountInliers(pairs, transform, threshold2);
        if (inliers >= 3) local.push_back({transform, inliers, it});
        continue;
      }
      std::uint32_t c = rng.Below(n32);
      while (c == a || c == b) c = rng.Below(n32);
      const Eigen::Vector3d s[3] = {pairs.source[a], pairs.source[b], pairs.source[c]};
      const Eigen::Vector3d t[3] = {pairs.target[a], pairs.target[b], pairs.target[c]};
      if (!AcceptSample(s, t, similarity2, min_edge2)) continue;
      const Eigen::Isometry3d transform = SolveThree(s, t);
      const int inliers = CountInliers(pairs, transform, threshold2);
      // Fewer than 3: the sample does not even fit itself (dissimilar triangles within the
      // edge ratio tolerance), not a model.
      if (inliers >= 3) local.push_back({transform, inliers, it});
    }
    std::lock_guard<std::mutex> lock(found_mu);
    found.insert(found.end(), local.begin(), local.end());
  }
}

// The batches: each one's models offered to *pool in iteration order, until the iterations for
// `confidence` at the best inlier ratio so far (at most max_iterations) are done.
void SampleModels(const PointPairs& pairs, const RansacParams& params, const RansacSetup& setup,
                  ModelPool* pool) {
  const std::size_t n = pairs.size();
  const std::int64_t max_iterations = setup.max_iterations;
  int best_inliers = 0;
  std::int64_t done = 0;
  std::int64_t required = max_iterations;
  std::int64_t batch = kFirstBatch;
  std::vector<Model> found;  // this batch's models with support, in iteration order
  // Guards `found`: a lock of this call's own, where a named OpenMP critical section would be one
  // lock for every RANSAC running in the process (the server's workers run them concurrently).
  std::mutex found_mu;

  while (done < required) {
    const std::int64_t begin = done;
    const std::int64_t end = begin + std::min(batch, required - done);
    found.clear();
    RunBatch(pairs, params, setup, begin, end, &found, &found_mu);
    std::sort(found.begin(), found.end(),
              [](const Model& x, const Model& y) { return x.iteration < y.iteration; });
    // Serial, in iteration order: deterministic pool content and tie-breaks.
    for (const Model& model : found) {
      best_inliers = std::max(best_inliers, model.inliers);
      pool->Offer(model);
    }
    done = end;
    batch = std::min(2 * batch, kMaxBatch);
    const double ratio = static_cast<double>(best_inliers) / static_cast<double>(n);
    required = std::min(max_iterations,
                        std::max(done, RequiredIterations(ratio, params.confidence, max_iterations,
                                                          setup.sample_size)));
  }
}

// The pooled models re-fitted, with the iteration each came from.
struct Refits {
  std::vector<Candidate> refit;
  std::vector<std::int64_t> origin;
};

// Re-fits every pooled model (independent tasks, so parallel and still deterministic).
Refits RefitModels(const PointPairs& pairs, const std::vector<Model>& models,
                   const RansacSetup& setup) {
  const int threads = setup.threads;
  const double threshold2 = setup.threshold2;
  const bool yaw_only = setup.yaw_only;
  std::vector<Candidate> refit(models.size());
  std::vector<std::int64_t> origin(models.size());
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
  for (std::size_t k = 0; k < models.size(); ++k) {
    refit[k] = Refit(pairs, models[k], threshold2, yaw_only);
    origin[k] = models[k].iteration;
  }
  return {std::move(refit), std::move(origin)};
}

// Up to max_candidates distinct re-fitted candidates of >= 3 inliers, best first (ties to the
// earlier iteration); moves them out of *refits.
std::vector<Candidate> DistinctRefits(const RansacParams& params, Refits* refits) {
  std::vector<Candidate>& refit = refits->refit;
  const std::vector<std::int64_t>& origin = refits->origin;
  std::vector<std::size_t> order(refit.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::sort(order.begin(), order.end(), [&](std::size_t x, std::size_t y) {
    return refit[x].inliers != refit[y].inliers ? refit[x].inliers > refit[y].inliers
                                                : origin[x] < origin[y];
  });

  // Re-fitting can pull models from the same basin together: merge again, best first.
  std::vector<Candidate> out;
  for (std::size_t k : order) {
    if (static_cast<int>(out.size()) >= params.max_candidates) break;
    if (refit[k].inliers < 3) continue;
    const bool duplicate = std::any_of(out.begin(), out.end(), [&](const Candidate& kept) {
      return Close(kept.T_target_source, refit[k].T_target_source, params);
    });
    if (!duplicate) out.push_back(std::move(refit[k]));
  }
  return out;
}

}  // namespace

absl::StatusOr<std::vector<Candidate>> EstimateRansac(const PointPairs& pairs,
                                                      const RansacParams& params) {
  if (absl::Status status = Validate(pairs, params); !status.ok()) return status;
  const std::size_t n = pairs.size();
  if (n < 3) return std::vector<Candidate>{};

  const RansacSetup setup = MakeSetup(n, params);
  ModelPool pool(params,
                 static_cast<std::size_t>(kPoolFactor * params.max_candidates + kPoolExtra));
  SampleModels(pairs, params, setup, &pool);
  Refits refits = RefitModels(pairs, pool.models(), setup);
  return DistinctRefits(params, &refits);
}

}  // namespace mapalign
