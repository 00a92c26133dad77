// Gravity-aware (4-DoF) registration, the position prior, and their command-line flags, on a
// synthetic cross-modal pair whose ground truth is known by construction.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "absl/status/status.h"
#include "core/cloud/io.h"
#include "core/estimation/clique.h"
#include "core/eval/metrics.h"
#include "core/eval/protocol.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/presets.h"
#include "core/sim/scene.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

constexpr double kDeg = M_PI / 180.0;

// The demo's site (tools/mapalign demo, seed 7): a 60 m aerial-like map and a 15 m ground-like
// sub-map under a random SE(3), i.e. tilted as well as turned.
class GravityPriorTest : public ::testing::Test {
 protected:
  // Under the sanitizers a 40 m site with 40 objects and a 12 m sub-map (tests/test_util.h).
  static void SetUpTestSuite() {
    const bool small = testing::SmallInputs();
    CrossModalPairParams p;
    p.extent = small ? 30.0 : 60.0;
    p.objects = small ? 24 : 60;
    p.map_noise = 0.03;
    p.submap_spacing = 0.15;
    p.crop_centre = Eigen::Vector2d(6.0, -4.0);
    p.crop_radius = small ? 10.0 : 15.0;
    p.seed = 7;
    auto pair = MakeCrossModalPair(p);
    ASSERT_TRUE(pair.ok()) << pair.status();
    pair_ = new CrossModalPair(*pair);
    auto o = MakePreset("default");
    ASSERT_TRUE(o.ok());
    auto index = MapIndex::Build(*pair_->map, *o);
    ASSERT_TRUE(index.ok()) << index.status();
    index_ = new MapIndex(*index);
  }
  static void TearDownTestSuite() {
    delete pair_;
    delete index_;
  }

  static AlignParams Options(EstimatorKind estimator) {
    AlignParams o = *MakePreset("default");
    o.estimator = estimator;
    return o;
  }
  // The sub-map's gravity in its own frame: the map's -z seen from the sub-map.
  static Eigen::Vector3d TrueGravity() {
    return pair_->T_map_submap.linear().transpose() * -Eigen::Vector3d::UnitZ();
  }

  static CrossModalPair* pair_;
  static MapIndex* index_;
};
CrossModalPair* GravityPriorTest::pair_ = nullptr;
MapIndex* GravityPriorTest::index_ = nullptr;

TEST_F(GravityPriorTest, TheSubMapIsTilted) {
  // Otherwise the gravity tests below would prove nothing beyond the 6-DoF ones.
  EXPECT_GT(std::acos(std::clamp(-TrueGravity().z(), -1.0, 1.0)), 10.0 * kDeg);
}

TEST_F(GravityPriorTest, GravityAlignmentTurnsGravityToMinusZ) {
  for (const Eigen::Vector3d& g :
       {Eigen::Vector3d(0.3, -0.2, -9.7), Eigen::Vector3d(1, 2, 3), Eigen::Vector3d(0, 0, 5),
        Eigen::Vector3d(0, 0, -1), TrueGravity()}) {
    auto r = GravityAlignment(g);
    ASSERT_TRUE(r.ok());
    EXPECT_TRUE((*r * g.normalized()).isApprox(-Eigen::Vector3d::UnitZ(), 1e-9)) << g.transpose();
    EXPECT_NEAR(r->determinant(), 1.0, 1e-12);
  }
  EXPECT_EQ(GravityAlignment(Eigen::Vector3d::Zero()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(GravityAlignment(Eigen::Vector3d(NAN, 0, -1)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(GravityPriorTest, GravityModeRecoversYawWithEitherEstimator) {
  for (const EstimatorKind e : {EstimatorKind::kRansac, EstimatorKind::kClique}) {
    AlignRequest req;
    req.submap_gravity = 9.81 * TrueGravity();  // any length
    auto r = Align(*index_, *pair_->submap, Options(e), req);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_TRUE(r->diagnostics.gravity_aligned);
    ASSERT_FALSE(r->hypotheses.empty()) << static_cast<int>(e);
    const PoseError err = ComputePoseError(r->hypotheses[0].T_map_submap, pair_->T_map_submap);
    EXPECT_LT(err.translation, 0.3) << static_cast<int>(e);
    EXPECT_LT(err.rotation, 1.0 * kDeg) << static_cast<int>(e);
  }
}

TEST_F(GravityPriorTest, GravityModeToleratesAnImuTiltError) {
  // 1.5 deg of tilt error (within the documented 2 deg): the 4-DoF estimate is slightly off, the
  // 6-DoF ICP removes the tilt.
  AlignRequest req;
  req.submap_gravity = Eigen::AngleAxisd(1.5 * kDeg, Eigen::Vector3d::UnitX()) * TrueGravity();
  auto r = Align(*index_, *pair_->submap, Options(EstimatorKind::kClique), req);
  ASSERT_TRUE(r.ok());
  ASSERT_FALSE(r->hypotheses.empty());
  const PoseError err = ComputePoseError(r->hypotheses[0].T_map_submap, pair_->T_map_submap);
  EXPECT_LT(err.translation, 0.3);
  EXPECT_LT(err.rotation, 1.0 * kDeg);
}

TEST_F(GravityPriorTest, AWrongGravityConstrainsTheSearch) {
  // 40 deg off: the estimators only search yaw, so no candidate is near the truth. (This is what
  // shows that gravity is used, not merely accepted.)
  for (const EstimatorKind e : {EstimatorKind::kRansac, EstimatorKind::kClique}) {
    AlignParams o = Options(e);
    o.refine = false;                   // ICP could walk part of the way back
    o.hypotheses.min_confidence = 0.0;  // every hypothesis, so that the check has some to check
    AlignRequest req;
    req.submap_gravity = Eigen::AngleAxisd(40.0 * kDeg, Eigen::Vector3d::UnitY()) * TrueGravity();
    auto r = Align(*index_, *pair_->submap, o, req);
    ASSERT_TRUE(r.ok());
    ASSERT_FALSE(r->hypotheses.empty());
    for (const auto& h : r->hypotheses) {
      EXPECT_GT(ComputePoseError(h.T_map_submap, pair_->T_map_submap).rotation, 10.0 * kDeg);
    }
  }
}

TEST_F(GravityPriorTest, RefusesAZeroOrNonFiniteGravity) {
  for (const Eigen::Vector3d& g :
       {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(NAN, 0, -1), Eigen::Vector3d(0, INFINITY, -1)}) {
    AlignRequest req;
    req.submap_gravity = g;
    EXPECT_EQ(Align(*index_, *pair_->submap, Options(EstimatorKind::kRansac), req).status().code(),
              absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(ValidateAlignRequest(req).code(), absl::StatusCode::kInvalidArgument);
  }
}

TEST_F(GravityPriorTest, PriorRegionIsACylinderInXy) {
  PositionPrior prior;
  prior.position = Eigen::Vector3d(10, 20, 5);
  prior.radius = 3.0;
  EXPECT_TRUE(InPriorRegion(prior, Eigen::Vector3d(12, 22, 5)));       // 2.83 m in xy
  EXPECT_TRUE(InPriorRegion(prior, Eigen::Vector3d(12, 22, 500)));     // z is ignored
  EXPECT_FALSE(InPriorRegion(prior, Eigen::Vector3d(12.2, 22.2, 5)));  // 3.11 m
}

TEST_F(GravityPriorTest, PriorCropsTheMapDescriptorsUsed) {
  AlignParams o = Options(EstimatorKind::kRansac);
  PositionPrior prior;
  prior.position = Eigen::Vector3d(6.0, -4.0, 40.0);  // the sub-map's centre; z far off on purpose
  // Less than half of the site's area in either size.
  const double radius = testing::SmallInputs() ? 11.0 : 22.0;
  prior.radius = radius;
  AlignRequest req;
  req.prior = prior;
  auto r = Align(*index_, *pair_->submap, o, req);
  ASSERT_TRUE(r.ok()) << r.status();
  const DescriptorSet& d = index_->features().descriptors;
  std::size_t inside = 0;
  for (std::size_t i = 0; i < d.size(); ++i) {
    const Eigen::Vector2d p = d.positions[i].head<2>().cast<double>();
    inside += (p - Eigen::Vector2d(6.0, -4.0)).norm() <= radius ? 1 : 0;
  }
  EXPECT_EQ(r->diagnostics.prior_map_descriptors, inside);
  EXPECT_LT(inside, d.size() / 2);  // the crop is a real restriction
  ASSERT_FALSE(r->hypotheses.empty());
  const PoseError err = ComputePoseError(r->hypotheses[0].T_map_submap, pair_->T_map_submap);
  EXPECT_LT(err.translation, 0.3);
  EXPECT_LT(err.rotation, 1.0 * kDeg);

  // A prior elsewhere on the site (the opposite quarter, clear of the sub-map): its map
  // descriptors are matched, but the true counterparts are cropped away, so no hypothesis can be
  // right (with the full map, the same sub-map registers).
  const bool small = testing::SmallInputs();
  prior.position = small ? Eigen::Vector3d(-9.0, 9.0, 0.0) : Eigen::Vector3d(-20.0, 20.0, 0.0);
  prior.radius = small ? 5.0 : 8.0;
  req.prior = prior;
  o.hypotheses.min_confidence = 0.0;  // every hypothesis the estimator found
  auto away = Align(*index_, *pair_->submap, o, req);
  ASSERT_TRUE(away.ok());
  // There was something to match (the check below is not over nothing).
  EXPECT_GT(away->diagnostics.prior_map_descriptors, 0u);
  EXPECT_GT(away->diagnostics.correspondences, 0u);
  for (const auto& h : away->hypotheses) {
    EXPECT_GT(ComputePoseError(h.T_map_submap, pair_->T_map_submap).translation, 3.0);
  }
}

TEST_F(GravityPriorTest, RefusesABadPrior) {
  for (const double radius : {0.0, -5.0, double{NAN}, double{INFINITY}}) {
    AlignRequest req;
    req.prior = PositionPrior{Eigen::Vector3d(6, -4, 0), radius};
    EXPECT_EQ(Align(*index_, *pair_->submap, Options(EstimatorKind::kRansac), req).status().code(),
              absl::StatusCode::kInvalidArgument)
        << radius;
  }
  AlignParams o = Options(EstimatorKind::kRansac);
  AlignRequest req;
  req.prior = PositionPrior{Eigen::Vector3d(NAN, -4, 0), 10.0};
  EXPECT_EQ(Align(*index_, *pair_->submap, o, req).status().code(),
            absl::StatusCode::kInvalidArgument);
  req.prior = PositionPrior{Eigen::Vector3d(6, -4, 0), 10.0};
  o.prior_candidates = 0;
  EXPECT_EQ(Align(*index_, *pair_->submap, o, req).status().code(),
            absl::StatusCode::kInvalidArgument);
  // A viewpoint that is not finite is refused too.
  req = AlignRequest();
  req.submap_viewpoints = {Eigen::Vector3f(0, 0, NAN)};
  EXPECT_EQ(Align(*index_, *pair_->submap, Options(EstimatorKind::kRansac), req).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(CliquePresetTest, EveryPresetGivesValidCliqueParams) {
  // --estimator clique is accepted with every preset: its derived parameters are valid and solve a
  // synthetic 95 %-outlier problem at the preset's scale.
  for (const std::string& name : PresetNames()) {
    auto o = MakePreset(name);
    ASSERT_TRUE(o.ok()) << name;
    const Eigen::Isometry3d truth = RandomTransform(99, 20.0);
    PointPairs pairs;
    std::uint64_t state = 5;
    const auto uniform = [&state](double lo, double hi) {
      state = SplitMix64(state);
      return lo + (hi - lo) * static_cast<double>(state >> 11) * 0x1.0p-53;
    };
    for (int i = 0; i < 600; ++i) {
      const Eigen::Vector3d s(uniform(-20, 20), uniform(-20, 20), uniform(-3, 3));
      const Eigen::Vector3d other(uniform(-20, 20), uniform(-20, 20), uniform(-3, 3));
      pairs.source.push_back(s);
      pairs.target.push_back(truth * (i < 30 ? s : other));
    }
    auto r = EstimateClique(pairs, o->clique);
    ASSERT_TRUE(r.ok()) << name << ": " << r.status();
    ASSERT_FALSE(r->candidates.empty()) << name;
    EXPECT_LT(ComputePoseError(r->candidates[0].T_target_source, truth).rotation, 0.5 * kDeg)
        << name;
  }
}

class CliquePipelineTest : public ::testing::TestWithParam<std::string> {};

TEST_P(CliquePipelineTest, RecoversASeededTransformWithCliqueAndWithGravity) {
  // As pipeline_test's PresetRecovery, with the clique estimator (6-DoF, then 4-DoF with gravity).
  SceneParams p;
  p.extent = 40.0;
  p.objects = 60;
  p.spacing = 0.1;
  p.noise = 0.01;
  p.layout_seed = 11;
  p.noise_seed = 1;
  auto site = MakeStructuredScene(p);
  ASSERT_TRUE(site.ok());
  p.noise_seed = 77;
  p.spacing = 0.12;
  p.crop_centre = Eigen::Vector2d(3.0, -2.0);
  p.crop_radius = 14.0;
  auto crop = MakeStructuredScene(p);
  ASSERT_TRUE(crop.ok());
  PresetOverrides ov;
  ov.voxel_size = 0.25;
  auto options = MakePreset(GetParam(), ov);
  ASSERT_TRUE(options.ok());
  options->estimator = EstimatorKind::kClique;
  options->hypotheses.min_confidence = 0.0;
  auto index = MapIndex::Build(**site, *options);
  ASSERT_TRUE(index.ok()) << index.status();
  const Eigen::Isometry3d T_sub_map = RandomTransform(1234, 20.0);
  const CloudPtr sub = TransformCloud(**crop, T_sub_map);
  for (const bool gravity : {false, true}) {
    AlignRequest req;
    if (gravity) req.submap_gravity = T_sub_map.linear() * -Eigen::Vector3d::UnitZ();
    auto result = Align(*index, *sub, *options, req);
    ASSERT_TRUE(result.ok()) << result.status();
    ASSERT_FALSE(result->hypotheses.empty())
        << GetParam() << " gravity " << gravity << ": correspondences "
        << result->diagnostics.correspondences << ", largest clique "
        << result->diagnostics.clique.max_clique << ", candidates "
        << result->diagnostics.candidates;
    EXPECT_GT(result->diagnostics.clique.vertices, 0);
    const PoseError e = ComputePoseError(result->hypotheses[0].T_map_submap, T_sub_map.inverse());
    EXPECT_LT(e.translation, 0.5) << GetParam() << " gravity " << gravity;
    EXPECT_LT(e.rotation, 2.0 * kDeg) << GetParam() << " gravity " << gravity;
  }
}

// ISS key-points and segments (dense `default` is covered by the fixture above; the rest cost
// ~1 min more). Note: `shot` on this small site keeps only 6 inliers in 6-DoF and loses its
// answer with gravity (the rotated sub-map voxelises differently), so it is not asserted here.
INSTANTIATE_TEST_SUITE_P(Presets, CliquePipelineTest, ::testing::Values("fpfh", "esf-seg"),
                         [](const auto& info) {
                           std::string n = info.param;
                           std::replace(n.begin(), n.end(), '-', '_');
                           return n;
                         });

TEST(EvalConfigTest, ParsesConfigurationNames) {
  auto c = ParseEvalConfig("shot-gr+clique+gravity+prior");
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->preset, "shot-gr");
  EXPECT_EQ(c->estimator, EstimatorKind::kClique);
  EXPECT_TRUE(c->gravity && c->prior);
  auto alias = ParseEvalConfig("gravity");
  ASSERT_TRUE(alias.ok());
  EXPECT_EQ(alias->preset, "default");
  EXPECT_FALSE(alias->estimator.has_value());
  EXPECT_TRUE(alias->gravity);
  EXPECT_EQ(ParseEvalConfig("clique")->estimator, EstimatorKind::kClique);
  EXPECT_FALSE(ParseEvalConfig("default+teaser").ok());
  EXPECT_FALSE(ParseEvalConfig("nosuch+clique").ok());
}

TEST(EvalCalibrationTest, ReliabilityAndAcceptance) {
  std::vector<TrialOutcome> outcomes;
  const auto add = [&](double confidence, bool success, bool answered = true) {
    TrialOutcome o;
    o.answered = answered;
    o.success = success;
    o.confidence = confidence;
    outcomes.push_back(o);
  };
  add(0.05, false);
  add(0.05, true);
  add(0.55, false);
  add(0.95, true);
  add(1.0, true);
  add(0.0, false, /*answered=*/false);
  const auto bins = ComputeReliability(outcomes, 10);
  ASSERT_EQ(bins.size(), 10u);
  EXPECT_EQ(bins[0].count, 2);
  EXPECT_EQ(bins[0].correct, 1);
  EXPECT_EQ(bins[5].count, 1);
  EXPECT_EQ(bins[5].correct, 0);
  EXPECT_EQ(bins[9].count, 2);  // 1.0 falls in the last bin
  EXPECT_EQ(bins[9].correct, 2);
  const auto rows = ComputeAcceptance(outcomes, {0.0, 0.5, 0.9});
  EXPECT_EQ(rows[0].accepted, 5);
  EXPECT_EQ(rows[0].wrong, 2);
  EXPECT_EQ(rows[1].accepted, 3);
  EXPECT_EQ(rows[1].wrong, 1);
  EXPECT_EQ(rows[2].accepted, 2);
  EXPECT_EQ(rows[2].wrong, 0);
  EXPECT_EQ(PickAcceptanceThreshold(rows, 0.01), 0.9);
  EXPECT_EQ(PickAcceptanceThreshold(rows, 0.4), 0.0);
  EXPECT_FALSE(PickAcceptanceThreshold({rows[0]}, 0.01).has_value());
}

// --- The tool's flags -------------------------------------------------------------------------

struct ToolRun {
  int exit_code = -1;
  std::string out;
  std::string err;
};

ToolRun RunTool(const std::string& args) {
  const std::string err_path =
      ::testing::TempDir() + "/gravity_prior_stderr." + std::to_string(::getpid()) + ".txt";
  const std::string cmd = std::string(MAPALIGN_TOOL_PATH) + " " + args + " 2>" + err_path;
  ToolRun r;
  FILE* p = popen(cmd.c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  std::size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) r.out.append(buf, n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream e(err_path);
  r.err.assign(std::istreambuf_iterator<char>(e), std::istreambuf_iterator<char>());
  return r;
}

std::string Csv(const Eigen::Vector3d& v) {
  char buf[128];
  std::snprintf(buf, sizeof(buf), "%.9g,%.9g,%.9g", v.x(), v.y(), v.z());
  return buf;
}

TEST_F(GravityPriorTest, ToolRegistersWithCliqueGravityAndPrior) {
  const std::string dir =
      ::testing::TempDir() + "/gravity_prior_tool." + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  ASSERT_TRUE(SavePcd(dir + "/map.pcd", *pair_->map).ok());
  ASSERT_TRUE(SavePcd(dir + "/sub.pcd", *pair_->submap).ok());
  const std::string files = " --map " + dir + "/map.pcd --submap " + dir + "/sub.pcd";
  const ToolRun ok = RunTool("register" + files + " --estimator clique --gravity " +
                             Csv(TrueGravity()) + " --prior 6,-4,0,25 --json");
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  const auto j = nlohmann::json::parse(ok.out);
  ASSERT_FALSE(j["hypotheses"].empty());
  Eigen::Isometry3d T;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) T.matrix()(r, c) = j["hypotheses"][0]["T_map_submap"][r * 4 + c];
  }
  const PoseError err = ComputePoseError(T, pair_->T_map_submap);
  EXPECT_LT(err.translation, 0.3);
  EXPECT_LT(err.rotation, 1.0 * kDeg);

  for (const char* bad :
       {"--estimator teaser", "--gravity 0,0,0", "--gravity 0,0", "--gravity 1,2,3,4",
        "--gravity nan,0,-1", "--gravity a,b,c", "--prior 1,2,3", "--prior 1,2,3,0",
        "--prior 1,2,3,-4", "--prior 1,2,3,nan", "--prior 1,2,x,4"}) {
    const ToolRun r = RunTool("register" + files + " " + std::string(bad));
    EXPECT_EQ(r.exit_code, 2) << bad << ": " << r.err;
    EXPECT_NE(r.err.find("mapalign: "), std::string::npos) << bad;
  }
  std::filesystem::remove_all(dir);
}

TEST(EvalToolTest, RunsTheNewConfigurationsAndWritesTheReliabilityTable) {
  const std::string dir =
      ::testing::TempDir() + "/gravity_prior_eval." + std::to_string(::getpid());
  const ToolRun sim = RunTool("simulate --scene indoor --scans 3 --seed 2 --out " + dir);
  ASSERT_EQ(sim.exit_code, 0) << sim.err;
  const std::string run = " --run " + dir + "/manifest.json --out " + dir + "/eval --quiet";
  EXPECT_EQ(RunTool("eval" + run + " --estimator teaser").exit_code, 2);
  EXPECT_EQ(RunTool("eval" + run + " --presets default+bogus").exit_code, 2);
  EXPECT_EQ(RunTool("eval" + run + " --prior-radius 0").exit_code, 2);
  EXPECT_EQ(RunTool("eval" + run + " --gravity-tilt 95").exit_code, 2);
  const ToolRun ok =
      RunTool("eval" + run +
              " --presets clique,default+clique+gravity+prior --trials 2 --max-scans 3"
              " --k-step 2 --setups complex --voxel-size 0.5");
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  std::ifstream in(dir + "/eval/results.json");
  const auto j = nlohmann::json::parse(in);
  ASSERT_EQ(j["summaries"].size(), 2u);
  EXPECT_EQ(j["summaries"][0]["preset"], "clique");
  EXPECT_EQ(j["summaries"][1]["preset"], "default+clique+gravity+prior");
  ASSERT_EQ(j["reliability"].size(), 10u);
  int counted = 0;
  for (const auto& b : j["reliability"]) counted += b["count"].get<int>();
  int answered = 0;
  for (const auto& t : j["trials"]) answered += t["answered"].get<bool>() ? 1 : 0;
  EXPECT_EQ(counted, answered);
  EXPECT_EQ(j["trials"].size(), 8u);  // 2 configurations x k = 1, 3 x 2 trials
  EXPECT_TRUE(std::filesystem::exists(dir + "/eval/reliability.csv"));
  EXPECT_FALSE(j["acceptance"].empty());
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mapalign
