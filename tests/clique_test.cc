// Tests of the compatibility-graph estimator (and of the 4-DoF solvers it shares with RANSAC) on
// synthetic correspondences whose ground truth is known by construction.
#include "core/estimation/clique.h"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "absl/status/status.h"
#include "core/estimation/correspondence.h"
#include "core/estimation/ransac.h"
#include "core/eval/metrics.h"

namespace mapalign {
namespace {

constexpr double kDeg = M_PI / 180.0;

Eigen::Isometry3d RandomPose(std::mt19937_64& rng, bool yaw_only = false) {
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> offset(-100.0, 100.0);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  if (yaw_only) {
    std::uniform_real_distribution<double> yaw(-M_PI, M_PI);
    pose.linear() = Eigen::AngleAxisd(yaw(rng), Eigen::Vector3d::UnitZ()).toRotationMatrix();
  } else {
    Eigen::Quaterniond q(normal(rng), normal(rng), normal(rng), normal(rng));
    q.normalize();
    pose.linear() = q.toRotationMatrix();
  }
  pose.translation() = Eigen::Vector3d(offset(rng), offset(rng), offset(rng));
  return pose;
}

// A point of a 60 x 60 x 20 m site away from the origin (map-like coordinates).
Eigen::Vector3d RandomPoint(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> xy(-30.0, 30.0);
  std::uniform_real_distribution<double> z(-10.0, 10.0);
  return Eigen::Vector3d(xy(rng), xy(rng), z(rng)) + Eigen::Vector3d(250.0, -90.0, 30.0);
}

// `inliers` pairs target = pose * source + N(0, noise) per axis, then `outliers` pairs whose target
// is a random point of the transformed site; shuffled. weight[i] = 1 for every pair when `weights`.
PointPairs MakePairs(const Eigen::Isometry3d& pose, int inliers, int outliers, double noise,
                     std::uint64_t seed, bool weights = false) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> jitter(0.0, noise);
  PointPairs all;
  for (int i = 0; i < inliers; ++i) {
    const Eigen::Vector3d s = RandomPoint(rng);
    all.source.push_back(s);
    all.target.push_back(pose * s + Eigen::Vector3d(jitter(rng), jitter(rng), jitter(rng)));
  }
  for (int i = 0; i < outliers; ++i) {
    all.source.push_back(RandomPoint(rng));
    all.target.push_back(pose * RandomPoint(rng));
  }
  std::vector<std::size_t> order(all.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), rng);
  PointPairs out;
  for (const std::size_t i : order) {
    out.source.push_back(all.source[i]);
    out.target.push_back(all.target[i]);
    if (weights) out.weight.push_back(1.0);
  }
  return out;
}

// Translation error where the data are (the site centre): e_t at the origin, 270 m away, would
// mostly measure the lever arm of a tiny rotation error.
double SiteError(const Eigen::Isometry3d& estimate, const Eigen::Isometry3d& truth) {
  const Eigen::Vector3d centre(250.0, -90.0, 30.0);
  return (estimate * centre - truth * centre).norm();
}

CliqueParams Params() {
  CliqueParams p;
  p.noise_bound = 0.1;
  p.inlier_threshold = 0.15;
  return p;
}

TEST(CliqueTest, RecoversTransformWith95PercentOutliers) {
  std::mt19937_64 rng(1);
  for (int trial = 0; trial < 5; ++trial) {
    const Eigen::Isometry3d truth = RandomPose(rng);
    const PointPairs pairs = MakePairs(truth, 50, 950, 0.02, 10 + trial);
    auto r = EstimateClique(pairs, Params());
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_FALSE(r->candidates.empty());
    const PoseError e = ComputePoseError(r->candidates[0].T_target_source, truth);
    EXPECT_LT(SiteError(r->candidates[0].T_target_source, truth), 0.03) << "trial " << trial;
    EXPECT_LT(e.rotation, 0.2 * kDeg) << "trial " << trial;
    EXPECT_GE(r->candidates[0].inliers, 48);
    EXPECT_LE(r->candidates[0].inliers, 60);  // a handful of outliers may land within 0.15 m
    EXPECT_GE(r->stats.max_clique, 45);
    EXPECT_TRUE(r->stats.exact);
    EXPECT_EQ(r->stats.vertices, 1000);
  }
}

TEST(CliqueTest, PureOutliersGiveNoStrongCandidate) {
  std::mt19937_64 rng(2);
  const PointPairs pairs = MakePairs(RandomPose(rng), 0, 1000, 0.02, 3);
  auto r = EstimateClique(pairs, Params());
  ASSERT_TRUE(r.ok());
  for (const auto& c : r->candidates) EXPECT_LT(c.inliers, 12);
  EXPECT_LT(r->stats.max_clique, 12);
}

TEST(CliqueTest, BoundedOnALargeSet) {
  // 40 000 correspondences, 95 % outliers: the graph keeps max_correspondences of them (an even
  // stride without weights, the heaviest with), so time and memory do not grow with the input.
  std::mt19937_64 rng(3);
  const Eigen::Isometry3d truth = RandomPose(rng);
  for (const bool weighted : {false, true}) {
    PointPairs pairs = MakePairs(truth, 2000, 38000, 0.02, 4, weighted);
    CliqueParams p = Params();
    p.max_correspondences = 2000;
    auto r = EstimateClique(pairs, p);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r->stats.vertices, 2000);  // the cap bounds the work, whatever the machine
    ASSERT_FALSE(r->candidates.empty());
    const PoseError e = ComputePoseError(r->candidates[0].T_target_source, truth);
    EXPECT_LT(SiteError(r->candidates[0].T_target_source, truth), 0.03);
    EXPECT_LT(e.rotation, 0.2 * kDeg);
    // The re-fit counts inliers among all 40 000 pairs, not only the capped ones.
    EXPECT_GE(r->candidates[0].inliers, 1900);
  }
}

TEST(CliqueTest, WeightsChooseWhichPairsEnterTheGraph) {
  // Only the 30 inliers carry a high weight: a cap of 100 keeps them and finds the pose; the same
  // cap with the weights reversed keeps only outliers and finds nothing.
  std::mt19937_64 rng(5);
  const Eigen::Isometry3d truth = RandomPose(rng);
  PointPairs pairs = MakePairs(truth, 30, 3000, 0.02, 6, true);
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const bool inlier = (truth * pairs.source[i] - pairs.target[i]).norm() < 0.2;
    pairs.weight[i] = inlier ? 2.0 : 1.0;
  }
  CliqueParams p = Params();
  p.max_correspondences = 100;
  auto r = EstimateClique(pairs, p);
  ASSERT_TRUE(r.ok());
  ASSERT_FALSE(r->candidates.empty());
  EXPECT_LT(SiteError(r->candidates[0].T_target_source, truth), 0.05);
  for (double& w : pairs.weight) w = 3.0 - w;
  auto reversed = EstimateClique(pairs, p);
  ASSERT_TRUE(reversed.ok());
  for (const auto& c : reversed->candidates) EXPECT_LT(c.inliers, 10);
}

TEST(CliqueTest, SearchBudgetFallsBackToTheGreedyClique) {
  std::mt19937_64 rng(7);
  const Eigen::Isometry3d truth = RandomPose(rng);
  const PointPairs pairs = MakePairs(truth, 60, 1140, 0.02, 8);
  CliqueParams p = Params();
  p.max_search_nodes = 0;
  auto r = EstimateClique(pairs, p);
  ASSERT_TRUE(r.ok());
  EXPECT_FALSE(r->stats.exact);
  EXPECT_EQ(r->stats.search_nodes, 0);
  ASSERT_FALSE(r->candidates.empty());
  EXPECT_LT(SiteError(r->candidates[0].T_target_source, truth), 0.05);
}

TEST(CliqueTest, ReturnsDistinctCandidatesForTwoPlantedPoses) {
  std::mt19937_64 rng(9);
  const Eigen::Isometry3d a = RandomPose(rng);
  const Eigen::Isometry3d b = RandomPose(rng);
  PointPairs pairs = MakePairs(a, 60, 500, 0.02, 10);
  const PointPairs other = MakePairs(b, 40, 0, 0.02, 11);
  pairs.source.insert(pairs.source.end(), other.source.begin(), other.source.end());
  pairs.target.insert(pairs.target.end(), other.target.begin(), other.target.end());
  auto r = EstimateClique(pairs, Params());
  ASSERT_TRUE(r.ok());
  ASSERT_GE(r->candidates.size(), 2u);
  EXPECT_LT(SiteError(r->candidates[0].T_target_source, a), 0.05);
  EXPECT_LT(SiteError(r->candidates[1].T_target_source, b), 0.05);
  EXPECT_GE(r->candidates[0].inliers, r->candidates[1].inliers);
}

TEST(CliqueTest, SameResultForAnyThreadCount) {
  std::mt19937_64 rng(11);
  const PointPairs pairs = MakePairs(RandomPose(rng), 40, 1500, 0.03, 12);
  CliqueParams p = Params();
  p.threads = 1;
  auto one = EstimateClique(pairs, p);
  p.threads = 2;
  auto two = EstimateClique(pairs, p);
  p.threads = 7;
  auto seven = EstimateClique(pairs, p);
  ASSERT_TRUE(one.ok() && two.ok() && seven.ok());
  for (const auto* other : {&*two, &*seven}) {
    ASSERT_EQ(one->candidates.size(), other->candidates.size());
    EXPECT_EQ(one->stats.edges, other->stats.edges);
    EXPECT_EQ(one->stats.search_nodes, other->stats.search_nodes);
    for (std::size_t i = 0; i < one->candidates.size(); ++i) {
      EXPECT_EQ(one->candidates[i].T_target_source.matrix(),
                other->candidates[i].T_target_source.matrix());
      EXPECT_EQ(one->candidates[i].inlier_indices, other->candidates[i].inlier_indices);
    }
  }
}

TEST(CliqueTest, YawOnlyRecoversYawWith95PercentOutliers) {
  std::mt19937_64 rng(13);
  for (int trial = 0; trial < 3; ++trial) {
    const Eigen::Isometry3d truth = RandomPose(rng, /*yaw_only=*/true);
    const PointPairs pairs = MakePairs(truth, 40, 760, 0.02, 20 + trial);
    CliqueParams p = Params();
    p.yaw_only = true;
    auto r = EstimateClique(pairs, p);
    ASSERT_TRUE(r.ok());
    ASSERT_FALSE(r->candidates.empty());
    const Eigen::Isometry3d& T = r->candidates[0].T_target_source;
    // 4-DoF by construction: the z axis is kept exactly.
    EXPECT_NEAR((T.linear() * Eigen::Vector3d::UnitZ()).z(), 1.0, 1e-12);
    EXPECT_LT(SiteError(T, truth), 0.03);
    EXPECT_LT(ComputePoseError(T, truth).rotation, 0.2 * kDeg);
  }
}

TEST(CliqueTest, YawOnlyToleratesTheStatedTilt) {
  // The source is tilted by 1.5 deg (an IMU error within max_tilt = 2 deg): the 4-DoF clique still
  // holds the inliers and the yaw comes out within a degree.
  std::mt19937_64 rng(15);
  const Eigen::Isometry3d yaw_pose = RandomPose(rng, true);
  Eigen::Isometry3d truth = yaw_pose;
  truth.linear() = yaw_pose.linear() * Eigen::AngleAxisd(1.5 * kDeg, Eigen::Vector3d::UnitX());
  const PointPairs pairs = MakePairs(truth, 60, 540, 0.02, 30);
  CliqueParams p = Params();
  p.yaw_only = true;
  p.noise_bound = 0.3;
  p.inlier_threshold = 0.5;
  auto r = EstimateClique(pairs, p);
  ASSERT_TRUE(r.ok());
  ASSERT_FALSE(r->candidates.empty());
  EXPECT_GE(r->stats.max_clique, 50);
  const PoseError e = ComputePoseError(r->candidates[0].T_target_source, yaw_pose);
  EXPECT_LT(e.rotation, 1.0 * kDeg);
}

TEST(CliqueTest, RejectsBadInput) {
  PointPairs pairs;
  pairs.source = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 1, 0)};
  pairs.target = pairs.source;
  CliqueParams p = Params();
  EXPECT_TRUE(EstimateClique(pairs, p).ok());
  PointPairs mismatched = pairs;
  mismatched.target.pop_back();
  EXPECT_EQ(EstimateClique(mismatched, p).status().code(), absl::StatusCode::kInvalidArgument);
  PointPairs bad_weight = pairs;
  bad_weight.weight = {1.0, 2.0};
  EXPECT_EQ(EstimateClique(bad_weight, p).status().code(), absl::StatusCode::kInvalidArgument);
  bad_weight.weight = {1.0, NAN, 2.0};
  EXPECT_EQ(EstimateClique(bad_weight, p).status().code(), absl::StatusCode::kInvalidArgument);
  PointPairs nan_point = pairs;
  nan_point.source[1].x() = NAN;
  EXPECT_EQ(EstimateClique(nan_point, p).status().code(), absl::StatusCode::kInvalidArgument);
  for (auto edit : std::vector<void (*)(CliqueParams&)>{
           [](CliqueParams& q) { q.noise_bound = 0.0; },
           [](CliqueParams& q) { q.noise_bound = NAN; },
           [](CliqueParams& q) { q.inlier_threshold = -1.0; },
           [](CliqueParams& q) { q.max_correspondences = 2; },
           [](CliqueParams& q) { q.max_search_nodes = -1; },
           [](CliqueParams& q) { q.max_candidates = 0; },
           [](CliqueParams& q) { q.gnc_factor = 1.0; }, [](CliqueParams& q) { q.max_tilt = -0.1; },
           [](CliqueParams& q) { q.threads = -1; }}) {
    CliqueParams q = p;
    edit(q);
    EXPECT_EQ(EstimateClique(pairs, q).status().code(), absl::StatusCode::kInvalidArgument);
  }
  PointPairs two;
  two.source = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1, 0, 0)};
  two.target = two.source;
  auto r = EstimateClique(two, p);
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->candidates.empty());
}

TEST(SolveYawTest, RecoversYawAndTranslationExactly) {
  std::mt19937_64 rng(17);
  const Eigen::Isometry3d truth = RandomPose(rng, true);
  const PointPairs pairs = MakePairs(truth, 20, 0, 0.0, 40);
  const Eigen::Isometry3d T = SolveYaw(pairs);
  EXPECT_LT(SiteError(T, truth), 1e-9);
  EXPECT_LT(ComputePoseError(T, truth).rotation, 1e-7);
  // Weights: zero drops a corrupted pair; the wrong count gives identity.
  PointPairs corrupted = pairs;
  corrupted.target[0] += Eigen::Vector3d(5, 5, 5);
  std::vector<double> w(pairs.size(), 1.0);
  w[0] = 0.0;
  EXPECT_LT(SiteError(SolveYaw(corrupted, {}, w), truth), 1e-9);
  EXPECT_GT(SiteError(SolveYaw(corrupted), truth), 0.1);
  EXPECT_TRUE(
      SolveYaw(pairs, {}, std::vector<double>(3, 1.0)).isApprox(Eigen::Isometry3d::Identity()));
}

TEST(RansacYawTest, TwoPointSamplesRecoverYawWith95PercentOutliers) {
  std::mt19937_64 rng(19);
  const Eigen::Isometry3d truth = RandomPose(rng, true);
  const PointPairs pairs = MakePairs(truth, 50, 950, 0.02, 50);
  RansacParams p;
  p.inlier_threshold = 0.15;
  p.yaw_only = true;
  p.max_iterations = 20000;
  p.threads = 2;
  auto r = EstimateRansac(pairs, p);
  ASSERT_TRUE(r.ok());
  ASSERT_FALSE(r->empty());
  const Eigen::Isometry3d& T = (*r)[0].T_target_source;
  EXPECT_NEAR((T.linear() * Eigen::Vector3d::UnitZ()).z(), 1.0, 1e-12);
  EXPECT_LT(SiteError(T, truth), 0.05);
  EXPECT_LT(ComputePoseError(T, truth).rotation, 0.2 * kDeg);
  // Deterministic for any thread count, as the 3-point mode.
  p.threads = 1;
  auto one = EstimateRansac(pairs, p);
  ASSERT_TRUE(one.ok());
  ASSERT_EQ(one->size(), r->size());
  EXPECT_EQ((*one)[0].T_target_source.matrix(), T.matrix());
  p.max_tilt = -1.0;
  EXPECT_EQ(EstimateRansac(pairs, p).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapalign
