// The default preset on recorded data from ../shared/data (see SOURCES.md there).
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <string>

#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/presets.h"
#include "core/sim/scene.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

constexpr double kDeg = M_PI / 180.0;

Eigen::Isometry3d ReadMatrix(const std::string& path) {
  std::ifstream in(path);
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) in >> m(r, c);
  }
  EXPECT_TRUE(in.good() || in.eof()) << "cannot read " << path;
  Eigen::Isometry3d T;
  T.matrix() = m;
  return T;
}

struct PairCase {
  std::string name;
  std::string map;     // relative to the data dir: the target
  std::string submap;  // the source
  std::string truth;   // T_target_source
  double voxel;        // [m]; 0: chosen from the map
  double max_translation;
  double max_rotation_deg;
  bool extra_rotation;  // apply a random rotation to the sub-map (and to the ground truth)
};

class RealData : public ::testing::TestWithParam<PairCase> {};

TEST_P(RealData, DefaultPresetRegistersThePair) {
  const PairCase& c = GetParam();
  const std::string dir = testing::DataDir() + "/";
  MAPALIGN_REQUIRE_DATA(dir + c.map);
  auto map = LoadCloud(dir + c.map);
  auto sub = LoadCloud(dir + c.submap);
  ASSERT_TRUE(map.ok()) << map.status();
  ASSERT_TRUE(sub.ok()) << sub.status();
  Eigen::Isometry3d truth = ReadMatrix(dir + c.truth);
  CloudPtr submap = sub->cloud;
  if (c.extra_rotation) {
    // p_map = truth * p_sub = truth * R^-1 * (R * p_sub).
    Eigen::Isometry3d R = RandomTransform(2024, 0.0);
    submap = TransformCloud(*submap, R);
    truth = truth * R.inverse();
  }
  PresetOverrides ov;
  ov.voxel_size = c.voxel;  // 0: chosen from the map, as `mapalign register` does by default
  auto options = MakePresetForMap("default", *map->cloud, ov);
  ASSERT_TRUE(options.ok()) << options.status();
  auto index = MapIndex::Build(*map->cloud, *options);
  ASSERT_TRUE(index.ok()) << index.status();
  auto result = Align(*index, *submap, *options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_FALSE(result->hypotheses.empty()) << c.name << ": no confident answer";
  const PoseError e = ComputePoseError(result->hypotheses[0].T_map_submap, truth);
  EXPECT_LE(e.translation, c.max_translation) << c.name;
  EXPECT_LE(e.rotation, c.max_rotation_deg * kDeg) << c.name;
  RecordProperty("e_t_m", std::to_string(e.translation));
  RecordProperty("e_r_deg", std::to_string(e.rotation / kDeg));
  RecordProperty("align_ms", std::to_string(result->timings_ms.total));
}

// Tolerances: about 3x the measured error (results are bit-identical for any thread count).
INSTANTIATE_TEST_SUITE_P(SharedPairs, RealData,
                         ::testing::Values(
                             // Measured 0.044 m, 1.58 deg.
                             PairCase{"redkitchen", "3dmatch-redkitchen/cloud_bin_0.ply",
                                      "3dmatch-redkitchen/cloud_bin_4.ply",
                                      "3dmatch-redkitchen/T_0_4.txt", 0.05, 0.15, 4.0, false},
                             // Measured 0.174 m, 0.173 deg (KITTI's poses are good to about that).
                             PairCase{"kitti00", "kitti00/000000.pcd", "kitti00/000001.pcd",
                                      "kitti00/T_0_1.txt", 0.5, 0.5, 0.6, true},
                             // Measured 0.0074 m, 0.173 deg; the reference is itself good to ~5 cm.
                             PairCase{"hdl400", "hdl400/target.ply", "hdl400/source.ply",
                                      "hdl400/T_target_source.txt", 0.3, 0.05, 0.6, false}),
                         [](const auto& info) { return info.param.name; });

// The same pairs with no voxel given, as `mapalign register` runs by default: chosen from the map
// (ChooseVoxelSize: 0.034 m on the kitchen, 0.25 m on KITTI, 0.244 m on HDL-400). Measured
// (docs/results/voxel/defaults.json): 0.04 m and 1.18 deg, 0.18 m and 0.18 deg, 0.01 m and 0.18
// deg; the same tolerances as above.
INSTANTIATE_TEST_SUITE_P(
    VoxelFromTheMap, RealData,
    ::testing::Values(PairCase{"redkitchen", "3dmatch-redkitchen/cloud_bin_0.ply",
                               "3dmatch-redkitchen/cloud_bin_4.ply", "3dmatch-redkitchen/T_0_4.txt",
                               0.0, 0.15, 4.0, false},
                      PairCase{"kitti00", "kitti00/000000.pcd", "kitti00/000001.pcd",
                               "kitti00/T_0_1.txt", 0.0, 0.5, 0.6, true},
                      PairCase{"hdl400", "hdl400/target.ply", "hdl400/source.ply",
                               "hdl400/T_target_source.txt", 0.0, 0.05, 0.6, false}),
    [](const auto& info) { return info.param.name; });

TEST(RealDataAmbiguous, TwoCopiesOfTheMapGiveTwoHalfAnswers) {
  const std::string dir = testing::DataDir() + "/kitti00/";
  MAPALIGN_REQUIRE_DATA(dir + "000000.pcd");
  auto map = LoadCloud(dir + "000000.pcd");
  auto sub = LoadCloud(dir + "000001.pcd");
  ASSERT_TRUE(map.ok()) << map.status();
  ASSERT_TRUE(sub.ok()) << sub.status();
  const Eigen::Isometry3d truth = ReadMatrix(dir + "T_0_1.txt");
  const Eigen::Vector3f shift(200.0f, 0.0f, 0.0f);
  Cloud doubled = *map->cloud;
  for (const auto& p : map->cloud->points) {
    pcl::PointXYZ q = p;
    q.getVector3fMap() += shift;
    doubled.push_back(q);
  }
  Cloud near;  // the sub-map: what the robot saw within 40 m
  for (const auto& p : sub->cloud->points) {
    if (p.getVector3fMap().head<2>().norm() < 40.0f) near.push_back(p);
  }
  PresetOverrides ov;
  ov.voxel_size = 0.5;
  auto options = MakePreset("default", ov);
  ASSERT_TRUE(options.ok());
  auto index = MapIndex::Build(doubled, *options);
  ASSERT_TRUE(index.ok()) << index.status();
  auto result = Align(*index, near, *options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->hypotheses.size(), 2u) << "both copies, nothing else above the cut";
  double sum = 0.0;
  bool at_copy[2] = {false, false};
  for (const Hypothesis& h : result->hypotheses) {
    EXPECT_GT(h.confidence, 0.35);
    EXPECT_LT(h.confidence, 0.65);
    sum += h.confidence;
    for (int copy = 0; copy < 2; ++copy) {
      const Eigen::Isometry3d T = Eigen::Translation3d(copy * shift.cast<double>()) * truth;
      const PoseError e = ComputePoseError(h.T_map_submap, T);
      // Measured: 0.18 m and 0.21 deg from each copy's truth (the pair's own error: KITTI's
      // poses are good to about that).
      if (e.translation < 0.5 && e.rotation < 1.0 * kDeg) at_copy[copy] = true;
    }
  }
  EXPECT_LE(sum, 1.0 + 1e-9);
  EXPECT_TRUE(at_copy[0] && at_copy[1]) << "one hypothesis at each copy";

  // The frame once: one answer, and a sure one (measured 1.000).
  auto single = MapIndex::Build(*map->cloud, *options);
  ASSERT_TRUE(single.ok()) << single.status();
  auto one = Align(*single, near, *options);
  ASSERT_TRUE(one.ok()) << one.status();
  ASSERT_EQ(one->hypotheses.size(), 1u);
  EXPECT_GT(one->hypotheses[0].confidence, 0.8);
}

TEST(RealDataLas, AutzenTileLoadsInMetresWithAnOffset) {
  const std::string path = testing::DataDir() + "/aerial/autzen_trim.las";
  MAPALIGN_REQUIRE_DATA(path);
  LoadOptions o;
  o.las_units = LengthUnit::kFeet;
  auto tile = LoadCloud(path, o);
  ASSERT_TRUE(tile.ok()) << tile.status();
  EXPECT_EQ(tile->cloud->size(), 110000u);
  EXPECT_GT(tile->offset.norm(), 1e5);  // recentred: float keeps centimetres
  // A sub-map cut from the tile under a random motion registers back.
  PresetOverrides ov;
  ov.voxel_size = 1.0;
  auto options = MakePreset("default", ov);
  ASSERT_TRUE(options.ok());
  auto index = MapIndex::Build(*tile->cloud, *options);
  ASSERT_TRUE(index.ok()) << index.status();
  auto crop = std::make_shared<Cloud>();
  for (const auto& p : *tile->cloud) {
    if (std::hypot(p.x - 20.0f, p.y + 10.0f) < 45.0f) crop->push_back(p);
  }
  const Eigen::Isometry3d T_sub_map = RandomTransform(77, 30.0);
  auto result = Align(*index, *TransformCloud(*crop, T_sub_map), *options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_FALSE(result->hypotheses.empty());
  const PoseError e = ComputePoseError(result->hypotheses[0].T_map_submap, T_sub_map.inverse());
  RecordProperty("e_t_m", std::to_string(e.translation));
  RecordProperty("e_r_deg", std::to_string(e.rotation / kDeg));
  // Measured 0.043 m, 0.037 deg (the crop is the map's own points).
  EXPECT_LT(e.translation, 0.15);
  EXPECT_LT(e.rotation, 0.2 * kDeg);
}

}  // namespace
}  // namespace mapalign
