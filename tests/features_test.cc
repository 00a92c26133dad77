// ISS key-points, Euclidean segments, descriptors and descriptor matching.
#include <gtest/gtest.h>
#include <pcl/features/fpfh_omp.h>
#include <pcl/search/kdtree.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <random>
#include <thread>
#include <vector>

#include "core/cloud/filters.h"
#include "core/descriptors/descriptor_set.h"
#include "core/features/iss.h"
#include "core/features/segmentation.h"
#include "core/matching/matcher.h"
#include "core/sim/scene.h"

namespace mapalign {
namespace {

CloudPtr Scene(std::uint64_t noise_seed = 1) {
  SceneParams p;
  p.extent = 20.0;
  p.objects = 12;
  p.spacing = 0.1;
  p.noise = 0.005;
  p.layout_seed = 3;
  p.noise_seed = noise_seed;
  return *VoxelDownsample(**MakeStructuredScene(p), 0.2);
}

TEST(Iss, FindsKeypointsOnStructureAndRejectsBadInput) {
  const CloudPtr cloud = Scene();
  IssParams p;
  p.salient_radius = 1.2;
  p.non_max_radius = 0.4;
  auto kp = DetectIssKeypoints(cloud, p);
  ASSERT_TRUE(kp.ok()) << kp.status();
  EXPECT_GT(kp->size(), 20u);
  EXPECT_LT(kp->size(), cloud->size() / 2);
  for (int i : *kp) ASSERT_LT(static_cast<std::size_t>(i), cloud->size());
  EXPECT_FALSE(DetectIssKeypoints(std::make_shared<Cloud>(), p).ok());
  p.salient_radius = 0;
  EXPECT_EQ(DetectIssKeypoints(cloud, p).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(Segmentation, SeparatesTwoBlobs) {
  auto cloud = std::make_shared<Cloud>();
  for (int i = 0; i < 100; ++i) {
    cloud->push_back(PointT(0.05f * (i % 10), 0.05f * (i / 10), 0));
    cloud->push_back(PointT(5 + 0.05f * (i % 10), 0.05f * (i / 10), 0));
  }
  for (int i = 0; i < 150; ++i) cloud->push_back(PointT(0.05f * (i % 10), 9 + 0.05f * (i / 10), 0));
  SegmentationParams p;
  p.cluster_tolerance = 0.2;
  p.min_points = 10;
  auto segs = SegmentEuclidean(cloud, p);
  ASSERT_TRUE(segs.ok());
  ASSERT_EQ(segs->size(), 3u);
  EXPECT_EQ((*segs)[0].indices.size(), 150u);  // largest first
  EXPECT_NEAR((*segs)[0].centroid.y(), 9.35, 0.01);
}

// FPFH and SHOT are rotation invariant: a rotated copy's descriptor matches its original's.
// Normals are oriented toward each cloud's origin (its sensor), so the rotation is about it; FPFH
// depends on that orientation (see the README's limits), SHOT disambiguates its own frame.
class DescriptorInvariance : public ::testing::TestWithParam<DescriptorKind> {};

TEST_P(DescriptorInvariance, RotatedCopyMatchesItself) {
  const CloudPtr cloud = Scene();
  const Eigen::Isometry3d T = RandomTransform(5, 0.0);
  const CloudPtr moved = TransformCloud(*cloud, T);
  NormalParams np;
  np.radius = 0.5;
  auto n1 = EstimateNormals(cloud, np);
  auto n2 = EstimateNormals(moved, np);
  ASSERT_TRUE(n1.ok() && n2.ok());
  std::vector<int> keypoints;
  for (std::size_t i = 0; i < cloud->size(); i += 37) keypoints.push_back(static_cast<int>(i));
  DescriptorParams dp;
  dp.radius = 1.0;
  auto compute = [&](const CloudPtr& c, const NormalCloudPtr& n) {
    return GetParam() == DescriptorKind::kFpfh ? ComputeFpfh(c, n, keypoints, dp)
                                               : ComputeShot(c, n, keypoints, dp);
  };
  auto a = compute(cloud, *n1);
  auto b = compute(moved, *n2);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_GT(a->size(), 30u);
  EXPECT_EQ(a->dim, DescriptorDim(GetParam()));
  auto index = DescriptorIndex::Build(*b);
  ASSERT_TRUE(index.ok());
  MatchParams mp;
  mp.mutual = false;
  auto matches = MatchDescriptors(*a, *b, *index, mp);
  ASSERT_TRUE(matches.ok());
  // Same anchor (the same point index) on both sides: a correct match.
  int correct = 0;
  for (const auto& m : *matches) correct += a->anchors[m.source] == b->anchors[m.target];
  EXPECT_GT(correct, static_cast<int>(0.7 * a->size()))
      << "of " << a->size() << " descriptors, " << correct << " matched their rotated copy";
}

INSTANTIATE_TEST_SUITE_P(FpfhAndShot, DescriptorInvariance,
                         ::testing::Values(DescriptorKind::kFpfh, DescriptorKind::kShot));

// core's FPFH restructures PCL's loops (one search per point, one evaluation per pair); it must
// give PCL's descriptors, on every point and on a sparse key-point subset. (No non-finite normal
// here: PCL bins NaN features by a float-to-int conversion that is undefined behaviour, which UBSan
// reports.)
TEST(Fpfh, EqualsPclFpfhEstimation) {
  const CloudPtr cloud = Scene();
  NormalParams np;
  np.radius = 0.5;
  auto normals = EstimateNormals(cloud, np);
  ASSERT_TRUE(normals.ok());
  NormalCloudPtr nrm = *normals;
  std::vector<int> all(cloud->size());
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  std::vector<int> sparse;
  for (std::size_t i = 3; i < cloud->size(); i += 29) sparse.push_back(static_cast<int>(i));
  DescriptorParams dp;
  dp.radius = 1.0;
  for (const std::vector<int>* keypoints : {&all, &sparse}) {
    pcl::FPFHEstimationOMP<PointT, pcl::Normal, pcl::FPFHSignature33> est;
    est.setNumberOfThreads(2);
    est.setInputCloud(cloud);
    est.setIndices(std::make_shared<pcl::Indices>(keypoints->begin(), keypoints->end()));
    est.setInputNormals(nrm);
    est.setSearchMethod(std::make_shared<pcl::search::KdTree<PointT>>());
    est.setRadiusSearch(dp.radius);
    pcl::PointCloud<pcl::FPFHSignature33> ref;
    est.compute(ref);
    auto ours = ComputeFpfh(cloud, nrm, *keypoints, dp);
    ASSERT_TRUE(ours.ok()) << ours.status();
    ASSERT_EQ(ours->size(), keypoints->size());
    double worst = 0;
    for (std::size_t i = 0; i < ours->size(); ++i) {
      ASSERT_EQ(ours->anchors[i], (*keypoints)[i]);
      for (int k = 0; k < 33; ++k) {
        worst = std::max(worst, std::abs(double(ours->row(i)[k]) - ref[i].histogram[k]));
      }
    }
    // Each sub-histogram sums to 100; only the order of float sums differs from PCL's.
    EXPECT_LT(worst, 1e-3) << keypoints->size() << " key-points";
  }
  // Neighbourhoods searched once and shared (the pipeline's dense path) give the same descriptors,
  // bit for bit; neighbourhoods of another radius or cloud are refused.
  auto shared = SearchNeighbourhoods(cloud, dp.radius);
  ASSERT_TRUE(shared.ok()) << shared.status();
  for (const std::vector<int>* keypoints : {&all, &sparse}) {
    auto own = ComputeFpfh(cloud, nrm, *keypoints, dp);
    auto reused = ComputeFpfh(cloud, nrm, *keypoints, dp, &*shared);
    ASSERT_TRUE(own.ok() && reused.ok()) << reused.status();
    EXPECT_EQ(own->anchors, reused->anchors);
    EXPECT_EQ(own->data, reused->data) << keypoints->size() << " key-points";
  }
  auto other_radius = SearchNeighbourhoods(cloud, 0.5);
  ASSERT_TRUE(other_radius.ok());
  EXPECT_EQ(ComputeFpfh(cloud, nrm, sparse, dp, &*other_radius).status().code(),
            absl::StatusCode::kInvalidArgument);
  Neighbourhoods too_few = *shared;
  too_few.indices.pop_back();
  EXPECT_EQ(ComputeFpfh(cloud, nrm, sparse, dp, &too_few).status().code(),
            absl::StatusCode::kInvalidArgument);

  // A non-finite normal costs no more than the descriptors that cannot be finite.
  NormalCloudPtr broken = std::make_shared<NormalCloud>(*nrm);
  (*broken)[sparse[0]].normal_x = std::numeric_limits<float>::quiet_NaN();
  auto with_nan = ComputeFpfh(cloud, broken, sparse, dp);
  ASSERT_TRUE(with_nan.ok()) << with_nan.status();
  EXPECT_GE(with_nan->size(), sparse.size() - 1);
  for (float v : with_nan->data) ASSERT_TRUE(std::isfinite(v));
}

TEST(Descriptors, RejectBadInput) {
  const CloudPtr cloud = Scene();
  auto normals = EstimateNormals(cloud, {});
  ASSERT_TRUE(normals.ok());
  DescriptorParams dp;
  EXPECT_FALSE(ComputeFpfh(cloud, *normals, {static_cast<int>(cloud->size())}, dp).ok());
  EXPECT_FALSE(ComputeShot(cloud, std::make_shared<NormalCloud>(), {0}, dp).ok());
  dp.radius = 0.0;
  EXPECT_FALSE(ComputeFpfh(cloud, *normals, {0}, dp).ok());
  EXPECT_EQ(ParseDescriptorKind("sift").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(Esf, DescribesSegments) {
  const CloudPtr cloud = Scene();
  std::vector<Segment> segs(2);
  for (int i = 0; i < 200; ++i) segs[0].indices.push_back(i);
  for (int i = 200; i < 400; ++i) segs[1].indices.push_back(i);
  auto d = ComputeEsf(cloud, segs);
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(d->dim, 640);
  EXPECT_EQ(d->size(), 2u);
  // Reproducible: PCL seeds ESF's sampling with the time in seconds, which core overrides.
  std::this_thread::sleep_for(std::chrono::milliseconds(1100));
  auto again = ComputeEsf(cloud, segs);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->data, d->data);
}

TEST(Matching, MutualAndRatioFilters) {
  DescriptorSet target;
  target.kind = DescriptorKind::kFpfh;
  target.dim = 33;
  DescriptorSet source = target;
  // Target rows: e_i (distinct); source rows: e_0 (clear match) and (e_1+e_2)/2 (ambiguous).
  for (int i = 0; i < 33; ++i) {
    std::vector<float> row(33, 0.0f);
    row[i] = 1.0f;
    AppendIfFinite(target, row.data(), Eigen::Vector3f::Zero(), i);
  }
  std::vector<float> clear(33, 0.0f), ambiguous(33, 0.0f);
  clear[0] = 1.0f;
  ambiguous[1] = ambiguous[2] = 0.5f;
  AppendIfFinite(source, clear.data(), Eigen::Vector3f::Zero(), 0);
  AppendIfFinite(source, ambiguous.data(), Eigen::Vector3f::Zero(), 1);
  auto index = DescriptorIndex::Build(target);
  ASSERT_TRUE(index.ok());
  MatchParams p;
  p.mutual = false;
  p.ratio = 0.8;
  auto m = MatchDescriptors(source, target, *index, p);
  ASSERT_TRUE(m.ok());
  ASSERT_EQ(m->size(), 1u);  // the ambiguous one fails the ratio test
  EXPECT_EQ((*m)[0].target, 0);
  DescriptorSet shot;
  shot.kind = DescriptorKind::kShot;
  shot.dim = 352;
  EXPECT_EQ(MatchDescriptors(shot, target, *index, p).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// The mutual filter against a brute-force reading of its contract, on descriptors with many exact
// ties (values on a 1/4 grid, so every squared distance is exact in float in any summation order).
TEST(Matching, MutualFilterIsTheExactKNearestTestWithTiesByIndex) {
  DescriptorSet source;
  source.kind = DescriptorKind::kFpfh;
  source.dim = 33;
  DescriptorSet target = source;
  std::mt19937 gen(11);
  std::uniform_int_distribution<int> level(0, 2);
  auto add_rows = [&](DescriptorSet& set, int n) {
    for (int i = 0; i < n; ++i) {
      std::vector<float> row(33);
      if (i % 7 == 3 && set.size() > 0) {  // an exact duplicate of an earlier row
        const float* prev = set.row(set.size() / 2);
        row.assign(prev, prev + 33);
      } else {
        for (float& v : row) v = 0.25f * level(gen);
      }
      AppendIfFinite(set, row.data(), Eigen::Vector3f::Zero(), i);
    }
  };
  add_rows(source, 700);
  add_rows(target, 200);
  auto sq = [&](int t, int s) {
    double d = 0;
    for (int k = 0; k < 33; ++k) {
      const double e = double(target.row(t)[k]) - source.row(s)[k];
      d += e * e;
    }
    return d;
  };
  // Each source row matched to two targets: its nearest by brute force, and a random one.
  std::uniform_int_distribution<int> any_target(0, 199);
  std::vector<DescriptorMatch> matches;
  for (int s = 0; s < 700; ++s) {
    int best = 0;
    for (int t = 1; t < 200; ++t) best = sq(t, s) < sq(best, s) ? t : best;
    matches.push_back({s, best, 0.0f});
    matches.push_back({s, any_target(gen), 0.0f});
  }
  for (int kb : {1, 3}) {
    std::vector<DescriptorMatch> expected;
    for (const DescriptorMatch& m : matches) {
      const double d = sq(m.target, m.source);
      int before = 0;
      for (int s = 0; s < 700; ++s) {
        const double e = sq(m.target, s);
        before += (e < d || (e == d && s < m.source)) ? 1 : 0;
      }
      if (before < kb) expected.push_back(m);
    }
    MatchParams p;
    p.k = kb;
    auto kept = KeepMutual(source, target, matches, p);
    ASSERT_TRUE(kept.ok()) << kept.status();
    ASSERT_EQ(kept->size(), expected.size()) << "k " << kb;
    for (std::size_t i = 0; i < expected.size(); ++i) {
      EXPECT_EQ((*kept)[i].source, expected[i].source) << i;
      EXPECT_EQ((*kept)[i].target, expected[i].target) << i;
    }
    EXPECT_GT(expected.size(), 50u);  // the test means something: many kept, many not
    EXPECT_LT(expected.size(), matches.size() / 2);
  }
  std::vector<DescriptorMatch> bad = {{0, 200, 0.0f}};
  EXPECT_EQ(KeepMutual(source, target, bad, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  DescriptorSet shot;
  shot.kind = DescriptorKind::kShot;
  shot.dim = 352;
  EXPECT_EQ(KeepMutual(shot, target, matches, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// The k-means tree is the same whatever other threads do with rand() meanwhile (they did, in the
// server: every start gave a different tree and different correspondences).
TEST(Matching, KMeansTreeIgnoresOtherThreadsRand) {
  DescriptorSet set;
  set.kind = DescriptorKind::kFpfh;
  set.dim = 33;
  std::mt19937 gen(7);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (int i = 0; i < 4000; ++i) {
    std::vector<float> row(33);
    for (float& v : row) v = u(gen);
    AppendIfFinite(set, row.data(), Eigen::Vector3f::Zero(), i);
  }
  // Approximate search with few checks: the answers depend on the tree's shape.
  auto answers = [&](const DescriptorIndex& index) {
    std::vector<int> idx;
    std::vector<float> d;
    EXPECT_TRUE(index.Knn(set.data.data(), 500, 33, 1, 4, 1, &idx, &d).ok());
    return idx;
  };
  auto quiet = DescriptorIndex::Build(set);
  ASSERT_TRUE(quiet.ok());
  std::atomic<bool> stop{false};
  std::thread noise([&] {
    while (!stop) (void)std::rand();
  });
  auto noisy = DescriptorIndex::Build(set);
  stop = true;
  noise.join();
  ASSERT_TRUE(noisy.ok());
  EXPECT_EQ(answers(*quiet), answers(*noisy));
  std::srand(12345);  // a caller's own seeding does not matter either
  auto reseeded = DescriptorIndex::Build(set);
  ASSERT_TRUE(reseeded.ok());
  EXPECT_EQ(answers(*quiet), answers(*reseeded));
}

}  // namespace
}  // namespace mapalign
