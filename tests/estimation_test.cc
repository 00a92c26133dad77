// Tests of the closed-form rigid solvers and of RANSAC, on synthetic correspondences whose ground
// truth is known by construction.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "absl/status/status.h"
#include "core/estimation/correspondence.h"
#include "core/estimation/estimator.h"
#include "core/estimation/ransac.h"
#include "core/eval/metrics.h"

namespace mapalign {
namespace {

constexpr double kDeg = M_PI / 180.0;

// Uniformly distributed rotation (normalised 4D Gaussian) and a translation of up to 100 m: any
// yaw, any tilt.
Eigen::Isometry3d RandomPose(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> offset(-100.0, 100.0);
  Eigen::Quaterniond q(normal(rng), normal(rng), normal(rng), normal(rng));
  q.normalize();
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = q.toRotationMatrix();
  pose.translation() = Eigen::Vector3d(offset(rng), offset(rng), offset(rng));
  return pose;
}

// A point in a 50 m box centred away from the origin (like map coordinates).
Eigen::Vector3d RandomPoint(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> box(-25.0, 25.0);
  return Eigen::Vector3d(box(rng), box(rng), box(rng)) + Eigen::Vector3d(300.0, -120.0, 40.0);
}

struct Planted {
  Eigen::Isometry3d pose;
  int inliers;
};

// Inliers of each planted pose (target = pose * source + N(0, noise) per axis) plus outliers whose
// target is a random point of the same transformed region, shuffled.
PointPairs MakePairs(const std::vector<Planted>& planted, int outliers, double noise,
                     std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> jitter(0.0, noise);
  PointPairs pairs;
  for (const Planted& p : planted) {
    for (int i = 0; i < p.inliers; ++i) {
      const Eigen::Vector3d s = RandomPoint(rng);
      pairs.source.push_back(s);
      pairs.target.push_back(p.pose * s + Eigen::Vector3d(jitter(rng), jitter(rng), jitter(rng)));
    }
  }
  const Eigen::Isometry3d region =
      planted.empty() ? Eigen::Isometry3d::Identity() : planted[0].pose;
  for (int i = 0; i < outliers; ++i) {
    pairs.source.push_back(RandomPoint(rng));
    pairs.target.push_back(region * RandomPoint(rng));
  }
  std::vector<std::size_t> order(pairs.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), rng);
  PointPairs shuffled;
  for (std::size_t i : order) {
    shuffled.source.push_back(pairs.source[i]);
    shuffled.target.push_back(pairs.target[i]);
  }
  return shuffled;
}

void ExpectPoseNear(const Eigen::Isometry3d& estimate, const Eigen::Isometry3d& truth,
                    double max_translation, double max_rotation) {
  const PoseError error = ComputePoseError(estimate, truth);
  EXPECT_LE(error.translation, max_translation);
  EXPECT_LE(error.rotation, max_rotation);
}

// --- SolveRigid / SolveRigidWeighted -----------------------------------------------------------

TEST(SolveRigidTest, RecoversExactTransformFarFromOrigin) {
  std::mt19937_64 rng(1);
  for (int trial = 0; trial < 10; ++trial) {
    Eigen::Isometry3d truth = RandomPose(rng);
    truth.translation() += Eigen::Vector3d(5e5, 5e6, 100.0);  // UTM-like magnitudes
    PointPairs pairs = MakePairs({{truth, 50}}, 0, 0.0, 100 + trial);
    for (auto& s : pairs.source) s += Eigen::Vector3d(4e5, 5e6, 0.0);
    for (std::size_t i = 0; i < pairs.size(); ++i) pairs.target[i] = truth * pairs.source[i];
    // A one-pass covariance (sum s t^T - n cs ct^T) loses ~0.1-1 m here to cancellation; the
    // centred two-pass one stays near double precision (e_r has an arccos floor of ~2e-8).
    const Eigen::Isometry3d estimate = SolveRigid(pairs);
    ExpectPoseNear(estimate, truth, 1e-3, 1e-7);
    EXPECT_NEAR(estimate.linear().determinant(), 1.0, 1e-12);
  }
}

TEST(SolveRigidTest, UsesOnlyTheGivenIndices) {
  std::mt19937_64 rng(2);
  const Eigen::Isometry3d truth = RandomPose(rng);
  PointPairs pairs = MakePairs({{truth, 20}}, 0, 0.0, 7);
  std::vector<int> good;
  for (int i = 0; i < static_cast<int>(pairs.size()); ++i) {
    if (i % 3 == 0) {
      pairs.target[static_cast<std::size_t>(i)] += Eigen::Vector3d(5.0, -3.0, 2.0);
    } else {
      good.push_back(i);
    }
  }
  ExpectPoseNear(SolveRigid(pairs, good), truth, 1e-9, 1e-7);
  const PoseError all = ComputePoseError(SolveRigid(pairs), truth);
  EXPECT_GT(all.translation, 0.1);  // the corrupted pairs do matter when not excluded
}

TEST(SolveRigidTest, FewerThanThreePairsGiveIdentity) {
  PointPairs pairs;
  EXPECT_TRUE(SolveRigid(pairs).isApprox(Eigen::Isometry3d::Identity()));
  pairs.source = {Eigen::Vector3d(1, 2, 3), Eigen::Vector3d(4, 5, 6)};
  pairs.target = {Eigen::Vector3d(7, 2, 3), Eigen::Vector3d(9, 5, 1)};
  EXPECT_TRUE(SolveRigid(pairs).isApprox(Eigen::Isometry3d::Identity()));
  EXPECT_TRUE(SolveRigid(pairs, {0, 1}).isApprox(Eigen::Isometry3d::Identity()));
}

TEST(SolveRigidTest, NeverReturnsAReflection) {
  // Target is the mirror image of a non-planar source: the unconstrained orthogonal optimum is the
  // reflection diag(1, 1, -1), which a Kabsch solver without the sign fix returns.
  std::mt19937_64 rng(3);
  PointPairs pairs;
  for (int i = 0; i < 30; ++i) {
    const Eigen::Vector3d s = RandomPoint(rng);
    pairs.source.push_back(s);
    pairs.target.push_back(Eigen::Vector3d(s.x(), s.y(), -s.z()));
  }
  const Eigen::Isometry3d estimate = SolveRigid(pairs);
  EXPECT_NEAR(estimate.linear().determinant(), 1.0, 1e-9);
  EXPECT_TRUE(estimate.linear().isUnitary(1e-9));
  const std::vector<double> weights(pairs.size(), 2.0);
  EXPECT_NEAR(SolveRigidWeighted(pairs, weights).linear().determinant(), 1.0, 1e-9);
}

TEST(SolveRigidTest, RecoversRotationOfPlanarPoints) {
  // Coplanar points: the covariance has rank 2, the third singular vector's sign is arbitrary.
  std::mt19937_64 rng(4);
  for (int trial = 0; trial < 10; ++trial) {
    const Eigen::Isometry3d truth = RandomPose(rng);
    PointPairs pairs;
    for (int i = 0; i < 20; ++i) {
      Eigen::Vector3d s = RandomPoint(rng);
      s.z() = 3.0;
      pairs.source.push_back(s);
      pairs.target.push_back(truth * s);
    }
    const Eigen::Isometry3d estimate = SolveRigid(pairs);
    ExpectPoseNear(estimate, truth, 1e-8, 1e-7);
    EXPECT_NEAR(estimate.linear().determinant(), 1.0, 1e-12);
  }
}

TEST(SolveRigidWeightedTest, ZeroWeightsExcludeOutliers) {
  std::mt19937_64 rng(5);
  const Eigen::Isometry3d truth = RandomPose(rng);
  PointPairs pairs = MakePairs({{truth, 40}}, 0, 0.0, 9);
  std::vector<double> weights(pairs.size(), 1.0);
  for (std::size_t i = 0; i < pairs.size(); i += 4) {
    pairs.target[i] += Eigen::Vector3d(0.0, 10.0, 0.0);
    weights[i] = 0.0;
  }
  ExpectPoseNear(SolveRigidWeighted(pairs, weights), truth, 1e-9, 1e-7);
}

TEST(SolveRigidWeightedTest, WeightsPullTowardsHeavyPairs) {
  // Two inconsistent halves: the heavier half decides the fit.
  std::mt19937_64 rng(6);
  const Eigen::Isometry3d a = RandomPose(rng);
  const Eigen::Isometry3d b = RandomPose(rng);
  PointPairs pairs = MakePairs({{a, 20}}, 0, 0.0, 10);
  const PointPairs other = MakePairs({{b, 20}}, 0, 0.0, 11);
  pairs.source.insert(pairs.source.end(), other.source.begin(), other.source.end());
  pairs.target.insert(pairs.target.end(), other.target.begin(), other.target.end());
  std::vector<double> weights(40, 1e-9);
  std::fill(weights.begin(), weights.begin() + 20, 1.0);
  ExpectPoseNear(SolveRigidWeighted(pairs, weights), a, 1e-4, 1e-5);
}

TEST(SolveRigidWeightedTest, BadWeightsGiveIdentity) {
  std::mt19937_64 rng(7);
  const PointPairs pairs = MakePairs({{RandomPose(rng), 10}}, 0, 0.0, 12);
  const Eigen::Isometry3d identity = Eigen::Isometry3d::Identity();
  EXPECT_TRUE(SolveRigidWeighted(pairs, std::vector<double>(9, 1.0)).isApprox(identity));
  std::vector<double> two(10, 0.0);
  two[0] = two[1] = 1.0;
  EXPECT_TRUE(SolveRigidWeighted(pairs, two).isApprox(identity));
}

// --- EstimateRansac ----------------------------------------------------------------------------

RansacParams TestParams() {
  RansacParams params;
  params.inlier_threshold = 0.1;
  params.threads = 2;
  return params;
}

// Every returned candidate differs from every other by more than the merge thresholds.
void ExpectDistinct(const std::vector<Candidate>& candidates, const RansacParams& params) {
  for (std::size_t a = 0; a < candidates.size(); ++a) {
    for (std::size_t b = a + 1; b < candidates.size(); ++b) {
      const PoseError d =
          ComputePoseError(candidates[a].T_target_source, candidates[b].T_target_source);
      EXPECT_TRUE(d.translation >= params.distinct_translation ||
                  d.rotation >= params.distinct_rotation)
          << "candidates " << a << " and " << b << " are duplicates";
    }
  }
}

void ExpectConsistent(const PointPairs& pairs, const std::vector<Candidate>& candidates,
                      const RansacParams& params) {
  for (std::size_t k = 0; k < candidates.size(); ++k) {
    const Candidate& c = candidates[k];
    if (k > 0) {
      EXPECT_LE(c.inliers, candidates[k - 1].inliers) << "not sorted by inliers";
    }
    ASSERT_EQ(c.inliers, static_cast<int>(c.inlier_indices.size()));
    int counted = 0;
    for (std::size_t i = 0; i < pairs.size(); ++i) {
      counted +=
          (c.T_target_source * pairs.source[i] - pairs.target[i]).norm() < params.inlier_threshold;
    }
    EXPECT_EQ(counted, c.inliers);
    for (int i : c.inlier_indices) {
      const auto u = static_cast<std::size_t>(i);
      EXPECT_LT((c.T_target_source * pairs.source[u] - pairs.target[u]).norm(),
                params.inlier_threshold);
    }
    EXPECT_TRUE(c.T_target_source.linear().isUnitary(1e-9));
    EXPECT_GE(c.inlier_rmse, 0.0);
    EXPECT_LT(c.inlier_rmse, params.inlier_threshold);
  }
}

TEST(RansacTest, RecoversPoseWithEightyPercentOutliers) {
  std::mt19937_64 rng(20);
  const RansacParams params = TestParams();
  for (int trial = 0; trial < 8; ++trial) {
    SCOPED_TRACE(trial);
    const Eigen::Isometry3d truth = RandomPose(rng);
    const PointPairs pairs = MakePairs({{truth, 200}}, 800, 0.01, 200 + trial);
    const absl::StatusOr<std::vector<Candidate>> result = EstimateRansac(pairs, params);
    ASSERT_TRUE(result.ok()) << result.status();
    ASSERT_FALSE(result->empty());
    const Candidate& best = result->front();
    ExpectPoseNear(best.T_target_source, truth, 0.05, 0.5 * kDeg);
    EXPECT_GE(best.inliers, 190);
    EXPECT_LE(best.inliers, 205);
    ExpectDistinct(*result, params);
    ExpectConsistent(pairs, *result, params);
    EXPECT_LE(static_cast<int>(result->size()), params.max_candidates);
  }
}

TEST(RansacTest, RecoversPoseWithNinetyFivePercentOutliers) {
  std::mt19937_64 rng(21);
  const RansacParams params = TestParams();
  for (int trial = 0; trial < 3; ++trial) {
    SCOPED_TRACE(trial);
    const Eigen::Isometry3d truth = RandomPose(rng);
    const PointPairs pairs = MakePairs({{truth, 200}}, 3800, 0.015, 300 + trial);
    const absl::StatusOr<std::vector<Candidate>> result = EstimateRansac(pairs, params);
    ASSERT_TRUE(result.ok()) << result.status();
    ASSERT_FALSE(result->empty());
    ExpectPoseNear(result->front().T_target_source, truth, 0.05, 0.5 * kDeg);
    EXPECT_GE(result->front().inliers, 190);
    ExpectDistinct(*result, params);
    ExpectConsistent(pairs, *result, params);
  }
}

// Candidates of one call, for exact comparison.
void ExpectIdentical(const std::vector<Candidate>& a, const std::vector<Candidate>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t k = 0; k < a.size(); ++k) {
    EXPECT_EQ(a[k].inliers, b[k].inliers);
    EXPECT_EQ(a[k].inlier_indices, b[k].inlier_indices);
    EXPECT_TRUE(a[k].T_target_source.matrix() == b[k].T_target_source.matrix());
    EXPECT_EQ(a[k].inlier_rmse, b[k].inlier_rmse);
  }
}

TEST(RansacTest, ResultDoesNotDependOnThreadCount) {
  // Many weak planted motions (15 inliers of 300 pairs each) and a fixed budget: which of them are
  // found depends on the exact samples drawn, so this fails if sampling depends on scheduling.
  std::mt19937_64 rng(22);
  std::vector<Planted> planted;
  for (int k = 0; k < 10; ++k) planted.push_back({RandomPose(rng), 15});
  const PointPairs pairs = MakePairs(planted, 150, 0.01, 400);
  RansacParams params = TestParams();
  params.confidence = 1.0;  // run the whole budget
  params.max_iterations = 6000;
  params.max_candidates = 10;
  params.threads = 1;
  const absl::StatusOr<std::vector<Candidate>> one = EstimateRansac(pairs, params);
  params.threads = 2;
  const absl::StatusOr<std::vector<Candidate>> two = EstimateRansac(pairs, params);
  params.threads = 3;
  const absl::StatusOr<std::vector<Candidate>> three = EstimateRansac(pairs, params);
  ASSERT_TRUE(one.ok() && two.ok() && three.ok());
  ASSERT_GE(one->size(), 2u);
  ExpectIdentical(*one, *two);
  ExpectIdentical(*one, *three);

  // The comparison is sensitive: another seed finds another set of motions.
  params.seed += 1;
  const absl::StatusOr<std::vector<Candidate>> reseeded = EstimateRansac(pairs, params);
  ASSERT_TRUE(reseeded.ok());
  bool differs = reseeded->size() != one->size();
  for (std::size_t k = 0; !differs && k < one->size(); ++k) {
    differs = (*reseeded)[k].inlier_indices != (*one)[k].inlier_indices;
  }
  EXPECT_TRUE(differs);
}

TEST(RansacTest, DeterministicOnAHardInstance) {
  std::mt19937_64 rng(28);
  const PointPairs pairs = MakePairs({{RandomPose(rng), 200}}, 3800, 0.015, 401);
  RansacParams params = TestParams();
  params.threads = 1;
  const absl::StatusOr<std::vector<Candidate>> one = EstimateRansac(pairs, params);
  params.threads = 2;
  const absl::StatusOr<std::vector<Candidate>> two = EstimateRansac(pairs, params);
  ASSERT_TRUE(one.ok() && two.ok());
  ASSERT_FALSE(one->empty());
  ExpectIdentical(*one, *two);
}

TEST(RansacTest, SeedChangesSamplingButNotTheAnswer) {
  std::mt19937_64 rng(23);
  const Eigen::Isometry3d truth = RandomPose(rng);
  const PointPairs pairs = MakePairs({{truth, 200}}, 800, 0.01, 500);
  RansacParams params = TestParams();
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    params.seed = seed;
    const absl::StatusOr<std::vector<Candidate>> result = EstimateRansac(pairs, params);
    ASSERT_TRUE(result.ok());
    ASSERT_FALSE(result->empty());
    ExpectPoseNear(result->front().T_target_source, truth, 0.05, 0.5 * kDeg);
  }
}

TEST(RansacTest, ReturnsDistinctCandidatesForTwoPlantedPoses) {
  std::mt19937_64 rng(24);
  for (int trial = 0; trial < 3; ++trial) {
    SCOPED_TRACE(trial);
    const Eigen::Isometry3d first = RandomPose(rng);
    // A second motion close enough that the regions overlap, far enough to be a different answer
    // (e.g. a symmetric structure): 5 m and 30 deg apart.
    Eigen::Isometry3d second = first;
    second.linear() = first.linear() * Eigen::AngleAxisd(30.0 * kDeg, Eigen::Vector3d::UnitZ());
    second.translation() += Eigen::Vector3d(3.0, -4.0, 0.0);
    const PointPairs pairs = MakePairs({{first, 300}, {second, 200}}, 500, 0.01, 600 + trial);
    const RansacParams params = TestParams();
    const absl::StatusOr<std::vector<Candidate>> result = EstimateRansac(pairs, params);
    ASSERT_TRUE(result.ok());
    ASSERT_GE(result->size(), 2u);
    ExpectPoseNear((*result)[0].T_target_source, first, 0.05, 0.5 * kDeg);
    ExpectPoseNear((*result)[1].T_target_source, second, 0.05, 0.5 * kDeg);
    EXPECT_GE((*result)[0].inliers, 290);
    EXPECT_GE((*result)[1].inliers, 190);
    EXPECT_LE((*result)[1].inliers, 210);
    ExpectDistinct(*result, params);
    ExpectConsistent(pairs, *result, params);
  }
}

TEST(RansacTest, MergesNearbyModelsAndHonoursMaxCandidates) {
  std::mt19937_64 rng(25);
  const Eigen::Isometry3d truth = RandomPose(rng);
  const PointPairs pairs = MakePairs({{truth, 300}}, 700, 0.02, 700);
  RansacParams params = TestParams();
  params.max_candidates = 3;
  const absl::StatusOr<std::vector<Candidate>> result = EstimateRansac(pairs, params);
  ASSERT_TRUE(result.ok());
  ASSERT_FALSE(result->empty());
  EXPECT_LE(result->size(), 3u);
  // Only one candidate may describe the planted motion; the rest must be clearly different.
  int near_truth = 0;
  for (const Candidate& c : *result) {
    const PoseError e = ComputePoseError(c.T_target_source, truth);
    near_truth +=
        e.translation < params.distinct_translation && e.rotation < params.distinct_rotation;
  }
  EXPECT_EQ(near_truth, 1);
  ExpectDistinct(*result, params);

  params.max_candidates = 1;
  const absl::StatusOr<std::vector<Candidate>> single = EstimateRansac(pairs, params);
  ASSERT_TRUE(single.ok());
  ASSERT_EQ(single->size(), 1u);
  ExpectPoseNear(single->front().T_target_source, truth, 0.05, 0.5 * kDeg);
}

TEST(RansacTest, RespectsMinSampleEdge) {
  // All inliers lie within 1 m of each other; with min_sample_edge = 5 m no inlier sample passes.
  std::mt19937_64 rng(26);
  const Eigen::Isometry3d truth = RandomPose(rng);
  PointPairs pairs;
  std::uniform_real_distribution<double> small(-0.5, 0.5);
  for (int i = 0; i < 100; ++i) {
    const Eigen::Vector3d s(small(rng), small(rng), small(rng));
    pairs.source.push_back(s);
    pairs.target.push_back(truth * s);
  }
  RansacParams params = TestParams();
  params.max_iterations = 5000;
  absl::StatusOr<std::vector<Candidate>> result = EstimateRansac(pairs, params);
  ASSERT_TRUE(result.ok());
  ASSERT_FALSE(result->empty());
  EXPECT_EQ(result->front().inliers, 100);
  params.min_sample_edge = 5.0;
  result = EstimateRansac(pairs, params);
  ASSERT_TRUE(result.ok());
  EXPECT_TRUE(result->empty());
}

TEST(RansacTest, TooFewPairsGiveEmptyList) {
  PointPairs pairs;
  absl::StatusOr<std::vector<Candidate>> result = EstimateRansac(pairs, TestParams());
  ASSERT_TRUE(result.ok());
  EXPECT_TRUE(result->empty());
  pairs.source = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1, 0, 0)};
  pairs.target = pairs.source;
  result = EstimateRansac(pairs, TestParams());
  ASSERT_TRUE(result.ok());
  EXPECT_TRUE(result->empty());
}

TEST(RansacTest, DegenerateInputGivesNoCandidate) {
  // Collinear correspondences do not determine a rotation: every sample is rejected.
  PointPairs pairs;
  for (int i = 0; i < 50; ++i) {
    pairs.source.emplace_back(i, 0.0, 0.0);
    pairs.target.emplace_back(0.0, i, 0.0);
  }
  const absl::StatusOr<std::vector<Candidate>> result = EstimateRansac(pairs, TestParams());
  ASSERT_TRUE(result.ok());
  EXPECT_TRUE(result->empty());
}

TEST(RansacTest, RejectsInvalidInput) {
  std::mt19937_64 rng(27);
  const PointPairs good = MakePairs({{RandomPose(rng), 20}}, 0, 0.0, 800);
  const double nan = std::numeric_limits<double>::quiet_NaN();

  PointPairs mismatched = good;
  mismatched.target.pop_back();
  EXPECT_EQ(EstimateRansac(mismatched, TestParams()).status().code(),
            absl::StatusCode::kInvalidArgument);
  PointPairs bad_weight = good;
  bad_weight.weight.assign(3, 1.0);
  EXPECT_EQ(EstimateRansac(bad_weight, TestParams()).status().code(),
            absl::StatusCode::kInvalidArgument);
  PointPairs with_nan = good;
  with_nan.source[4].y() = nan;
  EXPECT_EQ(EstimateRansac(with_nan, TestParams()).status().code(),
            absl::StatusCode::kInvalidArgument);
  PointPairs with_inf = good;
  with_inf.target[7].z() = std::numeric_limits<double>::infinity();
  EXPECT_EQ(EstimateRansac(with_inf, TestParams()).status().code(),
            absl::StatusCode::kInvalidArgument);

  for (double threshold : {0.0, -1.0, nan}) {
    RansacParams params = TestParams();
    params.inlier_threshold = threshold;
    EXPECT_EQ(EstimateRansac(good, params).status().code(), absl::StatusCode::kInvalidArgument);
  }
  RansacParams params = TestParams();
  params.max_iterations = 0;
  EXPECT_EQ(EstimateRansac(good, params).status().code(), absl::StatusCode::kInvalidArgument);
  params = TestParams();
  params.confidence = 1.5;
  EXPECT_EQ(EstimateRansac(good, params).status().code(), absl::StatusCode::kInvalidArgument);
  params = TestParams();
  params.max_candidates = 0;
  EXPECT_EQ(EstimateRansac(good, params).status().code(), absl::StatusCode::kInvalidArgument);
  params = TestParams();
  params.threads = -1;
  EXPECT_EQ(EstimateRansac(good, params).status().code(), absl::StatusCode::kInvalidArgument);
  // Mismatched sizes are reported even when there are too few pairs to estimate anything.
  PointPairs tiny;
  tiny.source = {Eigen::Vector3d::Zero()};
  EXPECT_EQ(EstimateRansac(tiny, TestParams()).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapalign

// --- Estimate: one interface over the three estimators ------------------------------------------

namespace mapalign {
namespace {

TEST(EstimateTest, EveryEstimatorAnswersInOneShape) {
  std::mt19937_64 rng(7);
  const Eigen::Isometry3d truth = RandomPose(rng);
  const PointPairs pairs = MakePairs({{truth, 150}}, 150, 0.01, 70);
  RansacParams ransac;
  ransac.max_iterations = 20000;
  FgrParams fgr;
  CliqueParams clique;
  clique.noise_bound = 0.1;
  for (const EstimatorParams& params :
       {EstimatorParams(ransac), EstimatorParams(fgr), EstimatorParams(clique)}) {
    SCOPED_TRACE(EstimatorKindName(KindOf(params)));
    const absl::StatusOr<EstimateResult> r = Estimate(pairs, params);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_FALSE(r->candidates.empty());
    EXPECT_DOUBLE_EQ(r->inlier_threshold, InlierThreshold(params));
    ExpectPoseNear(r->candidates.front().T_target_source, truth, 0.1, 1.0 * kDeg);
    EXPECT_GE(r->candidates.front().inliers, 140);
  }
  EXPECT_DOUBLE_EQ(InlierThreshold(EstimatorParams(ransac)), ransac.inlier_threshold);
  clique.inlier_threshold = 0.0;
  EXPECT_DOUBLE_EQ(InlierThreshold(EstimatorParams(clique)), clique.noise_bound);
}

TEST(EstimateTest, FewerThanThreePairsGiveNoCandidatesAndBadParamsAnError) {
  std::mt19937_64 rng(8);
  const PointPairs two = MakePairs({{RandomPose(rng), 2}}, 0, 0.0, 80);
  for (const EstimatorParams& params :
       {EstimatorParams(RansacParams{}), EstimatorParams(FgrParams{}),
        EstimatorParams(CliqueParams{})}) {
    const absl::StatusOr<EstimateResult> r = Estimate(two, params);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_TRUE(r->candidates.empty());
  }
  RansacParams bad;
  bad.inlier_threshold = -1.0;
  const PointPairs many = MakePairs({{RandomPose(rng), 50}}, 0, 0.0, 81);
  EXPECT_EQ(Estimate(many, bad).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(EstimateTest, KindsParseFromTheirNames) {
  for (const EstimatorKind k :
       {EstimatorKind::kRansac, EstimatorKind::kFgr, EstimatorKind::kClique}) {
    const absl::StatusOr<EstimatorKind> parsed = ParseEstimatorKind(EstimatorKindName(k));
    ASSERT_TRUE(parsed.ok());
    EXPECT_EQ(*parsed, k);
  }
  EXPECT_EQ(KindOf(EstimatorParams(CliqueParams{})), EstimatorKind::kClique);
  EXPECT_EQ(ParseEstimatorKind("teaser").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParseEstimatorKind("").status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapalign
