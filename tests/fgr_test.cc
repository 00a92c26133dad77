// Tests of Fast Global Registration on synthetic correspondences with known ground truth.
#include "core/estimation/fgr.h"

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
#include "core/eval/metrics.h"

namespace mapalign {
namespace {

constexpr double kDeg = M_PI / 180.0;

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

Eigen::Vector3d RandomPoint(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> box(-25.0, 25.0);
  return Eigen::Vector3d(box(rng), box(rng), box(rng)) + Eigen::Vector3d(-80.0, 250.0, 15.0);
}

struct Scene {
  PointPairs pairs;
  std::vector<bool> inlier;  // ground truth per pair
};

// `inliers` pairs with target = truth * source + N(0, noise) per axis, `outliers` pairs with a
// random target in the same transformed region, shuffled.
Scene MakeScene(const Eigen::Isometry3d& truth, int inliers, int outliers, double noise,
                std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> jitter(0.0, noise);
  Scene raw;
  for (int i = 0; i < inliers + outliers; ++i) {
    const Eigen::Vector3d s = RandomPoint(rng);
    raw.pairs.source.push_back(s);
    if (i < inliers) {
      raw.pairs.target.push_back(truth * s +
                                 Eigen::Vector3d(jitter(rng), jitter(rng), jitter(rng)));
    } else {
      raw.pairs.target.push_back(truth * RandomPoint(rng));
    }
    raw.inlier.push_back(i < inliers);
  }
  std::vector<std::size_t> order(raw.pairs.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), rng);
  Scene scene;
  for (std::size_t i : order) {
    scene.pairs.source.push_back(raw.pairs.source[i]);
    scene.pairs.target.push_back(raw.pairs.target[i]);
    scene.inlier.push_back(raw.inlier[i]);
  }
  return scene;
}

// Enough iterations for the annealing to reach max_correspondence_distance on these ~90 m scenes:
// mu goes from ~(87 m)^2 to (0.1 m)^2, i.e. log(7.6e5) / log(1.4) ~ 40 divisions of 4 iterations.
// (The default 64 iterations stop at a ~7 m kernel; see DefaultScheduleIsCoarseOnLargeScenes.)
FgrParams TestParams() {
  FgrParams params;
  params.inlier_threshold = 0.1;
  params.iterations = 200;
  return params;
}

void ExpectPoseNear(const Eigen::Isometry3d& estimate, const Eigen::Isometry3d& truth,
                    double max_translation, double max_rotation) {
  const PoseError error = ComputePoseError(estimate, truth);
  EXPECT_LE(error.translation, max_translation);
  EXPECT_LE(error.rotation, max_rotation);
}

TEST(FgrTest, RecoversPoseWithEightyPercentOutliers) {
  std::mt19937_64 rng(30);
  for (int trial = 0; trial < 8; ++trial) {
    SCOPED_TRACE(trial);
    const Eigen::Isometry3d truth = RandomPose(rng);
    const Scene scene = MakeScene(truth, 200, 800, 0.01, 900 + trial);
    const absl::StatusOr<Candidate> result = EstimateFgr(scene.pairs, TestParams());
    ASSERT_TRUE(result.ok()) << result.status();
    ExpectPoseNear(result->T_target_source, truth, 0.05, 0.5 * kDeg);
    // The reported inliers are the planted ones (no outlier lands within 10 cm by chance here).
    ASSERT_EQ(result->inliers, static_cast<int>(result->inlier_indices.size()));
    int true_inliers = 0;
    for (int i : result->inlier_indices) true_inliers += scene.inlier[static_cast<std::size_t>(i)];
    EXPECT_GE(true_inliers, 190);
    EXPECT_LE(result->inliers - true_inliers, 2);
    EXPECT_LT(result->inlier_rmse, 0.05);
    EXPECT_TRUE(result->T_target_source.linear().isUnitary(1e-9));
  }
}

TEST(FgrTest, RecoversHalfTurnsAndTilts) {
  // Far from the identity start: half turns about tilted axes and an upside-down pose.
  const Eigen::Vector3d axes[] = {Eigen::Vector3d(0.3, -0.2, 1.0), Eigen::Vector3d(1.0, 0.0, 0.0),
                                  Eigen::Vector3d(-0.5, 0.8, 0.1)};
  int seed = 0;
  for (const Eigen::Vector3d& axis : axes) {
    for (double angle : {179.0 * kDeg, 180.0 * kDeg, 120.0 * kDeg}) {
      SCOPED_TRACE(angle);
      Eigen::Isometry3d truth = Eigen::Isometry3d::Identity();
      truth.linear() = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
      truth.translation() = Eigen::Vector3d(40.0, -10.0, 5.0);
      const Scene scene = MakeScene(truth, 200, 800, 0.01, 1000 + seed++);
      const absl::StatusOr<Candidate> result = EstimateFgr(scene.pairs, TestParams());
      ASSERT_TRUE(result.ok());
      ExpectPoseNear(result->T_target_source, truth, 0.05, 0.5 * kDeg);
    }
  }
}

TEST(FgrTest, WithoutTupleTestOnCleanPairs) {
  std::mt19937_64 rng(31);
  const Eigen::Isometry3d truth = RandomPose(rng);
  const Scene scene = MakeScene(truth, 300, 0, 0.01, 1100);
  FgrParams params = TestParams();
  params.tuple_test = false;
  const absl::StatusOr<Candidate> result = EstimateFgr(scene.pairs, params);
  ASSERT_TRUE(result.ok());
  // 1 cm noise: ~1 cm at the frame origin of a ~90 m scene (GCC's build gave 8 mm, clang's 12 mm).
  ExpectPoseNear(result->T_target_source, truth, 0.02, 0.05 * kDeg);
  EXPECT_EQ(result->inliers, 300);
}

TEST(FgrTest, DefaultScheduleIsCoarseOnLargeScenes) {
  // With the default 64 iterations the kernel only narrows to ~D / 12.5, so surviving outliers
  // still bias the result: right basin, decimetre-level accuracy. This pins that behaviour down
  // (and that the annealing matters: the full schedule must be markedly better).
  std::mt19937_64 rng(32);
  for (int trial = 0; trial < 4; ++trial) {
    SCOPED_TRACE(trial);
    const Eigen::Isometry3d truth = RandomPose(rng);
    const Scene scene = MakeScene(truth, 200, 800, 0.01, 1200 + trial);
    FgrParams params;
    params.inlier_threshold = 0.1;
    const absl::StatusOr<Candidate> coarse = EstimateFgr(scene.pairs, params);
    const absl::StatusOr<Candidate> fine = EstimateFgr(scene.pairs, TestParams());
    ASSERT_TRUE(coarse.ok() && fine.ok());
    ExpectPoseNear(coarse->T_target_source, truth, 2.0, 1.0 * kDeg);
    ExpectPoseNear(fine->T_target_source, truth, 0.05, 0.5 * kDeg);
    EXPECT_GE(fine->inliers, coarse->inliers);
  }
}

TEST(FgrTest, IsDeterministicForASeed) {
  std::mt19937_64 rng(33);
  const Scene scene = MakeScene(RandomPose(rng), 200, 800, 0.01, 1300);
  const absl::StatusOr<Candidate> a = EstimateFgr(scene.pairs, TestParams());
  const absl::StatusOr<Candidate> b = EstimateFgr(scene.pairs, TestParams());
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_TRUE(a->T_target_source.matrix() == b->T_target_source.matrix());
  EXPECT_EQ(a->inlier_indices, b->inlier_indices);
}

TEST(FgrTest, TooFewSurvivorsGiveIdentityWithoutInliers) {
  PointPairs pairs;
  pairs.source = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1, 0, 0)};
  pairs.target = {Eigen::Vector3d(5, 0, 0), Eigen::Vector3d(6, 0, 0)};
  absl::StatusOr<Candidate> result = EstimateFgr(pairs, TestParams());
  ASSERT_TRUE(result.ok());
  EXPECT_TRUE(result->T_target_source.isApprox(Eigen::Isometry3d::Identity()));
  EXPECT_EQ(result->inliers, 0);
  EXPECT_TRUE(result->inlier_indices.empty());

  // Three pairs whose triangles disagree: the tuple test removes all of them.
  pairs.source = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(10, 0, 0), Eigen::Vector3d(0, 10, 0)};
  pairs.target = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(20, 0, 0), Eigen::Vector3d(0, 3, 0)};
  result = EstimateFgr(pairs, TestParams());
  ASSERT_TRUE(result.ok());
  EXPECT_TRUE(result->T_target_source.isApprox(Eigen::Isometry3d::Identity()));
  EXPECT_EQ(result->inliers, 0);
}

TEST(FgrTest, RejectsInvalidInput) {
  std::mt19937_64 rng(34);
  const Scene scene = MakeScene(RandomPose(rng), 50, 0, 0.01, 1400);
  const double nan = std::numeric_limits<double>::quiet_NaN();

  EXPECT_EQ(EstimateFgr(PointPairs{}, TestParams()).status().code(),
            absl::StatusCode::kInvalidArgument);
  PointPairs mismatched = scene.pairs;
  mismatched.source.pop_back();
  EXPECT_EQ(EstimateFgr(mismatched, TestParams()).status().code(),
            absl::StatusCode::kInvalidArgument);
  PointPairs with_nan = scene.pairs;
  with_nan.target[3].x() = nan;
  EXPECT_EQ(EstimateFgr(with_nan, TestParams()).status().code(),
            absl::StatusCode::kInvalidArgument);

  FgrParams params = TestParams();
  params.inlier_threshold = 0.0;
  EXPECT_EQ(EstimateFgr(scene.pairs, params).status().code(), absl::StatusCode::kInvalidArgument);
  params = TestParams();
  params.division_factor = 1.0;
  EXPECT_EQ(EstimateFgr(scene.pairs, params).status().code(), absl::StatusCode::kInvalidArgument);
  params = TestParams();
  params.max_correspondence_distance = -0.1;
  EXPECT_EQ(EstimateFgr(scene.pairs, params).status().code(), absl::StatusCode::kInvalidArgument);
  params = TestParams();
  params.tuple_scale = 1.5;
  EXPECT_EQ(EstimateFgr(scene.pairs, params).status().code(), absl::StatusCode::kInvalidArgument);
  params = TestParams();
  params.annealing_period = 0;
  EXPECT_EQ(EstimateFgr(scene.pairs, params).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapalign
