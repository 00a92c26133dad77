// The cross-view stages: gravity from a sub-map, height-above-terrain grids, the exhaustive grid
// search, and the pipeline with them (core/crossview, CrossViewParams), on a synthetic town.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <random>

#include "core/crossview/bev.h"
#include "core/crossview/gravity.h"
#include "core/crossview/ncc_window.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/map_index.h"
#include "core/pipeline/presets.h"

namespace mapalign {
namespace {

constexpr double kDeg = M_PI / 180.0;

struct Building {
  double x0, y0, x1, y1, height;
};

// Terrain of the town: a gentle slope with a bump [m].
double Terrain(double x, double y) { return 0.02 * x + 0.01 * y + 0.5 * std::sin(x / 15.0); }

// A 120 x 120 m town of `n` buildings, seeded.
std::vector<Building> Town(std::uint64_t seed, int n = 26) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> pos(-55.0, 50.0), size(4.0, 14.0), h(3.0, 12.0);
  std::vector<Building> out;
  while (static_cast<int>(out.size()) < n) {
    Building b;
    b.x0 = pos(rng);
    b.y0 = pos(rng);
    b.x1 = b.x0 + size(rng);
    b.y1 = b.y0 + size(rng);
    b.height = h(rng);
    bool overlaps = false;
    for (const Building& o : out) {
      overlaps =
          overlaps || (b.x0 < o.x1 + 4 && o.x0 < b.x1 + 4 && b.y0 < o.y1 + 4 && o.y0 < b.y1 + 4);
    }
    if (!overlaps) out.push_back(b);
  }
  return out;
}

const Building* Inside(const std::vector<Building>& town, double x, double y) {
  for (const Building& b : town) {
    if (x >= b.x0 && x <= b.x1 && y >= b.y0 && y <= b.y1) return &b;
  }
  return nullptr;
}

// Seeded sensor noise (a perfectly regular grid gives identical descriptors, on which FLANN's
// k-means clustering of the map side crawls).
float Jitter(std::mt19937_64& rng) {
  return static_cast<float>(std::normal_distribution<double>(0.0, 0.02)(rng));
}

// What a drone sees: terrain and roofs every `step` m (z up, map frame).
CloudPtr AerialMap(const std::vector<Building>& town, double step = 0.5) {
  std::mt19937_64 rng(7);
  auto c = std::make_shared<Cloud>();
  for (double x = -60; x <= 60; x += step) {
    for (double y = -60; y <= 60; y += step) {
      const Building* b = Inside(town, x, y);
      const double z = Terrain(x, y) + (b != nullptr ? b->height : 0.0);
      c->push_back(PointT(static_cast<float>(x) + Jitter(rng), static_cast<float>(y) + Jitter(rng),
                          static_cast<float>(z) + Jitter(rng)));
    }
  }
  return c;
}

// What a ground robot at (cx, cy) sees within `range` m: the terrain around it and the walls of
// the buildings up to 2.5 m above the terrain (map frame).
CloudPtr GroundView(const std::vector<Building>& town, double cx, double cy, double range) {
  auto c = std::make_shared<Cloud>();
  const auto near = [&](double x, double y) {
    return (x - cx) * (x - cx) + (y - cy) * (y - cy) <= range * range;
  };
  for (double x = cx - range; x <= cx + range; x += 0.3) {
    for (double y = cy - range; y <= cy + range; y += 0.3) {
      if (near(x, y) && Inside(town, x, y) == nullptr) {
        c->push_back(PointT(static_cast<float>(x), static_cast<float>(y),
                            static_cast<float>(Terrain(x, y))));
      }
    }
  }
  for (const Building& b : town) {
    const double e = 0.25;
    for (double t = 0; t <= 1.0; t += 0.01) {
      const double xs[4] = {b.x0 + t * (b.x1 - b.x0), b.x1, b.x0 + t * (b.x1 - b.x0), b.x0};
      const double ys[4] = {b.y0, b.y0 + t * (b.y1 - b.y0), b.y1, b.y0 + t * (b.y1 - b.y0)};
      for (int s = 0; s < 4; ++s) {
        if (!near(xs[s], ys[s])) continue;
        for (double h = 0; h <= 2.5; h += e) {
          c->push_back(PointT(static_cast<float>(xs[s]), static_cast<float>(ys[s]),
                              static_cast<float>(Terrain(xs[s], ys[s]) + h)));
        }
      }
    }
  }
  return c;
}

CloudPtr Transformed(const Cloud& cloud, const Eigen::Isometry3d& T) {
  auto out = std::make_shared<Cloud>();
  for (const PointT& p : cloud.points) {
    PointT q;
    q.getVector3fMap() = (T * p.getVector3fMap().cast<double>()).cast<float>();
    out->push_back(q);
  }
  return out;
}

// T_sub_map: the sub-map frame is the map frame turned by `yaw`, tilted by `tilt` about a
// horizontal axis, and shifted.
Eigen::Isometry3d SubFromMap(double yaw, double tilt) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(tilt, Eigen::Vector3d(0.6, 0.8, 0.0)) *
                Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(13.0, -41.0, 3.5);
  return T;
}

double RotationError(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const Eigen::Matrix3d d = a.transpose() * b;
  return std::acos(std::clamp((d.trace() - 1.0) / 2.0, -1.0, 1.0));
}

TEST(Gravity, RecoversTheTiltOfASubmap) {
  const auto town = Town(1);
  const Eigen::Isometry3d T_sub_map = SubFromMap(0.7, 8.0 * kDeg);
  const CloudPtr sub = Transformed(*GroundView(town, 5.0, 2.0, 35.0), T_sub_map);
  auto g = EstimateGravity(*sub);
  ASSERT_TRUE(g.ok()) << g.status();
  const Eigen::Vector3d true_up = T_sub_map.linear() * Eigen::Vector3d::UnitZ();
  EXPECT_LT(std::acos(std::min(1.0, g->up.dot(true_up))), 1.5 * kDeg);
  EXPECT_NEAR(g->tilt, 8.0 * kDeg, 1.5 * kDeg);
  EXPECT_GT(g->ground_normals, 100);
  // From a sample of the normals (every n-th point's, their neighbourhoods from all points): the
  // same up within a fraction of a degree, and counts of the points the sample stands for.
  GravityParams few;
  few.max_normals = 1000;
  auto s = EstimateGravity(*sub, few);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_LT(std::acos(std::min(1.0, s->up.dot(g->up))), 0.3 * kDeg);
  EXPECT_LT(std::acos(std::min(1.0, s->up_ground.dot(g->up_ground))), 0.3 * kDeg);
  EXPECT_NEAR(s->ground_normals, g->ground_normals, 0.2 * g->ground_normals);
}

TEST(Gravity, BadInputAndNoGround) {
  EXPECT_EQ(EstimateGravity(Cloud()).status().code(), absl::StatusCode::kInvalidArgument);
  GravityParams bad;
  bad.voxel = 0;
  Cloud one;
  one.push_back(PointT(0, 0, 0));
  EXPECT_EQ(EstimateGravity(one, bad).status().code(), absl::StatusCode::kInvalidArgument);
  GravityParams no_normals;
  no_normals.max_normals = 0;
  EXPECT_EQ(EstimateGravity(one, no_normals).status().code(), absl::StatusCode::kInvalidArgument);
  // A single wall: no ground within the allowed tilt of +z.
  Cloud wall;
  for (double x = 0; x < 20; x += 0.2) {
    for (double z = 0; z < 5; z += 0.2) wall.push_back(PointT(x, 0.0f, z));
  }
  EXPECT_EQ(EstimateGravity(wall).status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST(BevGrid, HeightAboveTerrainIsClampedAndTerrainFollowsTheGround) {
  Cloud c;
  for (double x = 0; x < 40; x += 0.5) {
    for (double y = 0; y < 40; y += 0.5) {
      const bool box = x >= 10 && x < 16 && y >= 10 && y < 16;
      c.push_back(PointT(x, y, box ? 7.0f : 1.0f));
    }
  }
  auto g = BuildBevGrid(c, 1.0);
  ASSERT_TRUE(g.ok()) << g.status();
  EXPECT_EQ(g->nx, 40);
  EXPECT_EQ(g->ny, 40);
  const auto at = [&](const std::vector<float>& v, int x, int y) { return v[x + g->nx * y]; };
  EXPECT_FLOAT_EQ(at(g->height, 12, 12), 2.0f);   // 6 m above the terrain, clamped
  EXPECT_FLOAT_EQ(at(g->terrain, 12, 12), 1.0f);  // the roof is not terrain
  EXPECT_FLOAT_EQ(at(g->height, 30, 30), 0.0f);
  EXPECT_FLOAT_EQ(at(g->terrain, 30, 30), 1.0f);
  EXPECT_FLOAT_EQ(at(g->top, 12, 12), 7.0f);  // the top surface keeps the roof
  EXPECT_FLOAT_EQ(at(g->top, 30, 30), 1.0f);
  EXPECT_EQ(BuildBevGrid(Cloud(), 1.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(BuildBevGrid(c, 0.0).status().code(), absl::StatusCode::kInvalidArgument);
  auto cell = ChooseBevCell(c);
  ASSERT_TRUE(cell.ok());
  EXPECT_NEAR(*cell, 1.25, 1e-6);  // 4 points per m^2: 0.5 m spacing, x 2.5
}

TEST(BevMap, AboveTopShareIsNearZeroAtTheTruePoseOnly) {
  const auto town = Town(3);
  const CloudPtr map_cloud = AerialMap(town);
  auto grid = BuildBevGrid(*map_cloud, 1.0);
  ASSERT_TRUE(grid.ok()) << grid.status();
  auto map = BevMap::Build(std::move(*grid), BevGridParams{}, 60.0);
  ASSERT_TRUE(map.ok()) << map.status();
  // The view in the map frame: at the identity, walls stand under the roofs' edges.
  const CloudPtr view = GroundView(town, 0.0, 0.0, 35.0);
  std::size_t on = 0;
  EXPECT_LT(AboveTopShare(*map, *view, Eigen::Isometry3d::Identity(), 1.0, &on), 0.01);
  EXPECT_GT(on, view->size() / 2);
  // Moved sideways, walls stand on open ground: in space the drone saw empty.
  Eigen::Isometry3d moved = Eigen::Isometry3d::Identity();
  moved.translation() = Eigen::Vector3d(17.0, -9.0, 0.0);
  EXPECT_GT(AboveTopShare(*map, *view, moved, 1.0), 0.05);
  // Lifted 3 m, everything floats above the terrain and most of it above the roofs.
  Eigen::Isometry3d lifted = Eigen::Isometry3d::Identity();
  lifted.translation().z() = 3.0;
  EXPECT_GT(AboveTopShare(*map, *view, lifted, 1.0), 0.5);
  // Off the grid: no point on an observed cell, share 0.
  Eigen::Isometry3d away = Eigen::Isometry3d::Identity();
  away.translation().x() = 1000.0;
  EXPECT_EQ(AboveTopShare(*map, *view, away, 1.0, &on), 0.0);
  EXPECT_EQ(on, 0u);
}

TEST(BevSearch, FindsTheYawAndPositionOfAGroundView) {
  const auto town = Town(1);
  auto grid = BuildBevGrid(*AerialMap(town), 1.0);
  ASSERT_TRUE(grid.ok());
  auto map = BevMap::Build(std::move(*grid), {}, 50.0);
  ASSERT_TRUE(map.ok()) << map.status();
  const Eigen::Isometry3d T_sub_map = SubFromMap(2.3, 0.0);
  const CloudPtr sub = Transformed(*GroundView(town, -10.0, 8.0, 35.0), T_sub_map);
  const Eigen::Vector3d centre = T_sub_map * Eigen::Vector3d(-10.0, 8.0, 0.0);
  auto prepared = PrepareBevSubmap(*map, *sub, centre);
  ASSERT_TRUE(prepared.ok()) << prepared.status();
  BevSearchStats stats;
  auto c = SearchBev(*map, *prepared, {}, &stats);
  ASSERT_TRUE(c.ok()) << c.status();
  ASSERT_FALSE(c->empty());
  EXPECT_EQ(stats.yaw_bins, 90);
  const Eigen::Isometry3d truth = T_sub_map.inverse();
  const Eigen::Isometry3d& best = c->front().T_map_aligned;
  EXPECT_LT(RotationError(best.linear(), truth.linear()), 2.0 * kDeg);
  EXPECT_LT((best * centre - truth * centre).norm(), 1.5);
  EXPECT_GT(c->front().score, 0.5);
  // The score at the true pose is at least as good as a shifted one's.
  EXPECT_GT(ScoreBevPose(*map, *prepared, truth),
            ScoreBevPose(*map, *prepared, Eigen::Translation3d(8, 0, 0) * truth));
}

TEST(BevSearch, BadInput) {
  const auto town = Town(1);
  auto grid = BuildBevGrid(*AerialMap(town, 1.0), 1.0);
  ASSERT_TRUE(grid.ok());
  EXPECT_EQ(BevMap::Build(*grid, {}, 0.0).status().code(), absl::StatusCode::kInvalidArgument);
  auto map = BevMap::Build(*grid, {}, 40.0);
  ASSERT_TRUE(map.ok());
  EXPECT_EQ(PrepareBevSubmap(*map, Cloud(), Eigen::Vector3d::Zero()).status().code(),
            absl::StatusCode::kInvalidArgument);
  const CloudPtr sub = GroundView(town, 0, 0, 20);
  EXPECT_EQ(PrepareBevSubmap(*map, *sub, Eigen::Vector3d(NAN, 0, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  // Nothing of the sub-map within the radius of the centre.
  EXPECT_EQ(PrepareBevSubmap(*map, *sub, Eigen::Vector3d(500, 0, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  auto prepared = PrepareBevSubmap(*map, *sub, Eigen::Vector3d::Zero());
  ASSERT_TRUE(prepared.ok());
  BevSearchParams bad;
  bad.yaw_step = 0;
  EXPECT_EQ(SearchBev(*map, *prepared, bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = {};
  bad.fine_yaw_step = 2 * bad.yaw_step;
  EXPECT_EQ(SearchBev(*map, *prepared, bad).status().code(), absl::StatusCode::kInvalidArgument);
}

// The shift sums of one row offset the plain way: cell by cell, shift by shift.
ShiftSums ReferenceShiftSums(const RasterCells& c, const std::vector<float>& grid, int nx, int ny,
                             int ux, int uy, int dy, int reach) {
  ShiftSums s;
  for (std::size_t i = 0; i < c.a.size(); ++i) {
    for (int dx = -reach; dx <= reach; ++dx) {
      const int mx = c.x[i] + ux + dx, my = c.y[i] + uy + dy;
      if (mx < 0 || my < 0 || mx >= nx || my >= ny) continue;
      const double b = grid[mx + static_cast<std::size_t>(nx) * my];
      if (std::isnan(b)) continue;
      const double a = c.a[i];
      const int l = dx + reach;
      s.n[l] += 1;
      s.sa[l] += a;
      s.saa[l] += a * a;
      s.sb[l] += b;
      s.sbb[l] += b * b;
      s.sab[l] += a * b;
    }
  }
  return s;
}

// Both kernels give the plain sums bit for bit: every reach, shifts that put cells over every
// edge of the grid, unobserved (NaN) map cells, negative map values.
TEST(ShiftSums, BothKernelsGiveThePlainSumsBitForBit) {
  if (!HasVectorisedShiftSums()) {
    std::printf("[  NOTE    ] no AVX2 on this CPU: only the scalar kernel is checked\n");
  }
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<float> value(-3.0f, 9.0f), unit(0.0f, 1.0f);
  const int nx = 23, ny = 17;
  std::vector<float> grid(static_cast<std::size_t>(nx) * ny);
  for (float& v : grid) v = unit(rng) < 0.2f ? NAN : value(rng);
  RasterCells cells;
  std::uniform_int_distribution<int> cx(0, 14), cy(0, 10);
  for (int i = 0; i < 300; ++i) {
    cells.x.push_back(cx(rng));
    cells.y.push_back(cy(rng));
    cells.a.push_back(std::max(0.0f, value(rng)));
  }
  const ShiftGrid g{grid.data(), nx, ny};
  int compared = 0;
  for (int reach = 0; reach <= kMaxShiftReach; ++reach) {
    for (int ux = -16; ux <= 12; ux += 2) {
      for (int uy = -12; uy <= 9; uy += 3) {
        for (int dy = -reach; dy <= reach; ++dy) {
          const ShiftSums want = ReferenceShiftSums(cells, grid, nx, ny, ux, uy, dy, reach);
          for (const bool vectorised : {false, true}) {
            ShiftSums got;
            SumShiftsOfRow(cells, g, ux, uy, dy, reach, vectorised, &got);
            ASSERT_EQ(std::memcmp(&want, &got, sizeof want), 0)
                << "reach " << reach << " shift " << ux << "," << uy << "," << dy << " vectorised "
                << vectorised;
            ++compared;
          }
        }
      }
    }
  }
  EXPECT_GT(compared, 1000);
}

// The search with the vector kernel and without: the same candidates, bit for bit.
TEST(BevSearch, VectorisedSearchGivesTheSameCandidates) {
  const auto town = Town(2);
  auto grid = BuildBevGrid(*AerialMap(town), 1.0);
  ASSERT_TRUE(grid.ok());
  auto map = BevMap::Build(std::move(*grid), {}, 50.0);
  ASSERT_TRUE(map.ok()) << map.status();
  const CloudPtr sub = Transformed(*GroundView(town, 5.0, -6.0, 35.0), SubFromMap(0.7, 0.0));
  auto prepared = PrepareBevSubmap(*map, *sub, SubFromMap(0.7, 0.0) * Eigen::Vector3d(5, -6, 0));
  ASSERT_TRUE(prepared.ok()) << prepared.status();
  BevSearchParams p;
  p.vectorised = false;
  auto plain = SearchBev(*map, *prepared, p);
  p.vectorised = true;
  auto fast = SearchBev(*map, *prepared, p);
  ASSERT_TRUE(plain.ok() && fast.ok());
  ASSERT_FALSE(plain->empty());
  ASSERT_EQ(plain->size(), fast->size());
  for (std::size_t i = 0; i < plain->size(); ++i) {
    EXPECT_EQ((*plain)[i].score, (*fast)[i].score);
    EXPECT_EQ((*plain)[i].overlap, (*fast)[i].overlap);
    EXPECT_EQ((*plain)[i].yaw, (*fast)[i].yaw);
    EXPECT_TRUE((*plain)[i].T_map_aligned.matrix() == (*fast)[i].T_map_aligned.matrix());
  }
}

// The pipeline: the default preset with no gravity given and a tilted, turned sub-map.
class CrossViewAlign : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    PresetOverrides ov;
    ov.voxel_size = 0.5;
    ov.descriptor_radius = 1.0;  // the tests use the grid; small supports keep the map side cheap
    auto o = MakePreset("default", ov);
    ASSERT_TRUE(o.ok());
    options_ = new AlignParams(*o);
    town_ = new std::vector<Building>(Town(1));
    auto index = MapIndex::Build(*AerialMap(*town_), *options_);
    ASSERT_TRUE(index.ok()) << index.status();
    index_ = new MapIndex(std::move(*index));
  }
  static void TearDownTestSuite() {
    delete index_;
    delete options_;
    delete town_;
  }
  static AlignParams* options_;
  static MapIndex* index_;
  static std::vector<Building>* town_;
};
AlignParams* CrossViewAlign::options_ = nullptr;
MapIndex* CrossViewAlign::index_ = nullptr;
std::vector<Building>* CrossViewAlign::town_ = nullptr;

TEST_F(CrossViewAlign, RegistersATiltedSubmapWithoutGravityGiven) {
  ASSERT_NE(index_->bev(), nullptr);
  EXPECT_GT(index_->info().bev_cell, 0.0);
  const Eigen::Isometry3d T_sub_map = SubFromMap(-2.0, 6.0 * kDeg);
  const CloudPtr sub = Transformed(*GroundView(*town_, 12.0, -6.0, 35.0), T_sub_map);
  AlignParams o = *options_;
  o.crossview.mode = CrossViewMode::kOnly;
  o.hypotheses.min_confidence = 0.0;
  auto r = Align(*index_, *sub, o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->diagnostics.gravity_estimated);
  EXPECT_NEAR(r->diagnostics.gravity_tilt, 6.0 * kDeg, 1.5 * kDeg);
  EXPECT_EQ(r->diagnostics.descriptors, 0u);  // kOnly skips the descriptor stages
  ASSERT_FALSE(r->hypotheses.empty());
  const Hypothesis& h = r->hypotheses.front();
  const Eigen::Isometry3d truth = T_sub_map.inverse();
  EXPECT_TRUE(h.from_grid);
  // Within a grid cell at the robot and a few yaw steps (the aerial map has roofs, not the walls
  // the robot sees, so ICP has little to pull on here: GCC's build ends under 1 deg off, clang's
  // sanitizer build on a neighbouring candidate 2.7 deg off), inside the 3 m / 5 deg of a success.
  const Eigen::Vector3d robot = T_sub_map * Eigen::Vector3d(12.0, -6.0, Terrain(12.0, -6.0));
  EXPECT_LT((h.T_map_submap * robot - truth * robot).norm(), 1.5);
  EXPECT_LT(RotationError(h.T_map_submap.linear(), truth.linear()), 3.5 * kDeg);
  EXPECT_GT(h.grid_score, 0.5);
}

TEST_F(CrossViewAlign, NegativeCandidateCountsAreInvalid) {
  const CloudPtr sub = GroundView(*town_, 12.0, -6.0, 35.0);
  for (int which = 0; which < 3; ++which) {
    AlignParams o = *options_;
    int* count[] = {&o.crossview.refine_candidates, &o.crossview.prescore_candidates,
                    &o.crossview.wide_candidates};
    *count[which] = -1;
    EXPECT_EQ(Align(*index_, *sub, o).status().code(), absl::StatusCode::kInvalidArgument) << which;
  }
}

// The wide pass goes to at least the narrow pass's few: fewer asked for is as many.
TEST_F(CrossViewAlign, TheWidePassReachesAtLeastTheNarrowFew) {
  const CloudPtr sub = GroundView(*town_, 12.0, -6.0, 35.0);
  AlignParams o = *options_;
  o.crossview.wide_candidates = o.crossview.refine_candidates;
  auto as_many = Align(*index_, *sub, o);
  o.crossview.wide_candidates = 0;
  auto none = Align(*index_, *sub, o);
  ASSERT_TRUE(as_many.ok()) << as_many.status();
  ASSERT_TRUE(none.ok()) << none.status();
  ASSERT_FALSE(none->hypotheses.empty());
  ASSERT_EQ(none->hypotheses.size(), as_many->hypotheses.size());
  EXPECT_TRUE(none->hypotheses[0].T_map_submap.isApprox(as_many->hypotheses[0].T_map_submap, 0.0));
}

TEST_F(CrossViewAlign, OnlyModeNeedsAGridAndTheIndexKeepsItOnDisk) {
  const std::string path = (std::filesystem::temp_directory_path() / "crossview_test.idx").string();
  ASSERT_TRUE(index_->Save(path).ok());
  auto loaded = MapIndex::Load(path);
  std::filesystem::remove(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  ASSERT_NE(loaded->bev(), nullptr);
  EXPECT_EQ(loaded->info().bev_cell, index_->info().bev_cell);
  EXPECT_EQ(loaded->info().vertical_share, index_->info().vertical_share);
  // Bit for bit, NaN (unobserved) included.
  const auto& a = loaded->bev()->grid().height;
  const auto& b = index_->bev()->grid().height;
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size() * sizeof(float)), 0);
  EXPECT_EQ(loaded->bev()->grid().nx, index_->bev()->grid().nx);

  // An index built with the search off has no grid; asking for the search alone is refused.
  PresetOverrides ov;
  ov.voxel_size = 1.0;
  ov.descriptor_radius = 2.0;
  auto o = MakePreset("default", ov);
  ASSERT_TRUE(o.ok());
  o->crossview.mode = CrossViewMode::kOff;
  auto plain = MapIndex::Build(*AerialMap(*town_, 1.0), *o);
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ(plain->bev(), nullptr);
  o->crossview.mode = CrossViewMode::kOnly;
  EXPECT_EQ(Align(*plain, *GroundView(*town_, 0, 0, 30), *o).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

// A map seen from above (roofs and terrain) sends wide sub-maps to the grid alone in kAuto, with
// the answer of kOnly; a narrow sub-map, or the rule turned off, keeps the descriptor stages.
TEST_F(CrossViewAlign, AMapSeenFromAboveSearchesWideSubmapsOnTheGridAlone) {
  const CrossViewParams& cv = options_->crossview;
  EXPECT_LT(index_->info().vertical_share, 0.1);
  ASSERT_TRUE(IsTopDownMap(*index_, cv));
  const CloudPtr wide = GroundView(*town_, 12.0, -6.0, 35.0);
  AlignParams o = *options_;
  o.hypotheses.min_confidence = 0.0;
  auto automatic = Align(*index_, *wide, o);
  ASSERT_TRUE(automatic.ok()) << automatic.status();
  EXPECT_TRUE(automatic->diagnostics.descriptors_skipped);
  EXPECT_EQ(automatic->diagnostics.descriptors, 0u);
  ASSERT_FALSE(automatic->hypotheses.empty());
  o.crossview.mode = CrossViewMode::kOnly;
  auto only = Align(*index_, *wide, o);
  ASSERT_TRUE(only.ok()) << only.status();
  EXPECT_FALSE(only->diagnostics.descriptors_skipped);  // asked for, not chosen
  ASSERT_EQ(only->hypotheses.size(), automatic->hypotheses.size());
  EXPECT_TRUE(
      only->hypotheses[0].T_map_submap.isApprox(automatic->hypotheses[0].T_map_submap, 0.0));

  o.crossview.mode = CrossViewMode::kAuto;
  o.crossview.top_down_vertical_share = 0.0;  // never
  auto never = Align(*index_, *wide, o);
  ASSERT_TRUE(never.ok()) << never.status();
  EXPECT_FALSE(never->diagnostics.descriptors_skipped);
  EXPECT_GT(never->diagnostics.descriptors, 0u);

  o.crossview.top_down_vertical_share = cv.top_down_vertical_share;
  AlignRequest with_prior;  // only the descriptors read a prior
  with_prior.prior = PositionPrior{Eigen::Vector3d(12.0, -6.0, 0.0), 60.0};
  auto prior = Align(*index_, *wide, o, with_prior);
  ASSERT_TRUE(prior.ok()) << prior.status();
  EXPECT_FALSE(prior->diagnostics.descriptors_skipped);
  EXPECT_GT(prior->diagnostics.descriptors, 0u);

  const CloudPtr narrow = GroundView(*town_, 12.0, -6.0, 8.0);  // 16 m across: no grid search
  auto small = Align(*index_, *narrow, o);
  ASSERT_TRUE(small.ok()) << small.status();
  EXPECT_FALSE(small->diagnostics.descriptors_skipped);
  EXPECT_GT(small->diagnostics.descriptors, 0u);

  o.crossview.top_down_vertical_share = 1.5;
  EXPECT_EQ(Align(*index_, *wide, o).status().code(), absl::StatusCode::kInvalidArgument);
}

// What the grid alone cannot take keeps the descriptors: a crop of the map itself (seen from
// above too, turned and tilted), and a ground view with no ground to take gravity from.
TEST_F(CrossViewAlign, ViewsLikeTheMapsAndViewsWithoutGroundKeepTheDescriptors) {
  AlignParams o = *options_;
  o.hypotheses.min_confidence = 0.0;
  auto crop = std::make_shared<Cloud>();
  const CloudPtr map = AerialMap(*town_);
  for (const PointT& p : *map) {
    if (std::hypot(p.x - 10.0f, p.y + 5.0f) < 30.0f) crop->push_back(p);
  }
  auto aerial = Align(*index_, *Transformed(*crop, SubFromMap(0.7, 25.0 * kDeg)), o);
  ASSERT_TRUE(aerial.ok()) << aerial.status();
  EXPECT_FALSE(aerial->diagnostics.descriptors_skipped);
  EXPECT_GT(aerial->diagnostics.descriptors, 0u);
  EXPECT_LE(aerial->diagnostics.submap_vertical_share,
            o.crossview.view_contrast * index_->info().vertical_share);

  auto walls = std::make_shared<Cloud>();
  const CloudPtr view = GroundView(*town_, 12.0, -6.0, 35.0);
  for (const PointT& p : *view) {
    if (p.z > Terrain(p.x, p.y) + 0.2) walls->push_back(p);
  }
  auto no_ground = Align(*index_, *walls, o);
  ASSERT_TRUE(no_ground.ok()) << no_ground.status();
  EXPECT_GT(no_ground->diagnostics.submap_vertical_share,
            o.crossview.view_contrast * index_->info().vertical_share);
  EXPECT_EQ(no_ground->diagnostics.grid_candidates, 0u);
  EXPECT_FALSE(no_ground->diagnostics.descriptors_skipped);
  EXPECT_GT(no_ground->diagnostics.descriptors, 0u);
}

// A room (a floor and four walls twice its area) is not seen from above.
TEST(CrossViewMaps, TheVerticalShareOfARoomIsItsWalls) {
  std::mt19937_64 rng(3);
  auto room = std::make_shared<Cloud>();
  const auto add = [&](double x, double y, double z) {
    room->push_back(PointT(static_cast<float>(x) + Jitter(rng), static_cast<float>(y) + Jitter(rng),
                           static_cast<float>(z) + Jitter(rng)));
  };
  for (double a = 0.25; a < 20.0; a += 0.5) {
    for (double b = 0.25; b < 20.0; b += 0.5) add(a, b, 0.0);
    for (double z = 0.25; z < 10.0; z += 0.5) {
      add(a, 0.0, z);
      add(a, 20.0, z);
      add(0.0, a, z);
      add(20.0, a, z);
    }
  }
  PresetOverrides ov;
  ov.voxel_size = 0.5;
  ov.descriptor_radius = 1.0;
  auto o = MakePreset("default", ov);
  ASSERT_TRUE(o.ok());
  auto index = MapIndex::Build(*room, *o);
  ASSERT_TRUE(index.ok()) << index.status();
  // 800 m^2 of walls, 400 of floor; the normals at the edges lean.
  EXPECT_NEAR(index->info().vertical_share, 2.0 / 3.0, 0.08);
  EXPECT_FALSE(IsTopDownMap(*index, o->crossview));
  o->crossview.mode = CrossViewMode::kOnly;  // the rule is kAuto's
  EXPECT_FALSE(IsTopDownMap(*index, o->crossview));
}

TEST(CrossViewPresets, OnlyTheDefaultSearchesTheGrid) {
  for (const std::string& name : PresetNames()) {
    auto o = MakePreset(name);
    ASSERT_TRUE(o.ok());
    EXPECT_EQ(o->crossview.mode, name == "default" ? CrossViewMode::kAuto : CrossViewMode::kOff)
        << name;
  }
}

}  // namespace
}  // namespace mapalign
