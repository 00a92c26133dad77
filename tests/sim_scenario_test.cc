// Tests of the search-and-rescue simulator: ray casting by construction, determinism by seed, the
// UAV map's visibility contract (nothing inside the tunnel), its colour and the UGV run's poses.
#include <gtest/gtest.h>
#include <pcl/io/pcd_io.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <string>

#include "core/cloud/io.h"
#include "core/sim/photogrammetry.h"
#include "core/sim/raycast.h"
#include "core/sim/scenario.h"
#include "core/sim/tile_scene.h"
#include "test_util.h"

namespace mapalign {
namespace {

HeightGrid FlatGround(double z, double half = 20.0, double cell = 0.5) {
  HeightGrid g;
  g.origin = Eigen::Vector2d(-half, -half);
  g.cell = cell;
  g.nx = g.ny = static_cast<int>(2 * half / cell) + 1;
  g.z.assign(static_cast<std::size_t>(g.nx) * g.ny, static_cast<float>(z));
  return g;
}

TEST(RayCastTest, PlaneAtKnownDistance) {
  SceneGeometry geo;
  geo.ground = FlatGround(0.0);
  const RayCaster caster(geo);
  auto down = caster.Cast({1, 2, 10}, {0, 0, -1}, 50);
  ASSERT_TRUE(down.has_value());
  EXPECT_NEAR(down->range, 10.0, 1e-6);
  EXPECT_NEAR(down->normal.z(), 1.0, 1e-9);
  auto oblique = caster.Cast({0, 0, 5}, {1, 0, -1}, 50);
  ASSERT_TRUE(oblique.has_value());
  EXPECT_NEAR(oblique->range, 5.0 * std::sqrt(2.0), 1e-6);
  EXPECT_NEAR(oblique->point.x(), 5.0, 1e-6);
  EXPECT_FALSE(caster.Cast({0, 0, 5}, {0, 0, -1}, 4.9).has_value());  // beyond max range
  EXPECT_FALSE(caster.Cast({0, 0, 5}, {0, 0, 1}, 50).has_value());    // looking up
  EXPECT_EQ(down->albedo, kDefaultAlbedo);                            // no albedo grid
  // An albedo grid red in x < 0 and blue in x >= 0: a hit between samples is interpolated.
  geo.ground.albedo.resize(geo.ground.z.size());
  for (int iy = 0; iy < geo.ground.ny; ++iy) {
    for (int ix = 0; ix < geo.ground.nx; ++ix) {
      const bool west = geo.ground.origin.x() + ix * geo.ground.cell < 0;
      geo.ground.albedo[ix + geo.ground.nx * iy] =
          west ? Eigen::Vector3f(1, 0, 0) : Eigen::Vector3f(0, 0, 1);
    }
  }
  const RayCaster painted(geo);
  auto west = painted.Cast({-3, 1, 10}, {0, 0, -1}, 50);
  auto mid = painted.Cast({-0.25, 1, 10}, {0, 0, -1}, 50);
  ASSERT_TRUE(west.has_value() && mid.has_value());
  EXPECT_TRUE(west->albedo.isApprox(Eigen::Vector3f(1, 0, 0)));
  EXPECT_TRUE(mid->albedo.isApprox(Eigen::Vector3f(0.5f, 0, 0.5f), 1e-5f));
}

TEST(RayCastTest, BoxesAndCylinders) {
  SceneGeometry geo;
  SceneBox box;
  box.T_world_box.translation() = Eigen::Vector3d(10, 0, 0);
  box.half_extents = Eigen::Vector3d(1, 1, 1);
  box.albedo = Eigen::Vector3f(0.1f, 0.2f, 0.3f);
  geo.boxes.push_back(box);
  SceneBox turned;  // a unit cube turned 45 deg about z: its edge faces the ray
  turned.T_world_box.translation() = Eigen::Vector3d(0, -10, 0);
  turned.T_world_box.linear() =
      Eigen::AngleAxisd(M_PI / 4, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  turned.half_extents = Eigen::Vector3d(1, 1, 1);
  geo.boxes.push_back(turned);
  geo.cylinders.push_back({Eigen::Vector3d(0, 5, 0), 1.0, 2.0, Eigen::Vector3f(0.7f, 0.6f, 0.5f)});
  const RayCaster caster(geo, 1.0);
  auto hx = caster.Cast({0, 0, 0}, {1, 0, 0}, 50);
  ASSERT_TRUE(hx.has_value());
  EXPECT_NEAR(hx->range, 9.0, 1e-9);
  EXPECT_NEAR(hx->normal.x(), -1.0, 1e-9);
  EXPECT_EQ(hx->albedo, Eigen::Vector3f(0.1f, 0.2f, 0.3f));  // the colour rides on the hit
  auto ht = caster.Cast({0, 0, 0}, {0, -1, 0}, 50);
  ASSERT_TRUE(ht.has_value());
  EXPECT_NEAR(ht->range, 10.0 - std::sqrt(2.0), 1e-9);
  auto hc = caster.Cast({0, 0, 1}, {0, 1, 0}, 50);
  ASSERT_TRUE(hc.has_value());
  EXPECT_NEAR(hc->range, 4.0, 1e-9);
  EXPECT_EQ(hc->albedo, Eigen::Vector3f(0.7f, 0.6f, 0.5f));
  auto top = caster.Cast({0, 5, 10}, {0, 0, -1}, 50);  // onto the cylinder's top disc
  ASSERT_TRUE(top.has_value());
  EXPECT_NEAR(top->range, 8.0, 1e-9);
  EXPECT_FALSE(caster.Cast({0, 0, 5}, {1, 0, 0}, 50).has_value());   // above the box
  EXPECT_FALSE(caster.Cast({10, 0, 0}, {1, 0, 0}, 50).has_value());  // from inside the box
}

TEST(LidarTest, FlatGroundRings) {
  SceneGeometry geo;
  geo.ground = FlatGround(0.0, 60.0, 1.0);
  const RayCaster caster(geo);
  LidarParams lidar;
  lidar.range_noise = 0.0;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = Eigen::Vector3d(0, 0, 1.0);
  const CloudPtr scan = SimulateLidarScan(caster, T, lidar, 1);
  // 8 of 16 channels look down; the -1 deg one meets the plane at 57 m, beyond the 45 m range.
  ASSERT_EQ(scan->size(), 7u * 900u);
  double min_range = 1e9;
  for (const auto& p : *scan) {
    EXPECT_NEAR(p.z, -1.0, 1e-4);
    min_range = std::min(min_range, static_cast<double>(p.getVector3fMap().norm()));
  }
  EXPECT_NEAR(min_range, 1.0 / std::sin(lidar.max_elevation), 1e-3);  // the -15 deg beam
}

UavMapParams SparseUav() {
  UavMapParams p;
  p.ray_spacing = 0.8;
  p.voxel = 0.2;
  return p;
}

UgvRunParams ShortRun(int scans) {
  UgvRunParams p;
  p.scans = scans;
  p.lidar.azimuth_step = 0.0175;  // 1 deg: a coarse, fast sensor
  return p;
}

TEST(ScenarioTest, DeterministicBySeed) {
  OutdoorSiteParams sp;
  sp.seed = 3;
  auto a = MakeOutdoorSite(sp);
  auto b = MakeOutdoorSite(sp);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_EQ(a->geometry.boxes.size(), b->geometry.boxes.size());
  auto ma = SimulateUavMap(*a, SparseUav());
  auto mb = SimulateUavMap(*b, SparseUav());
  ASSERT_TRUE(ma.ok() && mb.ok());
  ASSERT_EQ((*ma)->size(), (*mb)->size());
  for (std::size_t i = 0; i < (*ma)->size(); ++i) {
    ASSERT_EQ((**ma)[i].getVector3fMap(), (**mb)[i].getVector3fMap()) << i;
  }
  auto ra = SimulateUgvRun(*a, ShortRun(3));
  auto rb = SimulateUgvRun(*b, ShortRun(3));
  ASSERT_TRUE(ra.ok() && rb.ok());
  for (int i = 0; i < 3; ++i) {
    ASSERT_EQ(ra->scans[i].points->size(), rb->scans[i].points->size());
    for (std::size_t j = 0; j < ra->scans[i].points->size(); ++j) {
      ASSERT_EQ((*ra->scans[i].points)[j].getVector3fMap(),
                (*rb->scans[i].points)[j].getVector3fMap());
    }
  }
  // The coloured map: the same points, bit for bit, and the same colours for the same seed.
  auto ca = SimulateColouredUavMap(*a, SparseUav());
  auto cb = SimulateColouredUavMap(*b, SparseUav());
  ASSERT_TRUE(ca.ok() && cb.ok());
  ASSERT_EQ((*ca)->size(), (*ma)->size());
  ASSERT_EQ((*cb)->size(), (*ma)->size());
  for (std::size_t i = 0; i < (*ca)->size(); ++i) {
    ASSERT_EQ((**ca)[i].getVector3fMap(), (**ma)[i].getVector3fMap()) << i;
    ASSERT_EQ((**ca)[i].rgba, (**cb)[i].rgba) << i;
  }
  // Another seed: another layout and other noise.
  sp.seed = 4;
  auto c = MakeOutdoorSite(sp);
  ASSERT_TRUE(c.ok());
  auto mc = SimulateUavMap(*c, SparseUav());
  ASSERT_TRUE(mc.ok());
  EXPECT_NE((*ma)->size(), (*mc)->size());
}

// Mean 8-bit colour of the map's points inside `box`, and how many there are.
Eigen::Vector3d MeanColour(const ColourCloud& map, const SceneBox& box, std::size_t* count) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  *count = 0;
  for (const auto& q : map) {
    if (!InsideBox(box, q.getVector3fMap().cast<double>())) continue;
    sum += Eigen::Vector3d(q.r, q.g, q.b);
    ++*count;
  }
  return *count > 0 ? Eigen::Vector3d(sum / static_cast<double>(*count)) : sum;
}

TEST(ScenarioTest, ColouredUavMap) {
  auto site = MakeOutdoorSite();
  ASSERT_TRUE(site.ok());
  auto map = SimulateColouredUavMap(*site, SparseUav());
  ASSERT_TRUE(map.ok()) << map.status();
  std::set<std::uint32_t> distinct;
  std::size_t grey = 0;
  for (const auto& q : **map) {
    distinct.insert(q.rgba & 0xffffffu);
    grey += (q.r == q.g && q.g == q.b) ? 1 : 0;
  }
  EXPECT_GT(distinct.size(), 2000u);     // shading and noise, not a few flat colours
  EXPECT_LT(grey, (*map)->size() / 20);  // coloured, not grey
  // Open ground at the UGV's start (the path keeps objects away) against the first building's roof.
  const HeightGrid& g = site->geometry.ground;
  SceneBox ground_patch;
  ground_patch.T_world_box.translation() = Eigen::Vector3d(-16, -15, g.HeightAt(-16, -15));
  ground_patch.half_extents = Eigen::Vector3d(2.0, 0.8, 0.3);
  const SceneBox& building = site->geometry.boxes[3];  // after the tunnel's walls and roof
  ASSERT_GT(building.half_extents.z(), 4.0);
  SceneBox roof = building;
  roof.T_world_box.translation() +=
      building.T_world_box.linear().col(2) * building.half_extents.z();
  roof.half_extents = building.half_extents - Eigen::Vector3d(0.5, 0.5, 0.0);
  roof.half_extents.z() = 0.3;
  std::size_t n_ground = 0, n_roof = 0;
  const Eigen::Vector3d c_ground = MeanColour(**map, ground_patch, &n_ground);
  const Eigen::Vector3d c_roof = MeanColour(**map, roof, &n_roof);
  ASSERT_GT(n_ground, 10u);
  ASSERT_GT(n_roof, 100u);
  EXPECT_GT((c_ground - c_roof).lpNorm<1>(), 20.0)
      << c_ground.transpose() << " / " << c_roof.transpose();
  // Earthy ground: red over blue.
  EXPECT_GT(c_ground.x(), c_ground.z() + 10.0) << c_ground.transpose();
}

TEST(ScenarioTest, ColourPcdReadsBack) {
  auto site = MakeIndoorSite();
  ASSERT_TRUE(site.ok());
  UavMapParams u = SparseUav();
  u.ray_spacing = 1.0;
  u.voxel = 0.5;
  auto map = SimulateColouredUavMap(*site, u);
  ASSERT_TRUE(map.ok()) << map.status();
  const std::string path =
      (std::filesystem::path(::testing::TempDir()) / "sim_colour_map.pcd").string();
  ASSERT_TRUE(SaveColourPcd(path, **map).ok());
  // core/cloud/io.cc takes x y z of it, as every map reader does.
  auto xyz = LoadCloud(path);
  ASSERT_TRUE(xyz.ok()) << xyz.status();
  ASSERT_EQ(xyz->cloud->size(), (*map)->size());
  EXPECT_EQ(xyz->dropped_nonfinite, 0u);
  for (std::size_t i = 0; i < (*map)->size(); ++i) {
    ASSERT_EQ(xyz->cloud->at(i).getVector3fMap(), (*map)->at(i).getVector3fMap()) << i;
  }
  // PCL reads it as pcl::PointXYZRGB, colour included.
  pcl::PointCloud<pcl::PointXYZRGB> back;
  ASSERT_EQ(pcl::io::loadPCDFile(path, back), 0);
  ASSERT_EQ(back.size(), (*map)->size());
  for (std::size_t i = 0; i < back.size(); ++i) {
    ASSERT_EQ(back[i].getVector3fMap(), (*map)->at(i).getVector3fMap()) << i;
    ASSERT_EQ(back[i].rgba, (*map)->at(i).rgba) << i;
  }
  std::filesystem::remove(path);
}

// The FIELDS line of a PCD file's header.
std::string PcdFields(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("FIELDS", 0) == 0) return line;
  }
  return "";
}

TEST(SimulateToolTest, ColouredMapXyzScansAndManifest) {
  const std::string dir =
      ::testing::TempDir() + "/mapalign_sim_colour." + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  const std::string cmd = std::string(MAPALIGN_TOOL_PATH) + " simulate --scene indoor --out " +
                          dir + " --scans 1 --uav-ray-spacing 1.0 --map-voxel 0.5 > /dev/null";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd;
  std::ifstream mf(dir + "/manifest.json");
  const nlohmann::json m = nlohmann::json::parse(mf);
  EXPECT_EQ(m["version"], 1);  // an optional key: no version change
  EXPECT_EQ(m["map_fields"], nlohmann::json::array({"x", "y", "z", "rgb"}));
  EXPECT_EQ(PcdFields(dir + "/map.pcd"), "FIELDS x y z rgb");
  EXPECT_EQ(PcdFields(dir + "/scans/scan_0000.pcd"), "FIELDS x y z");  // a LiDAR has no colour
  auto map = LoadCloud(dir + "/map.pcd");
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_GT(map->cloud->size(), 1000u);
  EXPECT_TRUE(std::filesystem::exists(dir + "/map_topdown.png"));
  std::filesystem::remove_all(dir);
}

TEST(SimulateToolTest, OutdoorAirborneLidarMapAndIndoorRefused) {
  const std::string dir = ::testing::TempDir() + "/mapalign_sim_als." + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  const std::string tool = MAPALIGN_TOOL_PATH;
  std::string cmd = tool + " simulate --scene outdoor --uav-map lidar --out " + dir +
                    " --scans 1 --uav-ray-spacing 1.5 > /dev/null";
  int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd;
  std::ifstream mf(dir + "/manifest.json");
  const nlohmann::json m = nlohmann::json::parse(mf);
  EXPECT_EQ(m["uav"]["kind"], "airborne_lidar");
  EXPECT_EQ(m["uav"]["point_spacing"], 1.5);
  EXPECT_EQ(m["map_fields"], nlohmann::json::array({"x", "y", "z"}));
  EXPECT_EQ(PcdFields(dir + "/map.pcd"), "FIELDS x y z");
  cmd = tool + " simulate --scene indoor --uav-map lidar --out " + dir + "-indoor 2> /dev/null";
  status = std::system(cmd.c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 2) << cmd;
  std::filesystem::remove_all(dir);
}

TEST(ScenarioTest, NothingInsideTheTunnelFromTheAir) {
  auto site = MakeOutdoorSite();
  ASSERT_TRUE(site.ok());
  ASSERT_EQ(site->hidden_from_uav.size(), 1u);
  UavMapParams p = SparseUav();
  p.ray_spacing = 0.4;
  auto map = SimulateUavMap(*site, p);
  ASSERT_TRUE(map.ok());
  ASSERT_GT((*map)->size(), 50000u);
  std::size_t inside = 0, on_roof = 0;
  const SceneBox& tunnel = site->hidden_from_uav.front();
  SceneBox roof = tunnel;  // the slab above the interior
  roof.T_world_box.translation().z() += tunnel.half_extents.z() + 0.6;
  roof.half_extents.z() = 0.6;
  for (const auto& q : **map) {
    const Eigen::Vector3d v = q.getVector3fMap().cast<double>();
    inside += InsideBox(tunnel, v) ? 1 : 0;
    on_roof += InsideBox(roof, v) ? 1 : 0;
  }
  EXPECT_EQ(inside, 0u);
  EXPECT_GT(on_roof, 500u);  // the tunnel is seen, from above
  // The UGV, driving through, does see the interior.
  UgvRunParams r = ShortRun(30);
  auto run = SimulateUgvRun(*site, r);
  ASSERT_TRUE(run.ok());
  std::size_t ugv_inside = 0;
  for (const auto& s : run->scans) {
    for (const auto& q : *s.points) {
      ugv_inside += InsideBox(tunnel, s.T_map_scan * q.getVector3fMap().cast<double>()) ? 1 : 0;
    }
  }
  EXPECT_GT(ugv_inside, 1000u);
}

TEST(ScenarioTest, AirborneLidarSurveyIsSparseAndSeesTheTunnelOnlyFromAbove) {
  auto site = MakeOutdoorSite();
  ASSERT_TRUE(site.ok());
  AirborneLidarParams p;
  auto map = SimulateAirborneLidarMap(*site, p);
  ASSERT_TRUE(map.ok()) << map.status();
  // One first return per ground sample (a few rays leave the site's edge unhit).
  const Eigen::Vector2d extent = site->max_xy - site->min_xy;
  const double samples = extent.x() * extent.y() / (p.point_spacing * p.point_spacing);
  EXPECT_GT((*map)->size(), 0.9 * samples);
  EXPECT_LE((*map)->size(), samples + extent.y() / p.point_spacing + 1);
  std::size_t inside = 0;
  for (const auto& q : **map) {
    inside += InsideBox(site->hidden_from_uav.front(), q.getVector3fMap().cast<double>()) ? 1 : 0;
  }
  EXPECT_EQ(inside, 0u);
  // Deterministic by seed; another seed samples elsewhere.
  auto again = SimulateAirborneLidarMap(*site, p);
  ASSERT_TRUE(again.ok());
  ASSERT_EQ((*again)->size(), (*map)->size());
  EXPECT_EQ((*again)->points[100].getVector3fMap(), (*map)->points[100].getVector3fMap());
  p.seed = 2;
  auto other = SimulateAirborneLidarMap(*site, p);
  ASSERT_TRUE(other.ok());
  EXPECT_NE((*other)->points[100].getVector3fMap(), (*map)->points[100].getVector3fMap());
  AirborneLidarParams bad;
  bad.point_spacing = 0.0;
  EXPECT_EQ(SimulateAirborneLidarMap(*site, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
  bad = AirborneLidarParams();
  bad.max_range = 10.0;  // below the flight height
  EXPECT_EQ(SimulateAirborneLidarMap(*site, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ScenarioTest, RunPosesAndDrift) {
  auto site = MakeIndoorSite();
  ASSERT_TRUE(site.ok());
  UgvRunParams p = ShortRun(12);
  auto run = SimulateUgvRun(*site, p);
  ASSERT_TRUE(run.ok());
  ASSERT_EQ(run->scans.size(), 12u);
  EXPECT_TRUE(run->scans[0].T_odom_scan.isApprox(Eigen::Isometry3d::Identity()));
  for (const auto& s : run->scans) {
    EXPECT_TRUE((run->T_map_odom * s.T_odom_scan).isApprox(s.T_map_scan, 1e-9));
    EXPECT_GT(s.points->size(), 5000u);
    for (const auto& q : *s.points) ASSERT_LE(q.getVector3fMap().norm(), p.lidar.max_range + 0.2);
  }
  EXPECT_NEAR(
      (run->scans[1].T_map_scan.translation() - run->scans[0].T_map_scan.translation()).norm(), 0.8,
      0.01);
  p.drift.translation = 0.05;
  p.drift.yaw = 0.01;
  auto drifted = SimulateUgvRun(*site, p);
  ASSERT_TRUE(drifted.ok());
  const auto& last = drifted->scans.back();
  const double err = (drifted->T_map_odom * last.T_odom_scan).translation().x() -
                     last.T_map_scan.translation().x();
  EXPECT_GT(std::abs(err) + std::abs((drifted->T_map_odom * last.T_odom_scan).translation().y() -
                                     last.T_map_scan.translation().y()),
            1e-3);
  // Same points: drift changes the odometry, not what the sensor sees.
  EXPECT_EQ(drifted->scans[5].points->size(), run->scans[5].points->size());
}

TEST(ScenarioTest, RejectsBadParameters) {
  auto site = MakeOutdoorSite();
  ASSERT_TRUE(site.ok());
  UgvRunParams p;
  p.scans = 100000;  // longer than the path
  EXPECT_EQ(SimulateUgvRun(*site, p).status().code(), absl::StatusCode::kInvalidArgument);
  UavMapParams u;
  u.ray_spacing = 0;
  EXPECT_EQ(SimulateUavMap(*site, u).status().code(), absl::StatusCode::kInvalidArgument);
  OutdoorSiteParams o;
  o.camera_altitude = -1;
  EXPECT_FALSE(MakeOutdoorSite(o).ok());
}

TEST(ScenarioTest, AerialTileSite) {
  const std::string path = testing::DataDir() + "/aerial/autzen_trim.las";
  MAPALIGN_REQUIRE_DATA(path);
  LoadOptions lo;
  lo.las_units = LengthUnit::kFeet;
  auto tile = LoadCloud(path, lo);
  ASSERT_TRUE(tile.ok()) << tile.status();
  AerialTileSiteParams p;
  p.path_length = 20;
  auto site = MakeAerialTileSite(tile->cloud, p);
  ASSERT_TRUE(site.ok()) << site.status();
  EXPECT_GE(site->path.size(), 10u);
  auto run = SimulateUgvRun(*site, ShortRun(5));
  ASSERT_TRUE(run.ok()) << run.status();
  for (const auto& s : run->scans) EXPECT_GT(s.points->size(), 1000u);
}

// --- 3-D scenes from a tile, ground LiDAR presets, photogrammetry -------------------------------

// A small synthetic ALS tile (~2 points/m^2, like autzen_trim): ground sloping 5 % along x (class
// 2, half the returns under crowns), a flat-roofed building and trees (crown points scattered
// between base and top, class 1).
struct SynthTile {
  CloudPtr cloud = std::make_shared<Cloud>();
  std::vector<std::uint8_t> classes;
};
double SynthGround(double x, double /*y*/) { return 100.0 + 0.05 * x; }
constexpr double kRoofZ = 100.0 + 0.05 * 20 + 8.0;  // roof 8 m above the ground at its centre
bool InBuilding(double x, double y) { return x > 10 && x < 30 && y > -10 && y < 6; }
// A pond: water returns nothing, so the tile has no point there.
bool InPond(double x, double y) { return x > 35 && x < 55 && y > -35 && y < -15; }
const Eigen::Vector2d kTrees[] = {{-25, 0}, {-25, 18}, {-40, -20}};
constexpr double kCrownRadius = 3.0, kCrownBase = 3.5, kTreeTop = 9.0;

SynthTile MakeSynthTile() {
  SynthTile t;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> n(0.0, 0.03);
  const auto add = [&](double x, double y, double z, std::uint8_t c) {
    t.cloud->push_back(PointT(static_cast<float>(x), static_cast<float>(y), static_cast<float>(z)));
    t.classes.push_back(c);
  };
  for (double y = -40; y <= 40; y += 0.7) {
    for (double x = -60; x <= 60; x += 0.7) {
      const double px = x + 0.6 * u(rng), py = y + 0.6 * u(rng);
      if (InPond(px, py)) continue;
      if (InBuilding(px, py)) {
        add(px, py, kRoofZ + n(rng), 1);
        continue;
      }
      bool under = false;
      for (const auto& c : kTrees) {
        under = under || (Eigen::Vector2d(px, py) - c).norm() < kCrownRadius;
      }
      if (under && u(rng) < 0.5) continue;
      add(px, py, SynthGround(px, py) + n(rng), 2);
    }
  }
  for (const auto& c : kTrees) {
    for (int i = 0; i < 120; ++i) {
      const double r = kCrownRadius * std::sqrt(u(rng)), a = 2 * M_PI * u(rng);
      const double x = c.x() + r * std::cos(a), y = c.y() + r * std::sin(a);
      add(x, y, SynthGround(x, y) + kCrownBase + (kTreeTop - kCrownBase) * std::sqrt(u(rng)), 1);
    }
  }
  t.cloud->width = static_cast<std::uint32_t>(t.cloud->size());
  t.cloud->height = 1;
  return t;
}

TileSceneParams SynthSceneParams() {
  TileSceneParams p;
  p.path_length = 60;
  p.min_goal_distance = 30;
  return p;
}

// The crown box over `xy` (the one whose footprint holds it and whose base is highest), or null.
const SceneBox* CrownAt(const SceneGeometry& g, const Eigen::Vector2d& xy) {
  for (const auto& b : g.boxes) {
    const Eigen::Vector3d l = b.T_world_box.inverse() * Eigen::Vector3d(xy.x(), xy.y(), 0);
    if (std::abs(l.x()) <= b.half_extents.x() && std::abs(l.y()) <= b.half_extents.y()) return &b;
  }
  return nullptr;
}

TEST(TileSceneTest, BuildingPrismsTreesAndTerrain) {
  const SynthTile tile = MakeSynthTile();
  for (const bool classified : {true, false}) {
    SCOPED_TRACE(classified ? "classified" : "unclassified");
    TileSceneStats st;
    auto site = MakeTileScene3d(tile.cloud, classified ? tile.classes : std::vector<std::uint8_t>{},
                                SynthSceneParams(), &st);
    ASSERT_TRUE(site.ok()) << site.status();
    EXPECT_EQ(st.classified_terrain, classified);
    const auto& g = site->geometry;
    // Terrain follows the ground, also under the building (no ground return there).
    for (const Eigen::Vector2d& q : {Eigen::Vector2d(20, -2), Eigen::Vector2d(-25, 0),
                                     Eigen::Vector2d(0, 20), Eigen::Vector2d(-50, -30)}) {
      EXPECT_NEAR(g.ground.HeightAt(q.x(), q.y()), SynthGround(q.x(), q.y()), 0.5) << q.transpose();
    }
    // The building is a prism from below the terrain to the roof.
    const SceneBox* roof = CrownAt(g, {20, -2});
    ASSERT_NE(roof, nullptr);
    const double roof_top = roof->T_world_box.translation().z() + roof->half_extents.z();
    const double roof_bottom = roof->T_world_box.translation().z() - roof->half_extents.z();
    EXPECT_NEAR(roof_top, kRoofZ, 0.2);
    EXPECT_LT(roof_bottom, SynthGround(20, -2));
    EXPECT_GT(st.building_cells, 40);
    // Each tree: a trunk near its centre, a crown over it starting well above the ground.
    for (const auto& c : kTrees) {
      double best = 1e9;
      const SceneCylinder* trunk = nullptr;
      for (const auto& cyl : g.cylinders) {
        const double d = (cyl.base.head<2>() - c).norm();
        if (d < best) {
          best = d;
          trunk = &cyl;
        }
      }
      ASSERT_NE(trunk, nullptr);
      EXPECT_LT(best, 1.5) << c.transpose();
      const SceneBox* crown = CrownAt(g, trunk->base.head<2>());
      ASSERT_NE(crown, nullptr);
      const double base = crown->T_world_box.translation().z() - crown->half_extents.z() -
                          SynthGround(c.x(), c.y());
      const double top = crown->T_world_box.translation().z() + crown->half_extents.z() -
                         SynthGround(c.x(), c.y());
      EXPECT_GE(base, 2.4);
      EXPECT_LE(base, 5.5);
      EXPECT_NEAR(top, kTreeTop, 1.0);
      // The trunk reaches the crown from below the terrain.
      EXPECT_LT(trunk->base.z(), SynthGround(c.x(), c.y()));
      EXPECT_GT(trunk->base.z() + trunk->height,
                crown->T_world_box.translation().z() - crown->half_extents.z());
    }
    std::string trunks;
    for (const auto& cyl : g.cylinders) {
      trunks += " (" + std::to_string(cyl.base.x()) + ", " + std::to_string(cyl.base.y()) + ")";
    }
    EXPECT_EQ(st.trunks, 3) << trunks;
    // The pond has no data: marked void (its inner part; the edge cells see the shore's points).
    const HeightGrid& gr = g.ground;
    ASSERT_EQ(site->ground_void.size(), gr.z.size());
    const auto void_at = [&](double x, double y) {
      const int ix = static_cast<int>(std::lround((x - gr.origin.x()) / gr.cell));
      const int iy = static_cast<int>(std::lround((y - gr.origin.y()) / gr.cell));
      return site->ground_void[ix + gr.nx * iy] != 0;
    };
    EXPECT_TRUE(void_at(45, -25));
    EXPECT_FALSE(void_at(0, 20));
    EXPECT_GT(st.void_cells, 10);
    EXPECT_GE(site->path.size(), 60u);
  }
}

TEST(TileSceneTest, GroundLidarSeesTrunkAndUnderTheCrown) {
  const SynthTile tile = MakeSynthTile();
  auto site = MakeTileScene3d(tile.cloud, tile.classes, SynthSceneParams());
  ASSERT_TRUE(site.ok()) << site.status();
  const RayCaster caster(site->geometry);
  // The scene's trunk of the first tree (within a cell of its true centre, tested above).
  Eigen::Vector2d tree = kTrees[0];
  for (const auto& cyl : site->geometry.cylinders) {
    if ((cyl.base.head<2>() - kTrees[0]).norm() < 2.0) tree = cyl.base.head<2>();
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  // OS1-64 (+22.5 deg) 7 m away: its upper beams reach the crown base (2.7 m above it) under
  // the crown; HDL-32's +10.67 deg would need 14 m.
  const LidarParams lidar = Os64Lidar();
  T.translation() =
      Eigen::Vector3d(tree.x() + 7, tree.y(), SynthGround(tree.x() + 7, 0) + lidar.sensor_height);
  const CloudPtr scan = SimulateLidarScan(caster, T, lidar, 1);
  int trunk = 0, underside = 0, ground_under = 0;
  for (const auto& q : *scan) {
    const Eigen::Vector3d p = T * Eigen::Vector3d(q.x, q.y, q.z);
    const double h = p.z() - SynthGround(p.x(), p.y());
    const double r = (p.head<2>() - tree).norm();
    if (r < 0.8 && h > 0.3 && h < 2.0) ++trunk;
    if (r < 2.5 && std::abs(h) < 0.15) ++ground_under;
    if (r < 2.5 && h > 2.4 && h < 5.5) ++underside;  // inside the crown's footprint, from below
  }
  EXPECT_GT(trunk, 20);
  EXPECT_GT(ground_under, 50);  // the space under the crown is free: the ground there is seen
  EXPECT_GT(underside, 20);     // and the crown's underside
}

TEST(TileSceneTest, WalkDiffersBySeedAndFollowsTheSlope) {
  const SynthTile tile = MakeSynthTile();
  TileSceneParams p = SynthSceneParams();
  auto a = MakeTileScene3d(tile.cloud, tile.classes, p);
  auto b = MakeTileScene3d(tile.cloud, tile.classes, p);
  p.seed = 2;
  auto c = MakeTileScene3d(tile.cloud, tile.classes, p);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  ASSERT_EQ(a->path.size(), b->path.size());
  for (std::size_t i = 0; i < a->path.size(); ++i) EXPECT_EQ(a->path[i], b->path[i]);
  EXPECT_GT((a->path.front() - c->path.front()).norm(), 1.0);
  UgvRunParams run_params;
  run_params.scans = 3;
  run_params.lidar = Os64Lidar();
  run_params.lidar.azimuth_step = 2 * M_PI / 256;  // coarse: the poses are under test
  auto run = SimulateUgvRun(*a, run_params);
  ASSERT_TRUE(run.ok()) << run.status();
  for (const auto& s : run->scans) {
    // The sensor's z axis is the terrain's normal (5 % along x where the terrain was sampled;
    // filled terrain, under the building or the pond, is harmonic and keeps that plane).
    const Eigen::Vector3d up = s.T_map_scan.linear().col(2);
    EXPECT_NEAR(std::atan2(-up.x(), up.z()), std::atan(0.05), 0.006)
        << s.T_map_scan.translation().transpose();
    EXPECT_NEAR(up.y(), 0.0, 0.006);
    const Eigen::Vector3d o = s.T_map_scan.translation();
    EXPECT_NEAR(o.z() - SynthGround(o.x(), o.y()), 0.8, 0.05);
    EXPECT_GT(s.points->size(), 1000u);
  }
  // Nothing in the free space: the path keeps off the building.
  for (const auto& q : a->path) {
    EXPECT_FALSE(InBuilding(q.x(), q.y())) << q.transpose();
    EXPECT_FALSE(InPond(q.x(), q.y())) << q.transpose();
  }
}

TEST(TileSceneTest, LidarPresets) {
  for (const char* name : {"vlp16", "hdl32", "os64"}) EXPECT_TRUE(LidarPreset(name).ok()) << name;
  EXPECT_FALSE(LidarPreset("hdl64").ok());
  const LidarParams h = Hdl32Lidar(), o = Os64Lidar();
  EXPECT_EQ(h.channels, 32);
  EXPECT_NEAR(h.min_elevation * 180 / M_PI, -30.67, 1e-9);
  EXPECT_NEAR(h.max_elevation * 180 / M_PI, 10.67, 1e-9);
  EXPECT_EQ(h.max_range, 70.0);
  EXPECT_EQ(o.channels, 64);
  EXPECT_NEAR(o.max_elevation * 180 / M_PI, 22.5, 1e-9);
  EXPECT_EQ(o.max_range, 100.0);
}

PhotogrammetryParams FastPhoto() {
  PhotogrammetryParams p;
  p.ray_spacing = 2.0;
  return p;
}

// Points on the building's four walls, between 1 m above the ground and 1 m under the roof.
int WallPoints(const Cloud& cloud) {
  int n = 0;
  for (const auto& q : cloud) {
    const double h = q.z - SynthGround(q.x, q.y);
    if (h < 1.0 || q.z > kRoofZ - 1.0) continue;
    // The prism's walls lie on the 2 m object grid, within a metre of the true ones.
    const bool in_x = q.x > 9 && q.x<31, in_y = q.y> - 11 && q.y < 7;
    const bool wall_x = (std::abs(q.x - 10) < 1.2 || std::abs(q.x - 30) < 1.2) && in_y;
    const bool wall_y = (std::abs(q.y + 10) < 1.2 || std::abs(q.y - 6) < 1.2) && in_x;
    if (wall_x || wall_y) ++n;
  }
  return n;
}

TEST(PhotogrammetryTest, NothingUnderCrownsWallsFromObliques) {
  const SynthTile tile = MakeSynthTile();
  auto site = MakeTileScene3d(tile.cloud, tile.classes, SynthSceneParams());
  ASSERT_TRUE(site.ok()) << site.status();
  PhotogrammetryParams p = FastPhoto();
  p.outlier_fraction = 0;
  PhotogrammetryStats st;
  auto map = SimulatePhotogrammetryMap(*site, p, &st);
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_GT(st.images, 100);
  EXPECT_LT(st.accepted, st.hits);  // some hits are seen by one image only
  int under = 0, crown_top = 0, ground = 0, pond = 0;
  for (const auto& q : **map) {
    if (InPond(q.x + 4, q.y) && InPond(q.x - 4, q.y) && InPond(q.x, q.y + 4) &&
        InPond(q.x, q.y - 4)) {
      ++pond;  // more than a cell and a half from the shore
    }
    const double h = q.z - SynthGround(q.x, q.y);
    for (const auto& c : kTrees) {
      const double r = (Eigen::Vector2d(q.x, q.y) - c).norm();
      if (r < 1.5 && h > 0.5 && h < 2.0) ++under;
      if (r < 1.5 && h > 8.0) ++crown_top;
    }
    if (std::abs(h) < 0.3 && (Eigen::Vector2d(q.x, q.y) - Eigen::Vector2d(0, 20)).norm() < 5)
      ++ground;
  }
  EXPECT_EQ(under, 0);
  EXPECT_EQ(pond, 0);  // no data in the tile: no reconstruction
  EXPECT_GT(crown_top, 20);
  EXPECT_GT(ground, 0.5 * M_PI * 25 / (p.voxel * p.voxel));  // open ground is dense
  p.obliques = false;
  auto nadir = SimulatePhotogrammetryMap(*site, p);
  ASSERT_TRUE(nadir.ok()) << nadir.status();
  const int with = WallPoints(**map), without = WallPoints(**nadir);
  EXPECT_GT(with, 200);
  EXPECT_GT(with, 3 * without) << with << " vs " << without;
}

TEST(PhotogrammetryTest, OutlierShareAndDeterminism) {
  const SynthTile tile = MakeSynthTile();
  auto site = MakeTileScene3d(tile.cloud, tile.classes, SynthSceneParams());
  ASSERT_TRUE(site.ok()) << site.status();
  PhotogrammetryStats st;
  auto a = SimulatePhotogrammetryMap(*site, FastPhoto(), &st);
  auto b = SimulatePhotogrammetryMap(*site, FastPhoto());
  PhotogrammetryParams other = FastPhoto();
  other.seed = 2;
  auto c = SimulatePhotogrammetryMap(*site, other);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  EXPECT_NEAR(static_cast<double>(st.outliers) / (*a)->size(), 0.01, 0.001);
  EXPECT_EQ(st.inliers + st.outliers, (*a)->size());
  ASSERT_EQ((*a)->size(), (*b)->size());
  for (std::size_t i = 0; i < (*a)->size(); ++i) {
    ASSERT_EQ((**a)[i].getVector3fMap(), (**b)[i].getVector3fMap()) << i;
  }
  bool differs = (*a)->size() != (*c)->size();
  for (std::size_t i = 0; !differs && i < (*a)->size(); ++i) {
    differs = (**a)[i].getVector3fMap() != (**c)[i].getVector3fMap();
  }
  EXPECT_TRUE(differs);
  // With colour: the same points; crowns green, roofs grey.
  auto coloured = SimulateColouredPhotogrammetryMap(*site, FastPhoto());
  ASSERT_TRUE(coloured.ok()) << coloured.status();
  ASSERT_EQ((*coloured)->size(), (*a)->size());
  int green = 0, crown = 0;
  for (std::size_t i = 0; i < (*a)->size(); ++i) {
    const auto& q = (**coloured)[i];
    ASSERT_EQ(q.getVector3fMap(), (**a)[i].getVector3fMap()) << i;
    if (i < st.inliers && (Eigen::Vector2d(q.x, q.y) - kTrees[0]).norm() < 1.5 &&
        q.z - SynthGround(q.x, q.y) > 8.0) {
      ++crown;
      green += q.g > q.r && q.g > q.b;
    }
  }
  EXPECT_GT(crown, 10);
  EXPECT_GT(green, 0.8 * crown);
  // Outliers far from any surface: about half of them (the uniform ones) lie > 1 m off the scene.
  const RayCaster caster(site->geometry);
  int far = 0;
  for (const auto& q : **a) {
    const auto down = caster.Cast(Eigen::Vector3d(q.x, q.y, 200), {0, 0, -1}, 300);
    if (down && std::abs(down->point.z() - q.z) > 1.0 && q.z > down->point.z()) ++far;
  }
  EXPECT_GT(far, 0.3 * st.outliers);
}

TEST(TileSceneTest, RealTile3d) {
  const std::string path = testing::DataDir() + "/aerial/autzen_trim.las";
  MAPALIGN_REQUIRE_DATA(path);
  auto tile = LoadAerialTile(path, LengthUnit::kFeet);
  ASSERT_TRUE(tile.ok()) << tile.status();
  LoadOptions lo;
  lo.las_units = LengthUnit::kFeet;
  auto plain = LoadCloud(path, lo);
  ASSERT_TRUE(plain.ok()) << plain.status();
  ASSERT_EQ(tile->cloud->size(), plain->cloud->size());  // the same points as LoadCloud
  EXPECT_EQ(tile->offset, plain->offset);
  EXPECT_EQ((*tile->cloud)[123].getVector3fMap(), (*plain->cloud)[123].getVector3fMap());
  TileSceneStats st;
  TileSceneParams p;
  p.path_length = 300;
  auto site = MakeTileScene3d(tile->cloud, tile->classification, p, &st);
  ASSERT_TRUE(site.ok()) << site.status();
  EXPECT_TRUE(st.classified_terrain);
  EXPECT_GT(st.buildings, 5);
  EXPECT_GT(st.trunks, 20);
  // Without its classes the tile gives nearly the same terrain where there is data.
  TileSceneStats st_plain;
  auto unclassified = MakeTileScene3d(tile->cloud, {}, p, &st_plain);
  ASSERT_TRUE(unclassified.ok()) << unclassified.status();
  EXPECT_FALSE(st_plain.classified_terrain);
  std::vector<double> diff;
  const HeightGrid& ga = site->geometry.ground;
  const HeightGrid& gb = unclassified->geometry.ground;
  ASSERT_EQ(ga.z.size(), gb.z.size());
  for (std::size_t k = 0; k < ga.z.size(); ++k) {
    if (!site->ground_void[k]) diff.push_back(std::abs(ga.z[k] - gb.z[k]));
  }
  ASSERT_FALSE(diff.empty());
  std::sort(diff.begin(), diff.end());
  EXPECT_LT(diff[diff.size() / 2], 0.1);
  EXPECT_LT(diff[diff.size() * 9 / 10], 0.5);
  UgvRunParams run_params;
  run_params.scans = 2;
  run_params.lidar = Hdl32Lidar();
  auto run = SimulateUgvRun(*site, run_params);
  ASSERT_TRUE(run.ok()) << run.status();
  for (const auto& s : run->scans) EXPECT_GT(s.points->size(), 10000u);
}

TEST(SimulateToolTest, TileSceneHdl32Photogrammetry) {
  const std::string tile = testing::DataDir() + "/aerial/autzen_trim.las";
  MAPALIGN_REQUIRE_DATA(tile);
  const std::string dir = ::testing::TempDir() + "/mapalign_sim_tile." + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  const std::string cmd = std::string(MAPALIGN_TOOL_PATH) + " simulate --scene tile --tile " +
                          tile + " --tile-scene 3d --lidar hdl32 --uav-map photogrammetry" +
                          " --uav-ray-spacing 4 --map-voxel 0.5 --scans 2 --seed 3 --out " + dir +
                          " > /dev/null";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd;
  std::ifstream mf(dir + "/manifest.json");
  const nlohmann::json m = nlohmann::json::parse(mf);
  EXPECT_EQ(m["lidar"]["preset"], "hdl32");
  EXPECT_EQ(m["lidar"]["channels"], 32);
  EXPECT_EQ(m["uav"]["kind"], "photogrammetry");
  EXPECT_EQ(m["tile_scene"]["kind"], "3d");
  EXPECT_EQ(m["map_fields"], nlohmann::json::array({"x", "y", "z", "rgb"}));
  EXPECT_EQ(PcdFields(dir + "/map.pcd"), "FIELDS x y z rgb");
  auto map = LoadCloud(dir + "/map.pcd");
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_GT(map->cloud->size(), 10000u);
  EXPECT_TRUE(std::filesystem::exists(dir + "/map_topdown.png"));
  EXPECT_EQ(m["scans"].size(), 2u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mapalign
