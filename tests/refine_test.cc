// ICP refinement and overlap scoring against a map surface; the synthetic scene generator.
#include <gtest/gtest.h>
#include <pcl/registration/icp.h>

#include <cmath>
#include <limits>
#include <vector>

#include "core/cloud/filters.h"
#include "core/eval/metrics.h"
#include "core/refine/cycle_convergence.h"
#include "core/refine/icp.h"
#include "core/sim/scene.h"

namespace mapalign {
namespace {

class RefineTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SceneParams p;
    p.extent = 20.0;
    p.objects = 15;
    p.layout_seed = 4;
    cloud_ = *VoxelDownsample(**MakeStructuredScene(p), 0.15);
    NormalParams np;
    np.radius = 0.4;
    auto normals = EstimateNormals(cloud_, np);
    ASSERT_TRUE(normals.ok());
    auto surface = MapSurface::Build(cloud_, *normals);
    ASSERT_TRUE(surface.ok()) << surface.status();
    surface_ = *surface;
  }
  CloudPtr cloud_;
  std::shared_ptr<const MapSurface> surface_;
};

TEST_F(RefineTest, IcpRemovesASmallPerturbation) {
  Eigen::Isometry3d delta = Eigen::Isometry3d::Identity();
  delta.linear() = Eigen::AngleAxisd(0.04, Eigen::Vector3d(0.3, 0.2, 1.0).normalized()).matrix();
  delta.translation() = Eigen::Vector3d(0.15, -0.1, 0.05);
  IcpParams p;
  p.max_correspondence_distance = 0.6;
  auto r = surface_->Refine(*cloud_, delta, p);
  ASSERT_TRUE(r.ok()) << r.status();
  const PoseError e = ComputePoseError(r->T_target_source, Eigen::Isometry3d::Identity());
  EXPECT_LT(e.translation, 0.02);
  EXPECT_LT(e.rotation, 0.2 * M_PI / 180.0);
  // The result is a rigid transform.
  EXPECT_NEAR(r->T_target_source.linear().determinant(), 1.0, 1e-9);
}

TEST_F(RefineTest, StopsWhenThePoseLeavesTheRegion) {
  Eigen::Isometry3d start = Eigen::Isometry3d::Identity();
  start.translation() = Eigen::Vector3d(0.3, -0.2, 0.1);
  for (bool point_to_plane : {true, false}) {
    for (double fine : {0.0, 0.3}) {
      IcpParams p;
      p.max_correspondence_distance = 0.6;
      p.fine_correspondence_distance = fine;
      p.point_to_plane = point_to_plane;
      p.threads = 1;
      auto free = surface_->Refine(*cloud_, start, p);
      ASSERT_TRUE(free.ok()) << free.status();
      EXPECT_FALSE(free->left_region);
      // A region that holds everywhere: the same pose, bit for bit.
      IcpParams everywhere = p;
      everywhere.region = [](const Eigen::Isometry3d&) { return true; };
      auto same = surface_->Refine(*cloud_, start, everywhere);
      ASSERT_TRUE(same.ok()) << same.status();
      EXPECT_FALSE(same->left_region);
      EXPECT_TRUE(same->T_target_source.matrix() == free->T_target_source.matrix());
      EXPECT_EQ(same->converged, free->converged);
      // The region ends 5 cm from the start: ICP (which moves the pose ~0.37 m to the truth) stops
      // at the first pose past it, reports it, and does not converge.
      IcpParams near = p;
      int seen = 0;
      near.region = [&](const Eigen::Isometry3d& T) {
        ++seen;
        return (T.translation() - start.translation()).norm() <= 0.05;
      };
      auto stopped = surface_->Refine(*cloud_, start, near);
      ASSERT_TRUE(stopped.ok()) << stopped.status();
      EXPECT_TRUE(stopped->left_region);
      EXPECT_FALSE(stopped->converged);
      EXPECT_GT((stopped->T_target_source.translation() - start.translation()).norm(), 0.05);
      EXPECT_LT((stopped->T_target_source.translation() - start.translation()).norm(), 0.3);
      EXPECT_GE(seen, 1);
      EXPECT_LT(seen, 30);
    }
  }
}

TEST_F(RefineTest, TheSamePoseOnAnyNumberOfThreads) {
  // The correspondence search runs on `threads` cores, or on the calling thread inside a parallel
  // region; the correspondences and hence the pose must not depend on it, bit for bit.
  Eigen::Isometry3d delta = Eigen::Isometry3d::Identity();
  delta.linear() = Eigen::AngleAxisd(0.05, Eigen::Vector3d(0.1, 0.4, 1.0).normalized()).matrix();
  delta.translation() = Eigen::Vector3d(-0.2, 0.1, 0.04);
  for (bool point_to_plane : {true, false}) {
    IcpParams p;
    p.max_correspondence_distance = 0.6;
    p.fine_correspondence_distance = 0.2;
    p.point_to_plane = point_to_plane;
    p.threads = 1;
    auto one = surface_->Refine(*cloud_, delta, p);
    ASSERT_TRUE(one.ok()) << one.status();
    for (int threads : {2, 3}) {
      p.threads = threads;
      auto many = surface_->Refine(*cloud_, delta, p);
      ASSERT_TRUE(many.ok()) << many.status();
      EXPECT_TRUE(many->T_target_source.matrix() == one->T_target_source.matrix()) << threads;
    }
    std::vector<Eigen::Matrix4d> nested(2);
#pragma omp parallel for num_threads(2)
    for (int i = 0; i < 2; ++i) {
      auto r = surface_->Refine(*cloud_, delta, p);
      if (r.ok()) nested[i] = r->T_target_source.matrix();
    }
    for (const Eigen::Matrix4d& m : nested) EXPECT_TRUE(m == one->T_target_source.matrix());
  }
}

// Refine's correspondence search is its own (one FLANN batch query on all cores); PCL's ICP with
// its own CorrespondenceEstimation on the same clouds must end at the same pose, bit for bit.
TEST_F(RefineTest, EqualsPclsOwnIcpBitForBit) {
  using PointN = pcl::PointNormal;
  NormalParams np;
  np.radius = 0.4;
  NormalCloudPtr normals = *EstimateNormals(cloud_, np);
  auto target = std::make_shared<pcl::PointCloud<PointN>>();
  for (std::size_t i = 0; i < cloud_->size(); ++i) {
    if (!std::isfinite((*normals)[i].normal_x)) continue;  // as MapSurface::Build
    PointN p;
    p.getVector3fMap() = (*cloud_)[i].getVector3fMap();
    p.getNormalVector3fMap() = (*normals)[i].getNormalVector3fMap();
    p.curvature = (*normals)[i].curvature;
    target->push_back(p);
  }
  auto source = std::make_shared<pcl::PointCloud<PointN>>();
  for (std::size_t i = 0; i < cloud_->size(); i += 3) {
    PointN p;
    p.getVector3fMap() = (*cloud_)[i].getVector3fMap();
    p.normal_x = p.normal_y = p.normal_z = 0.0f;
    source->push_back(p);
  }
  Cloud source_xyz;
  for (const PointN& p : *source) source_xyz.push_back(PointT(p.x, p.y, p.z));
  Eigen::Isometry3d init = Eigen::Isometry3d::Identity();
  init.linear() = Eigen::AngleAxisd(0.03, Eigen::Vector3d(0.2, -0.3, 1.0).normalized()).matrix();
  init.translation() = Eigen::Vector3d(0.12, 0.05, -0.04);
  IcpParams p;
  p.max_correspondence_distance = 0.5;
  auto ours = surface_->Refine(source_xyz, init, p);
  ASSERT_TRUE(ours.ok()) << ours.status();

  pcl::IterativeClosestPointWithNormals<PointN, PointN> icp;
  icp.setInputSource(source);
  icp.setInputTarget(target);
  icp.setMaxCorrespondenceDistance(p.max_correspondence_distance);
  icp.setMaximumIterations(p.max_iterations);
  icp.setTransformationEpsilon(p.transformation_epsilon);
  pcl::PointCloud<PointN> aligned;
  icp.align(aligned, init.matrix().cast<float>());
  const Eigen::Matrix4d m = icp.getFinalTransformation().cast<double>();
  // Refine's re-orthonormalisation of the float result.
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m.topLeftCorner<3, 3>(),
                                        Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d r = svd.matrixU() * svd.matrixV().transpose();
  ASSERT_GT(r.determinant(), 0.0);
  EXPECT_TRUE(ours->T_target_source.linear() == r);
  EXPECT_TRUE(ours->T_target_source.translation() == Eigen::Vector3d(m.topRightCorner<3, 1>()));
  EXPECT_GT((ours->T_target_source.translation() - init.translation()).norm(), 0.05);  // it moved
}

// CycleAwareConvergence, driven as PCL's ICP drives it: the iteration count and this step's
// transformation by reference, one hasConverged() per iteration.
struct ConvergenceDriver {
  int iterations = 0;
  Eigen::Matrix4f step = Eigen::Matrix4f::Identity();
  pcl::Correspondences pairs{pcl::Correspondence(0, 0, 1.0f)};
  CycleAwareConvergence criteria{iterations, step, pairs};

  ConvergenceDriver() {
    criteria.setMaximumIterations(30);
    criteria.setTranslationThreshold(1e-6);  // as IcpParams' transformation_epsilon
    criteria.setRotationThreshold(1.0 - 1e-6);
    criteria.setRelativeMSE(-std::numeric_limits<double>::max());  // as PCL's ICP
  }
  // Runs steps until converged; the iteration it stopped at.
  int Run(const std::vector<Eigen::Matrix4f>& steps) {
    iterations = 0;
    for (std::size_t i = 0;; ++i) {
      step = steps[i % steps.size()];
      ++iterations;
      pairs[0].distance = 1.0f + 0.01f * iterations;  // the MSE keeps changing
      if (criteria.hasConverged()) return iterations;
    }
  }
};

Eigen::Matrix4f Shift(float x, float yaw) {
  Eigen::Matrix4f m = Eigen::Matrix4f::Identity();
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisf(yaw, Eigen::Vector3f::UnitZ()).matrix();
  m(0, 3) = x;
  return m;
}

TEST(CycleAwareConvergenceTest, StopsWhenThePoseComesBack) {
  ConvergenceDriver d;
  // There and back: at the start again after 2 steps.
  EXPECT_EQ(d.Run({Shift(0.05f, 0.002f), Shift(0.05f, 0.002f).inverse()}), 2);
  EXPECT_EQ(d.criteria.getConvergenceState(),
            pcl::registration::DefaultConvergenceCriteria<float>::CONVERGENCE_CRITERIA_TRANSFORM);
  // A cycle of three poses after a first move: back at the first pose after step 4.
  const Eigen::Matrix4f a = Shift(0.04f, 0.0f), b = Shift(-0.02f, 0.003f);
  EXPECT_EQ(d.Run({Shift(0.3f, 0.0f), a, b, (b * a).inverse(), a, b, (b * a).inverse()}), 4);
  // Again in a second align(): the history starts anew.
  EXPECT_EQ(d.Run({Shift(0.05f, 0.0f), Shift(0.05f, 0.0f).inverse()}), 2);
}

TEST(CycleAwareConvergenceTest, KeepsGoingWhileThePoseMoves) {
  ConvergenceDriver d;
  // A steady slide never comes back: PCL's iteration limit ends it.
  EXPECT_EQ(d.Run({Shift(0.02f, 0.0005f)}), 30);
  EXPECT_EQ(d.criteria.getConvergenceState(),
            pcl::registration::DefaultConvergenceCriteria<float>::CONVERGENCE_CRITERIA_ITERATIONS);
  // A cycle longer than the history is not seen either.
  std::vector<Eigen::Matrix4f> ring(CycleAwareConvergence::kHistory + 2, Shift(0.02f, 0.0f));
  ring.back() = Shift(-0.02f * (ring.size() - 1), 0.0f);
  EXPECT_EQ(d.Run(ring), 30);
  // A step within the thresholds is PCL's own convergence.
  EXPECT_EQ(d.Run({Shift(0.05f, 0.0f), Shift(0.0005f, 0.0f)}), 2);
}

TEST_F(RefineTest, ScoreIsFullOnItselfAndLowWhenShifted) {
  const OverlapScore same = surface_->Score(*cloud_, Eigen::Isometry3d::Identity(), 0.05);
  EXPECT_NEAR(same.overlap, 1.0, 0.02);
  EXPECT_LT(same.rmse, 0.01);
  Eigen::Isometry3d far = Eigen::Isometry3d::Identity();
  far.translation() = Eigen::Vector3d(0, 0, 30.0);
  EXPECT_EQ(surface_->Score(*cloud_, far, 0.05).matched, 0);
}

// Score's counts against a brute-force nearest neighbour: the search is bounded by the distances
// it counts, and a point exactly at a bound is still counted.
TEST(Score, EqualsABruteForceNearestNeighbour) {
  auto map = std::make_shared<Cloud>();
  auto normals = std::make_shared<NormalCloud>();
  for (int i = 0; i < 30; ++i) {  // a plane at z = 0 and a wall at x = 0, 1 m apart
    for (int j = 0; j < 30; ++j) {
      map->push_back(PointT(1.0f * i, 1.0f * j, 0.0f));
      normals->push_back(pcl::Normal(0.0f, 0.0f, 1.0f));
      map->push_back(PointT(0.0f, 1.0f * i, 1.0f + 1.0f * j));
      normals->push_back(pcl::Normal(1.0f, 0.0f, 0.0f));
    }
  }
  auto surface = MapSurface::Build(map, normals);
  ASSERT_TRUE(surface.ok()) << surface.status();
  Cloud source;
  // Exactly at the inlier distance (0.5 m) and at the near distance (2.5 x 0.5 m) of a point.
  source.push_back(PointT(10.0f, 10.0f, 0.5f));
  source.push_back(PointT(10.0f, 10.0f, 1.25f));
  for (int k = 0; k < 400; ++k) {  // spread over and beyond both surfaces
    source.push_back(PointT(std::fmod(0.37f * k, 32.0f) - 1.0f, std::fmod(0.53f * k, 31.0f),
                            std::fmod(0.29f * k, 4.0f) - 0.5f));
  }
  const double inlier = 0.5, near = 2.5;
  int matched = 0, near_count = 0, on_plane = 0, structure = 0;
  for (const PointT& q : source) {
    double best = std::numeric_limits<double>::infinity();
    std::size_t at = 0;
    for (std::size_t i = 0; i < map->size(); ++i) {
      const double d = ((*map)[i].getVector3fMap() - q.getVector3fMap()).squaredNorm();
      if (d < best) {
        best = d;
        at = i;
      }
    }
    const Eigen::Vector3f n = (*normals)[at].getNormalVector3fMap();
    if (best <= near * near * inlier * inlier) {
      ++near_count;
      if (std::abs(n.dot(q.getVector3fMap() - (*map)[at].getVector3fMap())) <= inlier) ++on_plane;
    }
    if (best <= inlier * inlier) {
      ++matched;
      if (std::abs(n.z()) < 0.7071f) ++structure;
    }
  }
  const OverlapScore s = (*surface)->Score(source, Eigen::Isometry3d::Identity(), inlier, near);
  const double n = static_cast<double>(source.size());
  EXPECT_EQ(s.matched, matched);
  EXPECT_DOUBLE_EQ(s.near, std::max(near_count, matched) / n);
  EXPECT_DOUBLE_EQ(s.plane_overlap, on_plane / n);
  EXPECT_DOUBLE_EQ(s.structure, structure / n);
  EXPECT_GT(matched, 2);
  EXPECT_LT(near_count, static_cast<int>(source.size()));  // some are beyond either bound
  // The two placed points: the first within the inlier distance, the second only near.
  Cloud two;
  two.push_back(source[0]);
  two.push_back(source[1]);
  const OverlapScore t = (*surface)->Score(two, Eigen::Isometry3d::Identity(), inlier, near);
  EXPECT_EQ(t.matched, 1);
  EXPECT_DOUBLE_EQ(t.near, 1.0);
}

// On a scene of boxes every direction is constrained: a small, symmetric, positive definite
// covariance; at the true pose the residuals are the floor (1 cm).
TEST_F(RefineTest, CovarianceOnStructureIsSmallAndPositiveDefinite) {
  auto cov = surface_->Covariance(*cloud_, Eigen::Isometry3d::Identity(), PoseCovarianceParams{});
  ASSERT_TRUE(cov.ok()) << cov.status();
  EXPECT_LT((*cov - cov->transpose()).cwiseAbs().maxCoeff(), 1e-15);
  for (int k = 0; k < 20; ++k) {  // v^T cov v > 0 for a spread of directions
    Eigen::Matrix<double, 6, 1> v;
    for (int j = 0; j < 6; ++j) v(j) = std::sin(1.7 * k + 2.3 * j + 0.4);
    EXPECT_GT(v.dot(*cov * v), 0.0) << k;
  }
  for (int k = 0; k < 3; ++k) EXPECT_LT(std::sqrt((*cov)(k, k)), 0.01) << k;  // [m]
  for (int k = 3; k < 6; ++k) EXPECT_LT(std::sqrt((*cov)(k, k)), 0.1 * M_PI / 180.0) << k;
  // Noisier residuals, larger covariance: 3 cm of noise along z on a copy of the source.
  Cloud noisy = *cloud_;
  for (std::size_t i = 0; i < noisy.size(); ++i) {
    noisy[i].z += (i % 2 == 0 ? 0.03f : -0.03f);
  }
  auto wide = surface_->Covariance(noisy, Eigen::Isometry3d::Identity(), PoseCovarianceParams{});
  ASSERT_TRUE(wide.ok()) << wide.status();
  EXPECT_GT(wide->trace(), 2.0 * cov->trace());
}

// A flat plane constrains z, roll and pitch only: x, y and yaw get the cap, and too few points
// near the surface is FAILED_PRECONDITION.
TEST(Covariance, FlatGroundLeavesXYAndYawUnconstrained) {
  auto ground = std::make_shared<Cloud>();
  auto normals = std::make_shared<NormalCloud>();
  for (int i = 0; i < 100; ++i) {
    for (int j = 0; j < 100; ++j) {
      ground->push_back(PointT(0.2f * i - 10.0f, 0.2f * j - 10.0f, 0.0f));
      normals->push_back(pcl::Normal(0.0f, 0.0f, 1.0f));
    }
  }
  auto surface = MapSurface::Build(ground, normals);
  ASSERT_TRUE(surface.ok()) << surface.status();
  PoseCovarianceParams p;
  auto cov = (*surface)->Covariance(*ground, Eigen::Isometry3d::Identity(), p);
  ASSERT_TRUE(cov.ok()) << cov.status();
  for (int k : {0, 1, 5}) EXPECT_NEAR((*cov)(k, k), p.max_variance, 1e-6 * p.max_variance) << k;
  for (int k : {2, 3, 4}) EXPECT_LT((*cov)(k, k), 1e-6) << k;
  Eigen::Isometry3d away = Eigen::Isometry3d::Identity();
  away.translation().z() = 5.0;
  EXPECT_EQ((*surface)->Covariance(*ground, away, p).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST_F(RefineTest, BadInput) {
  EXPECT_EQ(surface_->Refine(Cloud(), Eigen::Isometry3d::Identity(), {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(MapSurface::Build(cloud_, std::make_shared<NormalCloud>()).ok());
  EXPECT_FALSE(MapSurface::Build(std::make_shared<Cloud>(), std::make_shared<NormalCloud>()).ok());
}

TEST(Scene, DeterministicBySeedAndDifferentAcrossSeeds) {
  SceneParams p;
  p.extent = 10.0;
  p.objects = 5;
  auto a = MakeStructuredScene(p);
  auto b = MakeStructuredScene(p);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_EQ((*a)->size(), (*b)->size());
  for (std::size_t i = 0; i < (*a)->size(); i += 97) {
    EXPECT_EQ((**a)[i].getVector3fMap(), (**b)[i].getVector3fMap());
  }
  p.layout_seed = 2;
  EXPECT_NE((*MakeStructuredScene(p))->size(), (*a)->size());
  p.spacing = 0;
  EXPECT_EQ(MakeStructuredScene(p).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(Scene, CropAndCrossModalPair) {
  SceneParams p;
  p.crop_radius = 5.0;
  p.crop_centre = Eigen::Vector2d(2, 3);
  auto c = MakeStructuredScene(p);
  ASSERT_TRUE(c.ok());
  for (const auto& q : **c) {
    ASSERT_LE(std::hypot(q.x - 2.0, q.y - 3.0), 5.0 + 0.1);  // noise on top of the crop
  }
  auto pair = MakeCrossModalPair();
  ASSERT_TRUE(pair.ok());
  EXPECT_GT(pair->map->size(), pair->submap->size());
  EXPECT_NEAR(pair->T_map_submap.linear().determinant(), 1.0, 1e-9);
}

TEST(Scene, RandomTransformIsRigidAndBounded) {
  for (std::uint64_t s = 0; s < 20; ++s) {
    const Eigen::Isometry3d T = RandomTransform(s, 3.0);
    EXPECT_NEAR(T.linear().determinant(), 1.0, 1e-9);
    EXPECT_TRUE((T.linear() * T.linear().transpose()).isIdentity(1e-9));
    EXPECT_LE(T.translation().cwiseAbs().maxCoeff(), 3.0);
  }
}

}  // namespace
}  // namespace mapalign
