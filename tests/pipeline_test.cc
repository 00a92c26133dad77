// Pipeline tests: every preset recovers a seeded random SE(3) on a synthetic structured scene; the
// map index round-trips; bad input and mismatched options get the right status.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <thread>
#include <vector>

#include "core/eval/metrics.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/presets.h"
#include "core/sim/scene.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

constexpr double kDeg = M_PI / 180.0;

// `small`: the 24 m site with 24 objects that the PipelineTest fixture uses under the sanitizers
// (tests/test_util.h). The preset recoveries always use the 40 m site: they are accuracy tests of
// the eleven presets on this one scene, and several sparse presets lose it on a smaller one.
SceneParams SiteParams(bool small = false) {
  SceneParams p;
  p.extent = small ? 24.0 : 40.0;
  p.objects = small ? 24 : 60;
  p.spacing = 0.1;
  p.noise = 0.01;
  p.layout_seed = 11;
  p.noise_seed = 1;
  return p;
}

CloudPtr Site(bool small = false) {
  static const CloudPtr full = *MakeStructuredScene(SiteParams(false));
  if (!small) return full;
  static const CloudPtr reduced = *MakeStructuredScene(SiteParams(true));
  return reduced;
}

// A sub-map of the site seen from another sensor (other noise), cropped around a point.
CloudPtr SubmapOfSite(std::uint64_t noise_seed, double radius = 14.0, bool small = false) {
  SceneParams p = SiteParams(small);
  p.noise_seed = noise_seed;
  p.spacing = 0.12;
  p.crop_centre = Eigen::Vector2d(3.0, -2.0);
  p.crop_radius = radius;
  return *MakeStructuredScene(p);
}

class PresetRecovery : public ::testing::TestWithParam<std::string> {};

TEST_P(PresetRecovery, RecoversSeededRandomTransform) {
  PresetOverrides ov;
  ov.voxel_size = 0.25;
  auto options = MakePreset(GetParam(), ov);
  ASSERT_TRUE(options.ok()) << options.status();
  // This test is about geometry: is the right pose found and ranked first? Whether the evidence
  // clears the confidence threshold is tested separately; the paper's sparse ISS presets often
  // keep only ~6-10 consistent correspondences, which the confidence honestly rates low.
  options->hypotheses.min_confidence = 0.0;
  auto index = MapIndex::Build(*Site(), *options);
  ASSERT_TRUE(index.ok()) << index.status();
  // Any yaw, any tilt: a uniform random rotation and a translation of up to 20 m per axis.
  const Eigen::Isometry3d T_sub_map = RandomTransform(1234, 20.0);
  const CloudPtr sub = TransformCloud(*SubmapOfSite(77), T_sub_map);
  auto result = Align(*index, *sub, *options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_FALSE(result->hypotheses.empty())
      << GetParam() << ": no hypothesis, correspondences " << result->diagnostics.correspondences;
  const PoseError e = ComputePoseError(result->hypotheses[0].T_map_submap, T_sub_map.inverse());
  RecordProperty("e_t_m", std::to_string(e.translation));
  RecordProperty("e_r_deg", std::to_string(e.rotation / kDeg));
  // Measured: 0.0040-0.0043 m and 0.0051-0.0056 deg for every preset (ICP ends on the same pose).
  EXPECT_LT(e.translation, 0.02) << GetParam();
  EXPECT_LT(e.rotation, 0.05 * kDeg) << GetParam();
  if (GetParam() == "default") {
    EXPECT_GT(result->hypotheses[0].confidence, 0.5);
    // A structured site constrains every direction: a covariance well under the error bounds
    // above.
    const Hypothesis& h = result->hypotheses[0];
    ASSERT_TRUE(h.has_covariance);
    for (int k = 0; k < 3; ++k) EXPECT_LT(std::sqrt(h.covariance(k, k)), 0.1) << k;
    for (int k = 3; k < 6; ++k) EXPECT_LT(std::sqrt(h.covariance(k, k)), 0.5 * kDeg) << k;
  }
}

INSTANTIATE_TEST_SUITE_P(AllPresets, PresetRecovery, ::testing::ValuesIn(PresetNames()),
                         [](const auto& info) {
                           std::string n = info.param;
                           for (char& c : n) c = c == '-' ? '_' : c;
                           return n;
                         });

// A sub-map of the fixture's site (the small one under the sanitizers, with a 9 m radius).
CloudPtr FixtureSubmap(std::uint64_t noise_seed) {
  const bool small = testing::SmallInputs();
  return SubmapOfSite(noise_seed, small ? 9.0 : 14.0, small);
}

class PipelineTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    PresetOverrides ov;
    ov.voxel_size = 0.25;
    options_ = new AlignParams(*MakePreset("default", ov));
    index_ = new MapIndex(*MapIndex::Build(*Site(testing::SmallInputs()), *options_));
  }
  static void TearDownTestSuite() {
    delete index_;
    delete options_;
  }
  static AlignParams* options_;
  static MapIndex* index_;
};
AlignParams* PipelineTest::options_ = nullptr;
MapIndex* PipelineTest::index_ = nullptr;

TEST_F(PipelineTest, PresetNamesHaveTheElevenOfThePaperAndADefault) {
  EXPECT_EQ(PresetNames().size(), 12u);
  for (const char* n : {"fpfh", "fpfh-gr", "fpfh-fgr", "fpfh-fgr-gr", "shot", "shot-gr", "shot-fgr",
                        "shot-fgr-gr", "fpfh-seg", "shot-seg", "esf-seg", "default"}) {
    EXPECT_TRUE(MakePreset(n).ok()) << n;
  }
  EXPECT_EQ(MakePreset("sift").status().code(), absl::StatusCode::kInvalidArgument);
  PresetOverrides bad;
  bad.voxel_size = -1.0;
  EXPECT_FALSE(MakePreset("shot", bad).ok());
}

TEST_F(PipelineTest, RadiiDeriveFromTheVoxelSize) {
  PresetOverrides ov;
  ov.voxel_size = 0.4;
  auto o = MakePreset("shot", ov);
  ASSERT_TRUE(o.ok());
  EXPECT_DOUBLE_EQ(o->features.voxel_size, 0.4);
  EXPECT_DOUBLE_EQ(o->features.descriptor_params.radius, 2.0);
  EXPECT_DOUBLE_EQ(o->ransac.inlier_threshold, 0.6);
  ov.descriptor_radius = 2.5;
  EXPECT_DOUBLE_EQ(MakePreset("shot", ov)->features.descriptor_params.radius, 2.5);
}

// A flat n x n grid of pitch `step` [m] at z = 0.
Cloud FlatGrid(int n, double step) {
  Cloud c;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) c.push_back(PointT(i * step, j * step, 0.0f));
  }
  return c;
}

TEST(ChooseVoxelSizeTest, FollowsTheMapsSpacingWithinItsBounds) {
  // A 100 m site sampled every 0.5 m: its spacing.
  auto v = ChooseVoxelSize(FlatGrid(200, 0.5));
  ASSERT_TRUE(v.ok()) << v.status();
  EXPECT_NEAR(*v, 0.5, 1e-6);
  // A 50 m site denser than the default voxel: the default.
  EXPECT_DOUBLE_EQ(*ChooseVoxelSize(FlatGrid(500, 0.1)), 0.25);
  // Sparser than the largest voxel: the largest.
  EXPECT_DOUBLE_EQ(*ChooseVoxelSize(FlatGrid(40, 3.0)), 2.0);
  // A 2 m room every 5 mm: 64 voxels across its 5-95 % range (0.9 x 2 m).
  EXPECT_NEAR(*ChooseVoxelSize(FlatGrid(400, 0.005)), 0.9 * 2.0 / 64.0, 2e-3);

  // MakePresetForMap chooses when the override is 0 (every radius follows) and keeps one given.
  auto o = MakePresetForMap("default", FlatGrid(200, 0.5));
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_NEAR(o->features.voxel_size, 0.5, 1e-6);
  EXPECT_NEAR(o->features.descriptor_params.radius, 2.5, 1e-5);
  PresetOverrides ov;
  ov.voxel_size = 0.3;
  EXPECT_DOUBLE_EQ(MakePresetForMap("default", FlatGrid(200, 0.5), ov)->features.voxel_size, 0.3);

  EXPECT_EQ(ChooseVoxelSize(Cloud()).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MakePresetForMap("default", Cloud()).status().code(),
            absl::StatusCode::kInvalidArgument);
  VoxelChoiceParams bad;
  bad.min_voxel = 3.0;  // above max_voxel
  EXPECT_EQ(ChooseVoxelSize(FlatGrid(10, 1.0), bad).status().code(),
            absl::StatusCode::kInvalidArgument);
  bad = VoxelChoiceParams();
  bad.extent_cells = 0.0;
  EXPECT_EQ(ChooseVoxelSize(FlatGrid(10, 1.0), bad).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(PipelineTest, EmptySubmapIsInvalidArgument) {
  Cloud empty;
  EXPECT_EQ(Align(*index_, empty, *options_).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(PipelineTest, TinySubmapIsInvalidArgument) {
  Cloud few;
  for (int i = 0; i < 5; ++i) few.push_back(PointT(i, 0, 0));
  EXPECT_EQ(Align(*index_, few, *options_).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(PipelineTest, SubmapOfAnotherSiteGetsNoConfidentAnswer) {
  SceneParams other = SiteParams();
  other.layout_seed = 999;  // a different site altogether
  other.noise_seed = 5;
  other.crop_radius = 11.0;
  other.crop_centre = Eigen::Vector2d(3.0, -2.0);
  const CloudPtr sub = TransformCloud(**MakeStructuredScene(other), RandomTransform(5, 10.0));
  AlignParams all = *options_;
  all.hypotheses.min_confidence = 0.0;  // every distinct hypothesis, to check each one
  auto result = Align(*index_, *sub, all);
  ASSERT_TRUE(result.ok()) << result.status();
  // Nothing may be confident; an empty list is the best answer, but only once matching ran.
  EXPECT_GT(result->diagnostics.correspondences, 0);
  for (const auto& h : result->hypotheses) {
    EXPECT_LT(h.confidence, 0.5) << "a confident answer for a sub-map of another site: inliers "
                                 << h.inliers << " fitness " << h.fitness << " of "
                                 << result->diagnostics.correspondences << " correspondences";
  }
}

// The same inputs give the same answer, to the last bit: RANSAC is seeded per iteration and the
// map's descriptor index is a seeded k-means tree (FLANN's kd-forest would not be reproducible).
void ExpectSameAnswer(const absl::StatusOr<AlignResult>& a, const absl::StatusOr<AlignResult>& b) {
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok()) << b.status();
  ASSERT_FALSE(a->hypotheses.empty());
  ASSERT_EQ(a->hypotheses.size(), b->hypotheses.size());
  for (std::size_t i = 0; i < a->hypotheses.size(); ++i) {
    EXPECT_TRUE(a->hypotheses[i].T_map_submap.isApprox(b->hypotheses[i].T_map_submap, 1e-12)) << i;
    EXPECT_EQ(a->hypotheses[i].inliers, b->hypotheses[i].inliers) << i;
  }
  EXPECT_EQ(a->diagnostics.correspondences, b->diagnostics.correspondences);
}

TEST_F(PipelineTest, SameInputsGiveTheSameAnswer) {
  const CloudPtr sub = TransformCloud(*FixtureSubmap(3), RandomTransform(9, 5.0));
  ExpectSameAnswer(Align(*index_, *sub, *options_), Align(*index_, *sub, *options_));
}

TEST_F(PipelineTest, WideIcpPassOnFewerPointsEndsAtTheSamePose) {
  // icp_coarse_points only changes where ICP's wide pass starts the narrow one from: both
  // settings must end on the true pose, within a few centimetres of each other.
  const Eigen::Isometry3d T_sub_map = RandomTransform(31, 5.0);
  const CloudPtr sub = TransformCloud(*FixtureSubmap(3), T_sub_map);
  AlignParams one_probe = *options_;
  one_probe.icp_coarse_points = 0;
  auto a = Align(*index_, *sub, one_probe);
  auto b = Align(*index_, *sub, *options_);
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok()) << b.status();
  ASSERT_FALSE(a->hypotheses.empty());
  ASSERT_FALSE(b->hypotheses.empty());
  EXPECT_GT(options_->icp_coarse_points, 0);  // the default uses the two probes
  const PoseError ea = ComputePoseError(a->hypotheses[0].T_map_submap, T_sub_map.inverse());
  const PoseError eb = ComputePoseError(b->hypotheses[0].T_map_submap, T_sub_map.inverse());
  EXPECT_LT(ea.translation, 0.1);
  EXPECT_LT(eb.translation, 0.1);
  const PoseError ab =
      ComputePoseError(a->hypotheses[0].T_map_submap, b->hypotheses[0].T_map_submap);
  EXPECT_LT(ab.translation, 0.05);
  EXPECT_LT(ab.rotation, 0.5 * kDeg);
}

// kAuto ranks the descriptors' candidates alone first: when their answer is confident, ICP goes
// only to the cross-view candidates that rival it on the grid elsewhere (none on this site), not to
// every one of them; the answer is the same.
TEST_F(PipelineTest, ConfidentDescriptorsRefineOnlyRivallingGridCandidates) {
  ASSERT_NE(index_->bev(), nullptr);
  const Eigen::Isometry3d T_sub_map = RandomTransform(31, 5.0);
  const CloudPtr sub = TransformCloud(*FixtureSubmap(3), T_sub_map);
  AlignParams o = *options_;
  o.crossview.min_extent = 0.0;  // the sanitizer build's sub-map is narrower than the default
  ASSERT_EQ(o.crossview.mode, CrossViewMode::kAuto);
  AlignParams every = o;
  every.crossview.confident_probability = 2.0;  // every candidate refined
  auto rivals = Align(*index_, *sub, o);
  auto all = Align(*index_, *sub, every);
  ASSERT_TRUE(rivals.ok()) << rivals.status();
  ASSERT_TRUE(all.ok()) << all.status();
  ASSERT_FALSE(rivals->hypotheses.empty());
  ASSERT_FALSE(all->hypotheses.empty());
  // The sanitizer build's 24 m site (SmallInputs) gives the search nothing to find: there this
  // checks the path's memory and that the answers agree.
  if (!testing::SmallInputs()) {
    EXPECT_GT(rivals->diagnostics.grid_candidates, 0u);  // the search ran
    EXPECT_LT(rivals->diagnostics.grid_refined, all->diagnostics.grid_refined);
  }
  // Every candidate the search kept (at most prescore_candidates) when not confident.
  EXPECT_EQ(all->diagnostics.grid_refined,
            std::min<std::size_t>(all->diagnostics.grid_candidates,
                                  static_cast<std::size_t>(o.crossview.prescore_candidates)));
  EXPECT_LE(rivals->diagnostics.grid_refined,
            static_cast<std::size_t>(o.crossview.rival_candidates));
  EXPECT_GE(rivals->hypotheses[0].confidence, o.crossview.confident_probability);
  EXPECT_FALSE(rivals->hypotheses[0].from_grid);
  EXPECT_FALSE(all->hypotheses[0].from_grid);
  EXPECT_TRUE(all->hypotheses[0].T_map_submap.isApprox(rivals->hypotheses[0].T_map_submap, 1e-12));
  const PoseError e = ComputePoseError(rivals->hypotheses[0].T_map_submap, T_sub_map.inverse());
  EXPECT_LT(e.translation, 0.1);
}

// The stages run alone, in Align's order, with the descriptor candidates only (no grid): each
// returns what the next needs, and together they find the true pose as Align does.
TEST_F(PipelineTest, StagesRunAloneFindThePose) {
  const Eigen::Isometry3d T_sub_map = RandomTransform(31, 5.0);
  const CloudPtr sub = TransformCloud(*FixtureSubmap(3), T_sub_map);
  const AlignParams& o = *options_;
  PrepareParams pp;
  pp.features = o.features;
  auto prepared = PrepareSubmap(*sub, pp);
  ASSERT_TRUE(prepared.ok()) << prepared.status();
  EXPECT_FALSE(prepared->gravity_aligned);
  EXPECT_GT(prepared->features.descriptors.size(), 0u);
  ASSERT_NE(prepared->geometry, nullptr);
  EXPECT_GT(prepared->geometry->size(), 0u);

  MatchStageParams mp;
  mp.matching = o.matching;
  auto matched = MatchSubmap(*index_, prepared->features.descriptors, mp);
  ASSERT_TRUE(matched.ok()) << matched.status();
  EXPECT_GE(matched->pairs.size(), 3u);
  EXPECT_TRUE(matched->pairs.weight.empty());

  auto estimated = Estimate(matched->pairs, EstimatorParamsFor(o, false));
  ASSERT_TRUE(estimated.ok()) << estimated.status();
  ASSERT_FALSE(estimated->candidates.empty());
  EXPECT_DOUBLE_EQ(estimated->inlier_threshold, o.ransac.inlier_threshold);

  const Probes probes = MakeProbes(*prepared->geometry, o.icp_points, o.icp_coarse_points);
  EXPECT_LE(probes.prescore->size(), 500u);
  EXPECT_LE(probes.score->size(), 2000u);
  const auto chosen = SelectForRefinement(*index_, probes, estimated->candidates, o.hypotheses);
  ASSERT_FALSE(chosen.empty());
  EXPECT_LE(chosen.size(), static_cast<std::size_t>(o.hypotheses.refine_candidates));

  RefineParams rp;
  rp.icp = o.icp;
  rp.hypotheses = o.hypotheses;
  rp.crossview = o.crossview;
  const GridSearch no_grid;
  const RefineInputs in{*prepared, probes, matched->pairs, estimated->inlier_threshold, no_grid};
  auto refined = RefineAndScore(*index_, in, chosen, {}, rp);
  ASSERT_TRUE(refined.ok()) << refined.status();
  EXPECT_EQ(refined->stats.grid_refined, 0u);
  EXPECT_EQ(refined->stats.candidates + refined->stats.duplicate_candidates, chosen.size());
  auto ranked = RankHypotheses(refined->scored, o.hypotheses);
  ASSERT_FALSE(ranked.empty());
  const PoseError e = ComputePoseError(ranked[0].T_map_submap, T_sub_map.inverse());
  EXPECT_LT(e.translation, 0.1);
  EXPECT_LT(e.rotation, 1.0 * kDeg);
  ASSERT_TRUE(AddCovariances(*index_, *probes.score, o.hypotheses.overlap_distance, &ranked).ok());
  EXPECT_TRUE(ranked[0].has_covariance);

  // Align, with the cross-view search off, is these stages.
  AlignParams off = o;
  off.crossview.mode = CrossViewMode::kOff;
  auto aligned = Align(*index_, *sub, off);
  ASSERT_TRUE(aligned.ok()) << aligned.status();
  ASSERT_FALSE(aligned->hypotheses.empty());
  EXPECT_TRUE(aligned->hypotheses[0].T_map_submap.isApprox(ranked[0].T_map_submap, 1e-12));
  EXPECT_DOUBLE_EQ(aligned->hypotheses[0].confidence, ranked[0].confidence);
}

TEST_F(PipelineTest, PrepareSubmapRotatesToGravityAndRejectsBadInput) {
  PrepareParams pp;
  pp.features = options_->features;
  pp.descriptors = false;
  pp.gravity = Eigen::Vector3d(0.0, -1.0, 0.0);  // the sub-map's -y is down
  pp.viewpoints = {Eigen::Vector3f(0.0f, 2.0f, 0.0f)};
  auto prepared = PrepareSubmap(*FixtureSubmap(3), pp);
  ASSERT_TRUE(prepared.ok()) << prepared.status();
  EXPECT_TRUE(prepared->gravity_aligned);
  EXPECT_EQ(prepared->features.descriptors.size(), 0u);
  EXPECT_TRUE((prepared->R_aligned_submap * Eigen::Vector3d(0, -1, 0))
                  .isApprox(-Eigen::Vector3d::UnitZ(), 1e-12));
  ASSERT_EQ(prepared->viewpoints.size(), 1u);
  EXPECT_TRUE(prepared->viewpoints[0].isApprox(Eigen::Vector3d(0, 0, 2), 1e-6));
  EXPECT_EQ(PrepareSubmap(Cloud(), pp).status().code(), absl::StatusCode::kInvalidArgument);
  pp.gravity = Eigen::Vector3d::Zero();
  EXPECT_EQ(PrepareSubmap(*FixtureSubmap(3), pp).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(PipelineTest, MismatchedOptionsAreFailedPrecondition) {
  auto shot = MakePreset("shot");
  ASSERT_TRUE(shot.ok());
  const CloudPtr sub = FixtureSubmap(3);
  EXPECT_EQ(Align(*index_, *sub, *shot).status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST_F(PipelineTest, CheckContinueStopsBetweenStages) {
  AlignRequest req;
  int calls = 0;
  req.check_continue = [&calls]() {
    return ++calls > 1 ? absl::CancelledError("cancelled by caller") : absl::OkStatus();
  };
  EXPECT_EQ(Align(*index_, *FixtureSubmap(3), *options_, req).status().code(),
            absl::StatusCode::kCancelled);
  EXPECT_EQ(calls, 2);
  // A deadline already past stops it before any stage, as DEADLINE_EXCEEDED.
  req = AlignRequest();
  req.deadline = std::chrono::steady_clock::now() - std::chrono::milliseconds(1);
  EXPECT_EQ(Align(*index_, *FixtureSubmap(3), *options_, req).status().code(),
            absl::StatusCode::kDeadlineExceeded);
}

// Threads and seed are set once, at the top: Align hands them to every stage, so a change after
// MakePreset needs no extra call, and the answer does not depend on the thread count.
TEST_F(PipelineTest, ThreadsAndSeedAreSetOnce) {
  AlignParams one = *options_;
  one.threads = 1;
  const AlignParams resolved = WithCommonSettings(one);
  EXPECT_EQ(resolved.matching.threads, 1);
  EXPECT_EQ(resolved.features.normals.threads, 1);
  EXPECT_EQ(resolved.crossview.search.threads, 1);
  one.seed = 7;
  EXPECT_EQ(WithCommonSettings(one).ransac.seed, 7u);
  EXPECT_EQ(WithCommonSettings(one).fgr.seed, 7u);
  const CloudPtr sub = TransformCloud(*FixtureSubmap(3), RandomTransform(21, 5.0));
  AlignParams two = *options_;
  two.threads = 2;
  ExpectSameAnswer(Align(*index_, *sub, WithCommonSettings(*options_)), Align(*index_, *sub, two));
}

TEST_F(PipelineTest, IndexRoundTripsThroughAFile) {
  const std::string path = ::testing::TempDir() + "/pipeline_test.idx";
  ASSERT_TRUE(index_->Save(path).ok());
  auto loaded = MapIndex::Load(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->info().params_key, index_->info().params_key);
  EXPECT_EQ(loaded->info().content_hash, index_->info().content_hash);
  EXPECT_EQ(loaded->info().descriptors, index_->info().descriptors);
  EXPECT_EQ(loaded->features().cloud->size(), index_->features().cloud->size());
  const CloudPtr sub = TransformCloud(*FixtureSubmap(3), RandomTransform(21, 5.0));
  ExpectSameAnswer(Align(*index_, *sub, *options_), Align(*loaded, *sub, *options_));
  std::filesystem::remove(path);
}

// The descriptor index is built on first use: several threads asking for it at once of a loaded
// index (none built yet) get one and the same tree, and their alignments equal those of an index
// whose tree was built before any request (WarmUp, as the server does).
TEST_F(PipelineTest, DescriptorIndexBuiltOnFirstUseOnceForAllThreads) {
  const std::string path = ::testing::TempDir() + "/pipeline_test_lazy.idx";
  ASSERT_TRUE(index_->Save(path).ok());
  auto lazy = MapIndex::Load(path);
  auto warm = MapIndex::Load(path);
  std::filesystem::remove(path);
  ASSERT_TRUE(lazy.ok() && warm.ok());
  ASSERT_TRUE(warm->WarmUp().ok());
  const CloudPtr sub = TransformCloud(*FixtureSubmap(3), RandomTransform(21, 5.0));
  AlignParams one = *options_;
  one.threads = 1;
  std::vector<absl::StatusOr<AlignResult>> answers(3, absl::UnknownError("not run"));
  std::vector<const DescriptorIndex*> trees(3, nullptr);
  std::vector<std::thread> threads;
  for (int t = 0; t < 3; ++t) {
    threads.emplace_back([&, t] {
      auto tree = lazy->descriptor_index();
      if (tree.ok()) trees[t] = *tree;
      answers[t] = Align(*lazy, *sub, one);
    });
  }
  for (auto& t : threads) t.join();
  ASSERT_NE(trees[0], nullptr);
  EXPECT_EQ(trees[0], trees[1]);
  EXPECT_EQ(trees[0], trees[2]);
  EXPECT_EQ(trees[0]->size(), lazy->info().descriptors);
  const auto expected = Align(*warm, *sub, one);
  for (const auto& a : answers) ExpectSameAnswer(expected, a);
}

TEST_F(PipelineTest, CorruptOrTruncatedIndexIsDataLoss) {
  const std::string path = ::testing::TempDir() + "/pipeline_test_corrupt.idx";
  ASSERT_TRUE(index_->Save(path).ok());
  const auto size = std::filesystem::file_size(path);
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(size / 2));
    f.put('\x5a');
  }
  EXPECT_EQ(MapIndex::Load(path).status().code(), absl::StatusCode::kDataLoss);
  ASSERT_TRUE(index_->Save(path).ok());
  std::filesystem::resize_file(path, size / 3);
  EXPECT_EQ(MapIndex::Load(path).status().code(), absl::StatusCode::kDataLoss);
  {
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f << "not an index";
  }
  EXPECT_EQ(MapIndex::Load(path).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(MapIndex::Load(path + ".missing").status().code(), absl::StatusCode::kNotFound);
  std::filesystem::remove(path);
}

// OverlapScore{overlap, rmse, matched, structure, near}.
OverlapScore Score(double fitness, double structure, double near) {
  OverlapScore o;
  o.overlap = fitness;
  o.rmse = 0.05;
  o.matched = static_cast<int>(1000 * fitness);
  o.structure = structure;
  o.near = near;
  return o;
}

// A right pose on a site with walls: the sub-map lies on the map, on its walls too.
ScoredCandidate GoodCandidate() {
  ScoredCandidate c;
  c.inliers = 60;
  c.overlap = Score(0.95, 0.4, 0.96);
  c.overlap.plane_overlap = 0.95;
  return c;
}

TEST(Hypotheses, ProbabilitiesOverDistinctHypotheses) {
  HypothesisParams p;
  p.min_confidence = 0.0;
  ScoredCandidate a = GoodCandidate();
  ScoredCandidate a_dup = a;
  a_dup.T_map_submap.translation() = Eigen::Vector3d(0.2, 0, 0);
  a_dup.inliers = 50;
  a_dup.overlap.overlap = 0.94;
  auto merged = RankHypotheses({a_dup, a}, p);
  ASSERT_EQ(merged.size(), 1u) << "near-duplicates are one answer";
  EXPECT_EQ(merged[0].inliers, 60) << "the better of the two stays";
  EXPECT_GT(merged[0].confidence, 0.9) << "one clear answer";
  EXPECT_NEAR(merged[0].agreement, 0.95 / 0.96, 1e-9);
  EXPECT_DOUBLE_EQ(merged[0].structure, 0.4);

  // Two different poses that fit equally well (a symmetric site): two answers of about half each.
  ScoredCandidate b = a;
  b.T_map_submap.translation() = Eigen::Vector3d(10, 0, 0);
  auto tied = RankHypotheses({a, b}, p);
  ASSERT_EQ(tied.size(), 2u);
  EXPECT_DOUBLE_EQ(tied[0].confidence, tied[1].confidence);
  EXPECT_GT(tied[0].confidence, 0.45);
  EXPECT_LE(tied[0].confidence + tied[1].confidence, 1.0);

  // A weaker runner-up: ranked by the evidence, not by the order given; the probabilities add up
  // to at most 1.
  ScoredCandidate weaker = b;
  weaker.overlap = Score(0.6, 0.1, 0.8);
  weaker.overlap.plane_overlap = 0.65;
  auto ranked = RankHypotheses({weaker, a}, p);
  ASSERT_EQ(ranked.size(), 2u);
  EXPECT_EQ(ranked[0].T_map_submap.translation().x(), 0.0) << "ranked by evidence, not order";
  EXPECT_GT(ranked[0].confidence, ranked[1].confidence);
  EXPECT_LE(ranked[0].confidence + ranked[1].confidence, 1.0);
  EXPECT_EQ(ConfidenceLogit(a, p) > ConfidenceLogit(weaker, p), true);

  // Ground laid on ground: part of the sub-map fits, points a little off the map, no structure.
  ScoredCandidate ground = a;
  ground.overlap = Score(0.30, 0.01, 0.60);
  ground.overlap.plane_overlap = 0.35;
  auto wrong = RankHypotheses({ground}, p);
  ASSERT_EQ(wrong.size(), 1u);
  EXPECT_LT(wrong[0].confidence, 0.1);
  p.min_confidence = 0.3;
  EXPECT_TRUE(RankHypotheses({ground}, p).empty()) << "under min_confidence";

  ScoredCandidate weak = a;
  weak.inliers = 4;  // below min_inliers
  EXPECT_TRUE(RankHypotheses({weak}, p).empty());
  p.max_hypotheses = 1;
  p.min_confidence = 0.0;
  EXPECT_EQ(RankHypotheses({a, b}, p).size(), 1u);
}

TEST(Hypotheses, FreeSpaceCountsAgainstTheCleanestPlacement) {
  HypothesisParams p;
  p.min_confidence = 0.0;
  ScoredCandidate a = GoodCandidate();
  a.above_top = 0.3;  // a ceiling over every placement: the same at both
  a.above_top_support = 1.0;
  ScoredCandidate b = a;
  b.T_map_submap.translation() = Eigen::Vector3d(10, 0, 0);
  RankStats stats;
  auto tied = RankHypotheses({a, b}, p, &stats);
  ASSERT_EQ(tied.size(), 2u);
  EXPECT_DOUBLE_EQ(stats.least_above_top, 0.3);
  EXPECT_DOUBLE_EQ(tied[0].confidence, tied[1].confidence) << "no excess, no evidence";
  // b puts a tenth of the sub-map more into space the drone saw empty: a wins.
  b.above_top = 0.4;
  auto ranked = RankHypotheses({b, a}, p, &stats);
  ASSERT_GE(ranked.size(), 1u);
  EXPECT_EQ(ranked[0].T_map_submap.translation().x(), 0.0);
  EXPECT_DOUBLE_EQ(ranked[0].above_top, 0.3);
  // A placement mostly off the map is clean for want of evidence: it does not set the least.
  ScoredCandidate off = a;
  off.T_map_submap.translation() = Eigen::Vector3d(500, 0, 0);
  off.above_top = 0.0;
  off.above_top_support = kLeastAboveTopSupport / 2;
  RankHypotheses({a, off}, p, &stats);
  EXPECT_DOUBLE_EQ(stats.least_above_top, 0.3);
  off.above_top_support = 1.0;
  RankHypotheses({a, off}, p, &stats);
  EXPECT_DOUBLE_EQ(stats.least_above_top, 0.0);
}

TEST(Hypotheses, FeaturesInTheFittersOrder) {
  // scripts/fit_confidence.py computes the same features in this order (FEATURES).
  HypothesisParams p;
  ScoredCandidate c = GoodCandidate();
  c.overlap.rmse = 0.05;
  const auto x = ConfidenceFeatures(c, p);
  EXPECT_DOUBLE_EQ(x[0], 1.0);
  EXPECT_DOUBLE_EQ(x[1], 0.95);
  EXPECT_DOUBLE_EQ(x[2], 0.95 / 0.96);
  EXPECT_DOUBLE_EQ(x[3], 0.4);
  EXPECT_DOUBLE_EQ(x[4], 0.95);
  EXPECT_DOUBLE_EQ(x[5], 0.25);
  EXPECT_DOUBLE_EQ(x[6], 0.0);
  c.above_top = 0.3;
  EXPECT_DOUBLE_EQ(ConfidenceFeatures(c, p, 0.1)[6], 0.3 - 0.1);  // the excess over the least
  EXPECT_DOUBLE_EQ(ConfidenceFeatures(c, p, 0.5)[6], 0.0);
  c.above_top = 0.0;
  // Which search found the pose, its grid score and its descriptor inliers do not count.
  ScoredCandidate g = c;
  g.from_grid = true;
  g.inliers = 3;
  g.grid_score = 0.5;
  const auto xg = ConfidenceFeatures(g, p);
  for (int i = 0; i < kConfidenceFeatures; ++i) EXPECT_DOUBLE_EQ(xg[i], x[i]) << i;
}

}  // namespace
}  // namespace mapalign
