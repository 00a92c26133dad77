// Tests of the pose error metrics on rotations and translations with known errors.
#include "core/eval/metrics.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>

namespace mapalign {
namespace {

Eigen::Isometry3d Pose(double angle, const Eigen::Vector3d& axis, const Eigen::Vector3d& t) {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
  pose.translation() = t;
  return pose;
}

TEST(MetricsTest, IdenticalPosesHaveZeroError) {
  const Eigen::Isometry3d pose = Pose(0.7, Eigen::Vector3d(1, 2, 3), Eigen::Vector3d(4, 5, 6));
  const PoseError error = ComputePoseError(pose, pose);
  EXPECT_DOUBLE_EQ(error.translation, 0.0);
  EXPECT_FALSE(std::isnan(error.rotation));  // arccos argument rounds to >= 1: clamped
  EXPECT_NEAR(error.rotation, 0.0, 1e-7);
}

TEST(MetricsTest, QuarterTurnAboutZ) {
  const Eigen::Isometry3d truth = Eigen::Isometry3d::Identity();
  const Eigen::Isometry3d estimate =
      Pose(M_PI / 2, Eigen::Vector3d::UnitZ(), Eigen::Vector3d::Zero());
  const PoseError error = ComputePoseError(estimate, truth);
  EXPECT_NEAR(error.rotation, M_PI / 2, 1e-12);
  EXPECT_NEAR(error.translation, 0.0, 1e-12);
}

TEST(MetricsTest, RotationErrorIsRelativeToTruth) {
  // Both rotated about the same tilted axis: the error is the difference of the angles.
  const Eigen::Vector3d axis(0.2, -1.0, 0.5);
  const PoseError error = ComputePoseError(Pose(1.3, axis, Eigen::Vector3d::Zero()),
                                           Pose(0.4, axis, Eigen::Vector3d::Zero()));
  EXPECT_NEAR(error.rotation, 0.9, 1e-12);
  // About different axes: e_r is the angle of R_gt^T R_est.
  const Eigen::Isometry3d a = Pose(M_PI / 2, Eigen::Vector3d::UnitX(), Eigen::Vector3d::Zero());
  const Eigen::Isometry3d b = Pose(M_PI / 2, Eigen::Vector3d::UnitY(), Eigen::Vector3d::Zero());
  EXPECT_NEAR(ComputePoseError(a, b).rotation, 2.0 * M_PI / 3.0, 1e-12);  // 120 deg
}

TEST(MetricsTest, HalfTurnIsPiAndNotNan) {
  const PoseError error = ComputePoseError(
      Pose(M_PI, Eigen::Vector3d(1, 1, 0), Eigen::Vector3d::Zero()), Eigen::Isometry3d::Identity());
  EXPECT_FALSE(std::isnan(error.rotation));
  EXPECT_NEAR(error.rotation, M_PI, 1e-7);
}

TEST(MetricsTest, TranslationErrorIsEuclideanNorm) {
  const Eigen::Isometry3d truth = Pose(0.3, Eigen::Vector3d::UnitZ(), Eigen::Vector3d(1, 2, 3));
  const Eigen::Isometry3d estimate = Pose(0.3, Eigen::Vector3d::UnitZ(), Eigen::Vector3d(4, 6, 3));
  const PoseError error = ComputePoseError(estimate, truth);
  EXPECT_NEAR(error.translation, 5.0, 1e-12);
  EXPECT_NEAR(error.rotation, 0.0, 1e-7);
}

TEST(MetricsTest, IsSuccessUsesInclusiveThresholds) {
  PoseError error;
  error.translation = 0.5;
  error.rotation = 0.1;
  EXPECT_TRUE(IsSuccess(error, 0.5, 0.1));
  EXPECT_TRUE(IsSuccess(error, 1.0, 0.2));
  EXPECT_FALSE(IsSuccess(error, 0.49, 0.2));
  EXPECT_FALSE(IsSuccess(error, 1.0, 0.09));
}

}  // namespace
}  // namespace mapalign
