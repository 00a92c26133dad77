// Tests of the cloud filters on synthetic clouds whose answer is known by construction.
#include "core/cloud/filters.h"

#include <gtest/gtest.h>
#include <pcl/filters/statistical_outlier_removal.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <set>
#include <tuple>
#include <vector>

#include "absl/status/status.h"

namespace mapalign {
namespace {

CloudPtr MakeCloud(const std::vector<Eigen::Vector3f>& points) {
  auto cloud = std::make_shared<Cloud>();
  for (const Eigen::Vector3f& p : points) cloud->push_back(PointT(p.x(), p.y(), p.z()));
  return cloud;
}

// n x n points on the z = height plane with spacing `step`, optionally jittered in z.
void AddPlane(Cloud& cloud, int n, float step, float height, float z_noise, std::mt19937& rng) {
  std::uniform_real_distribution<float> noise(-z_noise, z_noise);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      cloud.push_back(PointT(i * step, j * step, height + (z_noise > 0 ? noise(rng) : 0.0f)));
    }
  }
}

TEST(VoxelDownsampleTest, KnownGridGivesOneCentroidPerVoxel) {
  // A 4x4x4 lattice with spacing 0.25 starting at 0.125: leaf 0.5 puts exactly 2x2x2 points in
  // each of 2x2x2 voxels, whose centroids are at 0.25 and 0.75 on each axis.
  Cloud cloud;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      for (int k = 0; k < 4; ++k)
        cloud.push_back(PointT(0.125f + 0.25f * i, 0.125f + 0.25f * j, 0.125f + 0.25f * k));
  absl::StatusOr<CloudPtr> out = VoxelDownsample(cloud, 0.5);
  ASSERT_TRUE(out.ok()) << out.status();
  ASSERT_EQ((*out)->size(), 8u);
  std::set<std::tuple<float, float, float>> centroids;
  for (const PointT& p : **out) centroids.insert({p.x, p.y, p.z});
  for (float x : {0.25f, 0.75f})
    for (float y : {0.25f, 0.75f})
      for (float z : {0.25f, 0.75f}) EXPECT_EQ(centroids.count({x, y, z}), 1u) << x << y << z;
  EXPECT_EQ((*out)->width, 8u);
  EXPECT_EQ((*out)->height, 1u);
}

TEST(VoxelDownsampleTest, NegativeCoordinatesUseFloor) {
  // -0.1 and 0.1 straddle zero: truncation toward zero would merge them into one voxel.
  CloudPtr cloud = MakeCloud({{-0.1f, 0, 0}, {0.1f, 0, 0}, {-0.3f, 0, 0}});
  absl::StatusOr<CloudPtr> out = VoxelDownsample(*cloud, 1.0);
  ASSERT_TRUE(out.ok()) << out.status();
  ASSERT_EQ((*out)->size(), 2u);
  // First-appearance order: the voxel of -0.1 (holding -0.3 too) comes first.
  EXPECT_NEAR((**out)[0].x, -0.2f, 1e-6f);
  EXPECT_NEAR((**out)[1].x, 0.1f, 1e-6f);
}

TEST(VoxelDownsampleTest, IntegerBoundariesFloorExactly) {
  // -1 and just above it share voxel -1; 0 and 1 start voxels of their own; -0.5 lies in -1 too.
  CloudPtr cloud = MakeCloud({{-1.0f, 0, 0},
                              {-0.9999f, 0, 0},
                              {0.0f, 0, 0},
                              {1.0f, 0, 0},
                              {-0.5f, 0, 0},
                              {0.9999f, 0, 0}});
  absl::StatusOr<CloudPtr> out = VoxelDownsample(*cloud, 1.0);
  ASSERT_TRUE(out.ok()) << out.status();
  ASSERT_EQ((*out)->size(), 3u);
  EXPECT_NEAR((**out)[0].x, (-1.0f - 0.9999f - 0.5f) / 3, 1e-6f);
  EXPECT_NEAR((**out)[1].x, 0.9999f / 2, 1e-6f);
  EXPECT_FLOAT_EQ((**out)[2].x, 1.0f);
}

TEST(VoxelDownsampleTest, LargeExtentSmallLeafAndDeterminism) {
  // 1e5 m extent at 1 mm leaf: 1e8 voxels per axis, which overflows PCL's 32-bit voxel index.
  CloudPtr cloud = MakeCloud({{-5e4f, -5e4f, 0}, {5e4f, 5e4f, 10}, {5e4f, 5e4f, 10}, {0, 0, 0}});
  absl::StatusOr<CloudPtr> a = VoxelDownsample(*cloud, 0.001);
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ((*a)->size(), 3u);
  absl::StatusOr<CloudPtr> b = VoxelDownsample(*cloud, 0.001);
  ASSERT_TRUE(b.ok());
  ASSERT_EQ((*a)->size(), (*b)->size());
  for (std::size_t i = 0; i < (*a)->size(); ++i) {
    EXPECT_EQ((**a)[i].getVector3fMap(), (**b)[i].getVector3fMap());
  }
}

TEST(VoxelDownsampleTest, RejectsBadInput) {
  CloudPtr cloud = MakeCloud({{0, 0, 0}});
  EXPECT_EQ(VoxelDownsample(*cloud, 0.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(VoxelDownsample(*cloud, -1.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(VoxelDownsample(*cloud, std::nan("")).status().code(),
            absl::StatusCode::kInvalidArgument);
  CloudPtr with_nan = MakeCloud({{0, 0, 0}, {std::numeric_limits<float>::quiet_NaN(), 0, 0}});
  EXPECT_EQ(VoxelDownsample(*with_nan, 0.1).status().code(), absl::StatusCode::kInvalidArgument);
  CloudPtr huge = MakeCloud({{3e38f, 0, 0}});
  EXPECT_EQ(VoxelDownsample(*huge, 1e-9).status().code(), absl::StatusCode::kInvalidArgument);
  absl::StatusOr<CloudPtr> empty = VoxelDownsample(Cloud(), 0.1);
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE((*empty)->empty());
}

// NormalParams with radius [m], k and threads; orientation toward the origin.
NormalParams Np(double radius, int k, int threads) {
  NormalParams p;
  p.radius = radius;
  p.k = k;
  p.threads = threads;
  return p;
}

TEST(EstimateNormalsTest, TiltedPlaneHasItsNormal) {
  // The plane z = 0.5 x (normal (-0.5, 0, 1)/|.|), sampled on a 30x30 grid with 0.1 m spacing.
  auto cloud = std::make_shared<Cloud>();
  for (int i = 0; i < 30; ++i)
    for (int j = 0; j < 30; ++j) cloud->push_back(PointT(0.1f * i, 0.1f * j, 0.05f * i));
  const Eigen::Vector3f truth = Eigen::Vector3f(-0.5f, 0.0f, 1.0f).normalized();
  for (const NormalParams& params : {Np(0.25, 0, 0), Np(0.3, 12, 1), Np(0.25, 0, 2)}) {
    absl::StatusOr<NormalCloudPtr> normals = EstimateNormals(cloud, params);
    ASSERT_TRUE(normals.ok()) << normals.status();
    ASSERT_EQ((*normals)->size(), cloud->size());
    for (const pcl::Normal& n : **normals) {
      const Eigen::Vector3f v = n.getNormalVector3fMap();
      ASSERT_TRUE(v.allFinite());
      EXPECT_NEAR(v.norm(), 1.0f, 1e-4f);
      EXPECT_GT(std::abs(v.dot(truth)), 0.999f) << v.transpose();
      EXPECT_LT(n.curvature, 1e-4f);
    }
  }
}

// query_stride: every n-th point's normal, bit for bit the one all points get (its neighbours
// are still searched among all points), and NaN in place for the others.
TEST(EstimateNormalsTest, StrideGivesEveryNthNormalInPlace) {
  auto cloud = std::make_shared<Cloud>();
  std::mt19937 rng(3);
  AddPlane(*cloud, 20, 0.05f, 0.0f, 0.0f, rng);
  AddPlane(*cloud, 20, 0.05f, 0.3f, 0.0f, rng);
  NormalParams all = Np(0.2, 0, 0);
  NormalParams some = all;
  some.query_stride = 3;
  absl::StatusOr<NormalCloudPtr> full = EstimateNormals(cloud, all);
  absl::StatusOr<NormalCloudPtr> strided = EstimateNormals(cloud, some);
  ASSERT_TRUE(full.ok()) << full.status();
  ASSERT_TRUE(strided.ok()) << strided.status();
  ASSERT_EQ((*strided)->size(), cloud->size());
  for (std::size_t i = 0; i < cloud->size(); ++i) {
    const pcl::Normal& a = (**full)[i];
    const pcl::Normal& b = (**strided)[i];
    if (i % 3 == 0) {
      ASSERT_TRUE(std::isfinite(a.normal_x));
      EXPECT_EQ(a.normal_x, b.normal_x);
      EXPECT_EQ(a.normal_y, b.normal_y);
      EXPECT_EQ(a.normal_z, b.normal_z);
      EXPECT_EQ(a.curvature, b.curvature);
    } else {
      EXPECT_TRUE(std::isnan(b.normal_x) && std::isnan(b.curvature)) << i;
    }
  }
  some.query_stride = 0;
  EXPECT_EQ(EstimateNormals(cloud, some).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(EstimateNormalsTest, IsolatedPointGetsNaNNormalInPlace) {
  auto cloud = std::make_shared<Cloud>();
  std::mt19937 rng(1);
  AddPlane(*cloud, 10, 0.05f, 0.0f, 0.0f, rng);
  cloud->push_back(PointT(100, 100, 100));  // alone within any 0.2 m radius
  absl::StatusOr<NormalCloudPtr> normals = EstimateNormals(cloud, Np(0.2, 0, 0));
  ASSERT_TRUE(normals.ok()) << normals.status();
  ASSERT_EQ((*normals)->size(), cloud->size());
  EXPECT_TRUE(std::isnan((*normals)->back().normal_x));
  EXPECT_NEAR(std::abs((**normals)[0].normal_z), 1.0f, 1e-4f);
}

TEST(EstimateNormalsTest, OrientsTowardTheNearestViewpointOrUp) {
  // A roof at z = 5 (PCL points it down, toward the origin below) and two walls x = -3 and x = 3.
  auto cloud = std::make_shared<Cloud>();
  for (int i = 0; i < 20; ++i) {
    for (int j = 0; j < 20; ++j) {
      cloud->push_back(PointT(0.1f * i, 0.1f * j, 5.0f));
      cloud->push_back(PointT(-3.0f, 0.1f * i, 0.1f * j));
      cloud->push_back(PointT(3.0f, 0.1f * i, 0.1f * j));
    }
  }
  auto normal_at = [&](const NormalCloud& n, std::size_t i) {
    return Eigen::Vector3f(n[i].getNormalVector3fMap());
  };
  const NormalParams toward_origin = Np(0.25, 0, 1);
  auto n0 = EstimateNormals(cloud, toward_origin);
  ASSERT_TRUE(n0.ok());
  EXPECT_LT(normal_at(**n0, 0).z(), -0.99f);  // roof seen from below
  EXPECT_GT(normal_at(**n0, 1).x(), 0.99f);   // wall x = -3 faces +x
  EXPECT_LT(normal_at(**n0, 2).x(), -0.99f);  // wall x = 3 faces -x

  NormalParams up = toward_origin;
  up.orientation = NormalOrientation::kUp;
  auto n1 = EstimateNormals(cloud, up);
  ASSERT_TRUE(n1.ok());
  EXPECT_GT(normal_at(**n1, 0).z(), 0.99f);  // roof seen from above

  // Sensors outside both walls and one above the roof: each normal faces its nearest sensor.
  NormalParams sensors = toward_origin;
  sensors.viewpoints = {Eigen::Vector3f(-6, 1, 1), Eigen::Vector3f(6, 1, 1),
                        Eigen::Vector3f(1, 1, 9)};
  auto n2 = EstimateNormals(cloud, sensors);
  ASSERT_TRUE(n2.ok());
  for (std::size_t i = 0; i < cloud->size(); i += 3) {
    EXPECT_GT(normal_at(**n2, i).z(), 0.99f) << i;
    EXPECT_LT(normal_at(**n2, i + 1).x(), -0.99f) << i;
    EXPECT_GT(normal_at(**n2, i + 2).x(), 0.99f) << i;
  }
}

TEST(EstimateNormalsTest, RejectsBadInput) {
  EXPECT_EQ(EstimateNormals(std::make_shared<Cloud>()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EstimateNormals(nullptr).status().code(), absl::StatusCode::kInvalidArgument);
  CloudPtr cloud = MakeCloud({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}});
  EXPECT_EQ(EstimateNormals(cloud, Np(0.0, 0, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EstimateNormals(cloud, Np(-1.0, 0, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// True when a and b hold the same normal and curvature bit for bit (NaN equal to NaN).
bool SameNormal(const pcl::Normal& a, const pcl::Normal& b) {
  const float va[4] = {a.normal_x, a.normal_y, a.normal_z, a.curvature};
  const float vb[4] = {b.normal_x, b.normal_y, b.normal_z, b.curvature};
  for (int k = 0; k < 4; ++k) {
    if (std::isnan(va[k]) != std::isnan(vb[k])) return false;
    if (!std::isnan(va[k]) && std::memcmp(&va[k], &vb[k], sizeof(float)) != 0) return false;
  }
  return true;
}

TEST(NeighbourhoodsTest, NormalsFromASharedSearchAreEstimateNormalsBitForBit) {
  // Two noisy planes and a sphere of random points, an isolated point (NaN normal), a point with
  // only two neighbours (too few for a plane) and a non-finite point.
  auto cloud = std::make_shared<Cloud>();
  std::mt19937 rng(5);
  AddPlane(*cloud, 30, 0.04f, 0.0f, 0.01f, rng);
  for (int i = 0; i < 30; ++i) {
    for (int j = 0; j < 30; ++j) cloud->push_back(PointT(0.6f, 0.04f * i, 0.04f * j));
  }
  std::normal_distribution<float> g(0.0f, 0.3f);
  for (int i = 0; i < 400; ++i) cloud->push_back(PointT(2 + g(rng), 2 + g(rng), 1 + g(rng)));
  cloud->push_back(PointT(50, 50, 50));
  cloud->push_back(PointT(-50, 0, 0));
  cloud->push_back(PointT(-50.05f, 0, 0));
  cloud->push_back(PointT(std::numeric_limits<float>::quiet_NaN(), 0, 0));
  cloud->is_dense = false;
  for (double searched : {0.3, 0.5}) {
    auto nb = SearchNeighbourhoods(cloud, searched, 2);
    ASSERT_TRUE(nb.ok()) << nb.status();
    ASSERT_EQ(nb->indices.size(), cloud->size());
    EXPECT_TRUE(nb->indices.back().empty());  // the non-finite point
    for (double radius : {0.12, 0.3}) {
      NormalParams np = Np(radius, 0, 2);
      np.viewpoints = {Eigen::Vector3f(0, 0, 5), Eigen::Vector3f(3, 0, 0)};
      auto a = EstimateNormals(cloud, np);
      auto b = EstimateNormalsFrom(cloud, *nb, np);
      ASSERT_TRUE(a.ok() && b.ok()) << b.status();
      ASSERT_EQ((*b)->size(), cloud->size());
      EXPECT_EQ((*a)->is_dense, (*b)->is_dense);
      int nan = 0;
      for (std::size_t i = 0; i < cloud->size(); ++i) {
        ASSERT_TRUE(SameNormal((**a)[i], (**b)[i])) << i << " at radius " << radius;
        nan += std::isnan((**b)[i].normal_x) ? 1 : 0;
      }
      EXPECT_GE(nan, 4);  // isolated, the pair of two, and the non-finite point
    }
  }
}

TEST(NeighbourhoodsTest, RejectsBadInput) {
  EXPECT_EQ(SearchNeighbourhoods(nullptr, 1.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SearchNeighbourhoods(std::make_shared<Cloud>(), 1.0).status().code(),
            absl::StatusCode::kInvalidArgument);
  CloudPtr cloud = MakeCloud({{0, 0, 0}, {0.1f, 0, 0}, {0, 0.1f, 0}, {0.1f, 0.1f, 0.01f}});
  for (double bad : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN(),
                     std::numeric_limits<double>::infinity()}) {
    EXPECT_EQ(SearchNeighbourhoods(cloud, bad).status().code(), absl::StatusCode::kInvalidArgument)
        << bad;
  }
  EXPECT_EQ(SearchNeighbourhoods(cloud, 1.0, -1).status().code(),
            absl::StatusCode::kInvalidArgument);
  auto nb = SearchNeighbourhoods(cloud, 0.5);
  ASSERT_TRUE(nb.ok());
  EXPECT_EQ(nb->indices[0].size(), 4u);
  EXPECT_TRUE(EstimateNormalsFrom(cloud, *nb, Np(0.5, 0, 0)).ok());
  // k neighbours, a larger radius than searched, or another cloud: refused.
  EXPECT_EQ(EstimateNormalsFrom(cloud, *nb, Np(0.5, 5, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EstimateNormalsFrom(cloud, *nb, Np(0.6, 0, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EstimateNormalsFrom(cloud, *nb, Np(0.0, 0, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  CloudPtr other = MakeCloud({{0, 0, 0}, {0.1f, 0, 0}, {0, 0.1f, 0}});
  EXPECT_EQ(EstimateNormalsFrom(other, *nb, Np(0.5, 0, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EstimateNormalsFrom(nullptr, *nb, Np(0.5, 0, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(RemoveStatisticalOutliersTest, RemovesFarOutliersOnly) {
  auto cloud = std::make_shared<Cloud>();
  std::mt19937 rng(3);
  AddPlane(*cloud, 40, 0.05f, 0.0f, 0.005f, rng);
  const std::size_t inliers = cloud->size();
  const std::vector<Eigen::Vector3f> outliers = {{10, 10, 10}, {-8, 3, 5}, {1, 1, 20}, {0, -9, -9}};
  for (const auto& p : outliers) cloud->push_back(PointT(p.x(), p.y(), p.z()));
  absl::StatusOr<CloudPtr> out = RemoveStatisticalOutliers(cloud, OutlierParams{16, 2.0, 0});
  ASSERT_TRUE(out.ok()) << out.status();
  for (const PointT& p : **out) {
    ASSERT_LT(std::abs(p.z), 0.01f) << "an outlier survived: " << p;
  }
  // Only a few border points of the plane may go with them.
  EXPECT_GT((*out)->size(), inliers * 95 / 100);
  EXPECT_LE((*out)->size(), inliers);
}

// The parallel outlier removal keeps exactly the points PCL's StatisticalOutlierRemoval keeps, also
// with non-finite points in the cloud and when the cloud has fewer points than mean_k.
TEST(RemoveStatisticalOutliersTest, KeepsWhatPclKeeps) {
  auto cloud = std::make_shared<Cloud>();
  std::mt19937 rng(5);
  AddPlane(*cloud, 60, 0.05f, 0.0f, 0.02f, rng);
  std::uniform_real_distribution<float> u(-3.0f, 3.0f);
  for (int i = 0; i < 200; ++i) cloud->push_back(PointT(u(rng), u(rng), u(rng)));
  cloud->push_back(PointT(std::numeric_limits<float>::quiet_NaN(), 0, 0));
  cloud->is_dense = false;
  for (int mean_k : {4, 16, 50}) {
    pcl::StatisticalOutlierRemoval<PointT> sor;
    sor.setInputCloud(cloud);
    sor.setMeanK(mean_k);
    sor.setStddevMulThresh(1.0);
    pcl::Indices kept;
    sor.filter(kept);
    absl::StatusOr<CloudPtr> ours = RemoveStatisticalOutliers(cloud, OutlierParams{mean_k, 1.0, 2});
    ASSERT_TRUE(ours.ok()) << ours.status();
    // PCL keeps the non-finite point too (its distance is 0).
    ASSERT_EQ((*ours)->size(), kept.size()) << "mean_k " << mean_k;
    for (std::size_t j = 0; j < kept.size(); ++j) {
      const PointT& a = (**ours)[j];
      const PointT& b = (*cloud)[kept[j]];
      if (!std::isfinite(b.x)) {
        ASSERT_FALSE(std::isfinite(a.x));
        continue;
      }
      ASSERT_EQ(a.getVector3fMap(), b.getVector3fMap()) << "mean_k " << mean_k << " row " << j;
    }
  }
  // Fewer points than mean_k: every other point is a neighbour. Mean distances 5.26 (x3) and 15.55
  // for the far point; the threshold mean + 1 sigma = 12.98 removes only that one.
  CloudPtr few = MakeCloud({{0, 0, 0}, {0.1f, 0, 0}, {0, 0.1f, 0}, {9, 9, 9}});
  absl::StatusOr<CloudPtr> out = RemoveStatisticalOutliers(few, OutlierParams{16, 1.0, 0});
  ASSERT_TRUE(out.ok()) << out.status();
  ASSERT_EQ((*out)->size(), 3u);
  for (const PointT& p : **out) EXPECT_LT(p.x, 1.0f);
}

TEST(RemoveStatisticalOutliersTest, RejectsBadParamsAndKeepsEmpty) {
  CloudPtr cloud = MakeCloud({{0, 0, 0}, {1, 0, 0}});
  EXPECT_EQ(RemoveStatisticalOutliers(cloud, OutlierParams{0, 2.0, 0}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RemoveStatisticalOutliers(cloud, OutlierParams{8, -1.0, 0}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RemoveStatisticalOutliers(nullptr).status().code(), absl::StatusCode::kInvalidArgument);
  absl::StatusOr<CloudPtr> empty = RemoveStatisticalOutliers(std::make_shared<Cloud>());
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE((*empty)->empty());
}

// A noisy ground plane at z = -1.5 (60x60 points, 10 cm) plus a 1 m box whose bottom edge is
// 0.5 m above it (two side faces and the top).
CloudPtr PlaneAndBox(std::size_t* box_points) {
  auto cloud = std::make_shared<Cloud>();
  std::mt19937 rng(11);
  AddPlane(*cloud, 60, 0.1f, -1.5f, 0.02f, rng);
  const std::size_t ground = cloud->size();
  for (int i = 0; i <= 10; ++i) {
    for (int j = 0; j <= 10; ++j) {
      const float u = 2.0f + 0.1f * i, v = 0.1f * j;
      cloud->push_back(PointT(u, 2.0f, -1.0f + v));  // two vertical faces
      cloud->push_back(PointT(2.0f, u, -1.0f + v));
      cloud->push_back(PointT(u, 2.0f + 0.1f * j, 0.0f));  // the top, 1.5 m above ground
    }
  }
  *box_points = cloud->size() - ground;
  return cloud;
}

TEST(RemoveGroundTest, RemovesThePlaneAndKeepsTheBox) {
  std::size_t box_points = 0;
  CloudPtr cloud = PlaneAndBox(&box_points);
  const std::size_t ground_points = cloud->size() - box_points;
  for (const Eigen::Vector3f& axis : {Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(0, 0, 1)}) {
    GroundParams params;
    params.distance_threshold = 0.1;
    params.axis = axis;
    absl::StatusOr<GroundRemoval> result = RemoveGround(cloud, params);
    ASSERT_TRUE(result.ok()) << result.status();
    EXPECT_EQ(result->removed, ground_points) << axis.transpose();
    EXPECT_EQ(result->non_ground->size(), box_points);
    for (const PointT& p : *result->non_ground) EXPECT_GT(p.z, -1.2f) << p;
    // Plane z = -1.5 with its normal pointing up: (0, 0, 1, 1.5).
    EXPECT_NEAR(result->plane[2], 1.0f, 1e-3f);
    EXPECT_NEAR(result->plane[3], 1.5f, 0.01f);
    EXPECT_NEAR(result->plane.head<3>().norm(), 1.0f, 1e-4f);

    // Same input, same answer (fixed seed).
    absl::StatusOr<GroundRemoval> again = RemoveGround(cloud, params);
    ASSERT_TRUE(again.ok());
    EXPECT_EQ(again->plane, result->plane);
    EXPECT_EQ(again->removed, result->removed);
  }
}

TEST(RemoveGroundTest, AxisConstraintRejectsAWallAndFractionGuardKeepsAll) {
  // A dominant vertical wall x = 0 (1500 points) and a floor z = -0.5 (1000 points). A horizontal
  // plane meets the wall in one row of 50 points, so with gravity along z the floor must win.
  auto cloud = std::make_shared<Cloud>();
  for (int i = 0; i < 50; ++i)
    for (int j = 0; j < 30; ++j) cloud->push_back(PointT(0.0f, 0.1f * i, 0.1f * j));
  for (int i = 1; i <= 40; ++i)
    for (int j = 0; j < 25; ++j) cloud->push_back(PointT(0.1f * i, 0.1f * j, -0.5f));
  GroundParams params;
  params.distance_threshold = 0.03;
  params.axis = Eigen::Vector3f(0, 0, 2);  // need not be unit
  params.min_inlier_fraction = 0.5;        // the floor holds 1000 / 2500 = 40 %
  absl::StatusOr<GroundRemoval> result = RemoveGround(cloud, params);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->removed, 0u);
  EXPECT_EQ(result->non_ground->size(), cloud->size());
  EXPECT_EQ(result->plane, Eigen::Vector4f::Zero());

  // Without the fraction guard the floor is removed, not the (larger) wall.
  params.min_inlier_fraction = 0.05;
  result = RemoveGround(cloud, params);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->removed, 1000u);
  EXPECT_NEAR(result->plane[2], 1.0f, 1e-3f);
  EXPECT_NEAR(result->plane[3], 0.5f, 1e-3f);

  // Unconstrained, the wall wins.
  params.axis.setZero();
  result = RemoveGround(cloud, params);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->removed, 1500u);
  EXPECT_NEAR(std::abs(result->plane[0]), 1.0f, 1e-3f);
}

TEST(RemoveGroundTest, RejectsBadInput) {
  EXPECT_EQ(RemoveGround(std::make_shared<Cloud>()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RemoveGround(nullptr).status().code(), absl::StatusCode::kInvalidArgument);
  CloudPtr cloud = MakeCloud({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}});
  GroundParams bad;
  bad.distance_threshold = 0;
  EXPECT_EQ(RemoveGround(cloud, bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = GroundParams{};
  bad.max_iterations = 0;
  EXPECT_EQ(RemoveGround(cloud, bad).status().code(), absl::StatusCode::kInvalidArgument);
  // Too few points for a plane is not an error: nothing is removed.
  absl::StatusOr<GroundRemoval> tiny = RemoveGround(MakeCloud({{0, 0, 0}, {1, 0, 0}}));
  ASSERT_TRUE(tiny.ok()) << tiny.status();
  EXPECT_EQ(tiny->removed, 0u);
  EXPECT_EQ(tiny->non_ground->size(), 2u);
}

TEST(MedianPointSpacingTest, GridPitchDuplicatesAndErrors) {
  std::mt19937 rng(3);
  auto grid = std::make_shared<Cloud>();
  AddPlane(*grid, 60, 0.5f, 0.0f, 0.0f, rng);
  auto s = MedianPointSpacing(grid);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_NEAR(*s, 0.5, 1e-6);
  // Every point twice: a duplicate is not a neighbour, so the pitch stays.
  auto doubled = std::make_shared<Cloud>(*grid);
  for (const PointT& p : grid->points) doubled->push_back(p);
  s = MedianPointSpacing(doubled, 100);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_NEAR(*s, 0.5, 1e-6);
  // Non-finite points are skipped.
  const float nan = std::numeric_limits<float>::quiet_NaN();
  auto with_nan = std::make_shared<Cloud>(*grid);
  with_nan->push_back(PointT(nan, 0.0f, 0.0f));
  with_nan->is_dense = false;
  s = MedianPointSpacing(with_nan);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_NEAR(*s, 0.5, 1e-6);

  EXPECT_EQ(MedianPointSpacing(nullptr).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MedianPointSpacing(MakeCloud({{1, 2, 3}})).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MedianPointSpacing(MakeCloud({{1, 2, 3}, {1, 2, 3}})).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MedianPointSpacing(grid, 0).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapalign
