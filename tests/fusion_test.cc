// core/fusion: the fused OctoMap (carving, sources, versions, snapshots, boxes, .bt), the
// traversability grid on analytic terrain, and the PNG renders.
#include <gtest/gtest.h>
#include <octomap/OcTree.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>
#include <thread>
#include <vector>

#include "core/fusion/fused_map.h"
#include "core/fusion/render.h"
#include "core/fusion/traversability.h"
#include "core/sim/raycast.h"

namespace mapalign {
namespace {

constexpr double kDeg = M_PI / 180.0;

// Points z = f(x, y) on a regular grid of `step` over [x0, x1] x [y0, y1].
CloudPtr SampleSurface(const std::function<double(double, double)>& f, double x0, double x1,
                       double y0, double y1, double step) {
  auto c = std::make_shared<Cloud>();
  for (double x = x0; x <= x1 + 1e-9; x += step) {
    for (double y = y0; y <= y1 + 1e-9; y += step) {
      c->push_back(PointT(float(x), float(y), float(f(x, y))));
    }
  }
  return c;
}

void Append(Cloud* to, const Cloud& from) {
  for (const PointT& p : from) to->push_back(p);
}

// The surface of an axis-aligned box (all faces but the bottom), sampled at `step`.
CloudPtr BoxSurface(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, double step) {
  auto c = std::make_shared<Cloud>();
  for (double x = lo.x(); x <= hi.x() + 1e-9; x += step) {
    for (double y = lo.y(); y <= hi.y() + 1e-9; y += step) {
      c->push_back(PointT(float(x), float(y), float(hi.z())));
    }
  }
  for (double z = lo.z(); z <= hi.z() + 1e-9; z += step) {
    for (double x = lo.x(); x <= hi.x() + 1e-9; x += step) {
      c->push_back(PointT(float(x), float(lo.y()), float(z)));
      c->push_back(PointT(float(x), float(hi.y()), float(z)));
    }
    for (double y = lo.y(); y <= hi.y() + 1e-9; y += step) {
      c->push_back(PointT(float(lo.x()), float(y), float(z)));
      c->push_back(PointT(float(hi.x()), float(y), float(z)));
    }
  }
  return c;
}

SceneBox MakeBox(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  SceneBox b;
  b.T_world_box = Eigen::Translation3d(0.5 * (lo + hi)) * Eigen::Isometry3d::Identity();
  b.half_extents = 0.5 * (hi - lo);
  return b;
}

// A 16-beam spinning LiDAR at `origin` (sensor frame = world axes, translated): points in the
// sensor frame.
CloudPtr LidarScan(const RayCaster& rc, const Eigen::Vector3d& origin, int azimuths = 900) {
  auto c = std::make_shared<Cloud>();
  for (int b = 0; b < 16; ++b) {
    const double el = (-15.0 + 2.0 * b) * kDeg;
    for (int a = 0; a < azimuths; ++a) {
      const double az = 2.0 * M_PI * a / azimuths;
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                              std::sin(el));
      auto hit = rc.Cast(origin, d, 60.0, 0.3);
      if (!hit) continue;
      const Eigen::Vector3d p = hit->point - origin;
      c->push_back(PointT(float(p.x()), float(p.y()), float(p.z())));
    }
  }
  return c;
}

// The toy site: 30 x 30 m flat ground at z = 0, 4 m walls around it, and boxes.
SceneGeometry Site(const std::vector<SceneBox>& boxes) {
  SceneGeometry g;
  g.ground.origin = Eigen::Vector2d(-16, -16);
  g.ground.cell = 1.0;
  g.ground.nx = g.ground.ny = 33;
  g.ground.z.assign(33 * 33, 0.1f);  // mid-voxel: a surface on a voxel face is a corner case
  g.boxes = boxes;
  g.boxes.push_back(MakeBox({-15.5, -15.5, 0}, {-15, 15.5, 4}));
  g.boxes.push_back(MakeBox({15, -15.5, 0}, {15.5, 15.5, 4}));
  g.boxes.push_back(MakeBox({-15.5, -15.5, 0}, {15.5, -15, 4}));
  g.boxes.push_back(MakeBox({-15.5, 15, 0}, {15.5, 15.5, 4}));
  return g;
}

// The UAV's map of the site: ground and tops (aerial view), walls' faces, box A.
CloudPtr UavMap(const Eigen::Vector3d& a_lo, const Eigen::Vector3d& a_hi) {
  auto map = SampleSurface([](double, double) { return 0.1; }, -15, 15, -15, 15, 0.1);
  Append(map.get(), *BoxSurface(a_lo, a_hi, 0.1));
  Append(map.get(), *BoxSurface({-15.5, -15.5, 0}, {-15, 15.5, 4}, 0.2));
  Append(map.get(), *BoxSurface({15, -15.5, 0}, {15.5, 15.5, 4}, 0.2));
  Append(map.get(), *BoxSurface({-15.5, -15.5, 0}, {15.5, -15, 4}, 0.2));
  Append(map.get(), *BoxSurface({-15.5, 15, 0}, {15.5, 15.5, 4}, 0.2));
  return map;
}

bool Occupied(const octomap::OcTree& t, const Eigen::Vector3d& p) {
  const octomap::OcTreeNode* n = t.search(p.x(), p.y(), p.z());
  return n != nullptr && t.isNodeOccupied(n);
}

// Share of the voxels holding `points` (distinct voxels) that are occupied in `t`.
double OccupiedShare(const octomap::OcTree& t, const Cloud& points, double min_z = -1e9) {
  octomap::KeySet keys;
  for (const PointT& p : points) {
    if (p.z < min_z) continue;
    octomap::OcTreeKey k;
    if (t.coordToKeyChecked(p.x, p.y, p.z, k)) keys.insert(k);
  }
  std::size_t occ = 0;
  for (const auto& k : keys) {
    const octomap::OcTreeNode* n = t.search(k);
    if (n != nullptr && t.isNodeOccupied(n)) ++occ;
  }
  return keys.empty() ? 0.0 : double(occ) / double(keys.size());
}

std::unique_ptr<octomap::OcTree> ReadBt(const std::string& bytes) {
  std::istringstream in(bytes);
  auto t = std::make_unique<octomap::OcTree>(0.1);
  if (!t->readBinary(in)) return nullptr;
  return t;
}

// Box A stood at (5, 0) when the UAV flew; the robot drives around with A gone and B at (-5, 4).
class CarvingTest : public ::testing::Test {
 protected:
  void SetUp() override {
    a_lo_ = {4.5, -0.5, 0.1};
    a_hi_ = {5.5, 0.5, 1.5};
    b_lo_ = {-5.5, 3.5, 0.1};
    b_hi_ = {-4.5, 4.5, 1.5};
    uav_ = UavMap(a_lo_, a_hi_);
    auto m = FusedMap::Create(*uav_, {}, 1234);
    ASSERT_TRUE(m.ok()) << m.status();
    map_ = std::move(*m);
    world_ = std::make_unique<RayCaster>(Site({MakeBox(b_lo_, b_hi_)}));
    // A ring of sensor poses around both boxes, 0.8 m above the ground.
    for (int i = 0; i < 10; ++i) {
      const double phi = 2.0 * M_PI * i / 10.0;
      origins_.push_back(Eigen::Vector3d(2.5 * std::cos(phi), 2.0 + 3.5 * std::sin(phi), 0.8));
    }
  }

  void DriveAround() {
    for (const Eigen::Vector3d& o : origins_) {
      auto scan = LidarScan(*world_, o);
      const auto t0 = std::chrono::steady_clock::now();
      auto u = map_->InsertScan(*scan, Eigen::Translation3d(o) * Eigen::Isometry3d::Identity());
      insert_ms_ +=
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      points_ += scan->size();
      ASSERT_TRUE(u.ok()) << u.status();
      updates_.push_back(*u);
    }
  }

  Eigen::Vector3d a_lo_, a_hi_, b_lo_, b_hi_;
  CloudPtr uav_;
  std::unique_ptr<FusedMap> map_;
  std::unique_ptr<RayCaster> world_;
  std::vector<Eigen::Vector3d> origins_;
  std::vector<FusionUpdate> updates_;
  double insert_ms_ = 0.0;
  std::size_t points_ = 0;
};

TEST_F(CarvingTest, AnObstacleThatMovedDisappearsAndTheNewOneAppears) {
  auto a_points = BoxSurface(a_lo_, a_hi_, 0.1);
  auto b_points = BoxSurface(b_lo_, b_hi_, 0.1);
  map_->Read([&](const FusedMapView& v) {
    EXPECT_GT(OccupiedShare(v.tree, *a_points, 0.3), 0.99);  // the UAV saw A
    EXPECT_LT(OccupiedShare(v.tree, *b_points, 0.3), 0.01);  // and no B
    EXPECT_TRUE(v.robot.empty());
    EXPECT_EQ(v.version, 1u);
  });
  DriveAround();
  std::printf("[fusion] %zu scans, %zu points: %.1f ms per scan, %.0f points/s\n", origins_.size(),
              points_, insert_ms_ / origins_.size(), points_ / (insert_ms_ / 1000.0));
  map_->Read([&](const FusedMapView& v) {
    // A's voxels (above the ground) are carved free by the robot's rays...
    EXPECT_LT(OccupiedShare(v.tree, *a_points, 0.3), 0.05);
    // ...B's face towards the ring (x = -4.5, which every sensor sees) is occupied and
    // robot-sourced.
    auto b_face = SampleSurface([](double, double) { return 0.0; }, -4.5, -4.5, 3.6, 4.4, 0.1);
    for (PointT& p : *b_face) p.z = 0.0f;
    auto face = std::make_shared<Cloud>();
    for (double z = 0.3; z < 1.4; z += 0.1) {
      for (const PointT& p : *b_face) face->push_back(PointT(p.x, p.y, float(z)));
    }
    EXPECT_GT(OccupiedShare(v.tree, *face), 0.95);
    octomap::OcTreeKey k = v.tree.coordToKey(-4.5, 4.0, 1.0);
    EXPECT_EQ(v.robot.count(PackVoxelKey(k[0], k[1], k[2])), 1u);
    // The ground around the robot stays: rays stop free_margin short of their endpoints.
    auto ground = SampleSurface([](double, double) { return 0.1; }, -3, 3, -1, 5, 0.2);
    EXPECT_GT(OccupiedShare(v.tree, *ground), 0.9);
    // Far from the robot the UAV base is untouched and not robot-sourced.
    k = v.tree.coordToKey(12.0, -12.0, 0.1);
    EXPECT_TRUE(Occupied(v.tree, {12.0, -12.0, 0.1}));
    EXPECT_EQ(v.robot.count(PackVoxelKey(k[0], k[1], k[2])), 0u);
    EXPECT_EQ(v.version, 1u + origins_.size());
  });
}

TEST_F(CarvingTest, VersionsAndChangedBoxesCoverEachUpdate) {
  std::vector<FusionUpdate> heard;
  const int id = map_->AddListener([&](const FusionUpdate& u) { heard.push_back(u); });
  DriveAround();
  map_->RemoveListener(id);
  ASSERT_EQ(updates_.size(), origins_.size());
  ASSERT_EQ(heard.size(), origins_.size());
  for (std::size_t i = 0; i < updates_.size(); ++i) {
    const FusionUpdate& u = updates_[i];
    EXPECT_EQ(u.version, 2 + i);
    EXPECT_EQ(heard[i].version, u.version);
    EXPECT_GT(u.occupied_cells, 100u);
    EXPECT_GT(u.free_cells, u.occupied_cells);
    // The box holds the sensor origin and every endpoint of the scan.
    const Eigen::Vector3d o = origins_[i];
    EXPECT_TRUE(u.changed.contains(o));
    auto scan = LidarScan(*world_, o);
    for (const PointT& p : *scan) {
      // (float rounding of an endpoint on a voxel face may put it in the neighbouring voxel)
      ASSERT_LT(u.changed.exteriorDistance(o + p.getVector3fMap().cast<double>()), 1e-4)
          << "update " << i << " misses an endpoint";
    }
  }
  const auto since = map_->UpdatesSince(5);
  ASSERT_EQ(since.size(), origins_.size() + 1 - 5);
  EXPECT_EQ(since.front().version, 6u);
  // A removed listener is not called again.
  auto scan = LidarScan(*world_, origins_[0]);
  ASSERT_TRUE(map_->InsertScan(*scan, Eigen::Isometry3d::Identity()).ok());
  EXPECT_EQ(heard.size(), origins_.size());
}

TEST_F(CarvingTest, SnapshotRoundTripAndCorruption) {
  DriveAround();
  const std::string dir = ::testing::TempDir() + "/fusion_snap_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/m.fmap";
  ASSERT_TRUE(map_->SaveSnapshot(path).ok());
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    EXPECT_EQ(e.path().filename(), "m.fmap") << "a temporary file was left behind";
  }
  auto back = FusedMap::LoadSnapshot(path);
  ASSERT_TRUE(back.ok()) << back.status();
  const FusedMapStats a = map_->Stats(), b = (*back)->Stats();
  EXPECT_EQ(a.version, b.version);
  EXPECT_EQ(a.uid, b.uid);
  EXPECT_EQ(a.base_hash, 1234u);
  EXPECT_EQ(b.base_hash, 1234u);
  EXPECT_EQ(a.leaf_nodes, b.leaf_nodes);
  EXPECT_EQ(a.occupied_leaves, b.occupied_leaves);
  EXPECT_EQ(a.robot_voxels, b.robot_voxels);
  EXPECT_GT(b.robot_voxels, 0u);
  auto bt_a = map_->SerializeBt(), bt_b = (*back)->SerializeBt();
  ASSERT_TRUE(bt_a.ok() && bt_b.ok());
  EXPECT_EQ(bt_a->bytes, bt_b->bytes);
  // Log-odds survive: the same next scan gives the same tree in both.
  auto scan = LidarScan(*world_, {0, 0, 0.8});
  const Eigen::Isometry3d T(Eigen::Translation3d(0, 0, 0.8));
  auto ua = map_->InsertScan(*scan, T), ub = (*back)->InsertScan(*scan, T);
  ASSERT_TRUE(ua.ok() && ub.ok());
  EXPECT_EQ(ua->version, ub->version);
  EXPECT_EQ(map_->SerializeBt()->bytes, (*back)->SerializeBt()->bytes);

  std::string bytes;
  {
    std::ifstream f(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  }
  for (std::size_t at : {std::size_t{3}, std::size_t{40}, bytes.size() / 2, bytes.size() - 3}) {
    std::string bad = bytes;
    bad[at] ^= 0x10;
    const std::string p = dir + "/bad.fmap";
    std::ofstream(p, std::ios::binary | std::ios::trunc) << bad;
    EXPECT_EQ(FusedMap::LoadSnapshot(p).status().code(), absl::StatusCode::kDataLoss)
        << "flipped byte " << at;
  }
  const std::string p = dir + "/short.fmap";
  std::ofstream(p, std::ios::binary | std::ios::trunc) << bytes.substr(0, bytes.size() - 100);
  EXPECT_EQ(FusedMap::LoadSnapshot(p).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(FusedMap::LoadSnapshot(dir + "/none.fmap").status().code(),
            absl::StatusCode::kNotFound);
  std::filesystem::remove_all(dir);
}

TEST_F(CarvingTest, BtBytesLoadWithOctoMapsReaderAndBoxesCut) {
  DriveAround();
  auto full = map_->SerializeBt();
  ASSERT_TRUE(full.ok()) << full.status();
  auto tree = ReadBt(full->bytes);
  ASSERT_NE(tree, nullptr);
  EXPECT_EQ(tree->getNumLeafNodes(), full->leaf_nodes);
  EXPECT_EQ(full->leaf_nodes, map_->Stats().leaf_nodes);
  EXPECT_EQ(full->version, map_->version());
  EXPECT_DOUBLE_EQ(tree->getResolution(), 0.2);
  // The same occupancy as the server's tree, voxel by voxel where it is known.
  map_->Read([&](const FusedMapView& v) {
    std::size_t compared = 0;
    for (auto it = v.tree.begin_leafs(), end = v.tree.end_leafs(); it != end; ++it) {
      const octomap::OcTreeNode* n = tree->search(it.getKey(), it.getDepth());
      ASSERT_NE(n, nullptr);
      ASSERT_EQ(tree->isNodeOccupied(n), v.tree.isNodeOccupied(*it));
      ++compared;
    }
    EXPECT_EQ(compared, full->leaf_nodes);
  });

  const Eigen::AlignedBox3d box(Eigen::Vector3d(-6.0, 2.0, -0.5), Eigen::Vector3d(-3.0, 6.0, 2.0));
  auto cut = map_->ExtractBox(box);
  ASSERT_TRUE(cut.ok()) << cut.status();
  const double r = (*cut)->getResolution();
  std::size_t inside = 0;
  map_->Read([&](const FusedMapView& v) {
    // Every voxel of the cut has its centre in the box and the source's occupancy.
    for (auto it = (*cut)->begin_leafs(), end = (*cut)->end_leafs(); it != end; ++it) {
      const double half = 0.5 * it.getSize() - 0.5 * r;
      const Eigen::Vector3d c(it.getX(), it.getY(), it.getZ());
      ASSERT_TRUE(box.contains(c - Eigen::Vector3d::Constant(half)) &&
                  box.contains(c + Eigen::Vector3d::Constant(half)));
      const octomap::OcTreeNode* n = v.tree.search(it.getKey());
      ASSERT_NE(n, nullptr);
      EXPECT_EQ(v.tree.isNodeOccupied(n), (*cut)->isNodeOccupied(*it));
    }
    // Every known voxel of the source with its centre in the box is in the cut.
    for (double x = -5.9; x < -3.0; x += r) {
      for (double y = 2.1; y < 6.0; y += r) {
        for (double z = -0.3; z < 2.0; z += r) {
          const octomap::OcTreeNode* n = v.tree.search(x, y, z);
          if (n == nullptr) continue;
          const octomap::OcTreeNode* m = (*cut)->search(x, y, z);
          ASSERT_NE(m, nullptr) << x << " " << y << " " << z;
          EXPECT_EQ(v.tree.isNodeOccupied(n), (*cut)->isNodeOccupied(m));
          ++inside;
        }
      }
    }
  });
  EXPECT_GT(inside, 1000u);
  EXPECT_EQ((*cut)->search(-6.5, 4.0, 0.0), nullptr);  // outside the box
  auto bt = map_->SerializeBt(box);
  ASSERT_TRUE(bt.ok());
  auto back = ReadBt(bt->bytes);
  ASSERT_NE(back, nullptr);
  EXPECT_EQ(back->getNumLeafNodes(), (*cut)->getNumLeafNodes());
  EXPECT_EQ(bt->leaf_nodes, (*cut)->getNumLeafNodes());
  EXPECT_LT(bt->bytes.size(), full->bytes.size());
  // A box with nothing in it, and bad boxes.
  auto empty = map_->SerializeBt(
      Eigen::AlignedBox3d(Eigen::Vector3d(100, 100, 100), Eigen::Vector3d(101, 101, 101)));
  ASSERT_TRUE(empty.ok());
  EXPECT_EQ(empty->leaf_nodes, 0u);
  ASSERT_NE(ReadBt(empty->bytes), nullptr);
  EXPECT_EQ(
      map_->ExtractBox(Eigen::AlignedBox3d(Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 1, 1)))
          .status()
          .code(),
      absl::StatusCode::kInvalidArgument);
  Eigen::AlignedBox3d nan_box(Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1, 1, 1));
  nan_box.max().x() = std::nan("");
  EXPECT_EQ(map_->SerializeBt(nan_box).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(CarvingTest, ConcurrentReadersWhileOneWriterInserts) {
  std::atomic<bool> stop{false};
  std::atomic<int> reads{0};
  std::atomic<bool> monotonic{true};
  std::vector<std::thread> readers;
  for (int t = 0; t < 2; ++t) {
    readers.emplace_back([&] {
      std::uint64_t last = 0;
      while (!stop) {
        auto bt = map_->SerializeBt(
            Eigen::AlignedBox3d(Eigen::Vector3d(-8, -4, -1), Eigen::Vector3d(8, 8, 3)));
        if (!bt.ok() || bt->version < last || ReadBt(bt->bytes) == nullptr) monotonic = false;
        if (bt.ok()) last = bt->version;
        ++reads;
      }
    });
  }
  DriveAround();
  stop = true;
  for (auto& t : readers) t.join();
  EXPECT_TRUE(monotonic);
  EXPECT_GT(reads.load(), 0);
  EXPECT_EQ(map_->version(), 1 + origins_.size());
}

TEST(FusedMapTest, RejectsBadInput) {
  Cloud empty;
  EXPECT_EQ(FusedMap::Create(empty).status().code(), absl::StatusCode::kInvalidArgument);
  Cloud far;
  far.push_back(PointT(0, 0, 0));
  far.push_back(PointT(1e5f, 0, 0));
  EXPECT_EQ(FusedMap::Create(far).status().code(), absl::StatusCode::kInvalidArgument);
  Cloud one;
  one.push_back(PointT(0, 0, 0));
  FusedMapParams p;
  p.resolution = -1;
  EXPECT_EQ(FusedMap::Create(one, p).status().code(), absl::StatusCode::kInvalidArgument);
  p = {};
  p.uav_prior = 0.3;
  EXPECT_EQ(FusedMap::Create(one, p).status().code(), absl::StatusCode::kInvalidArgument);
  auto m = FusedMap::Create(one);
  ASSERT_TRUE(m.ok());
  Cloud nan;
  nan.push_back(PointT(std::nanf(""), 0, 0));
  EXPECT_EQ((*m)->InsertScan(nan, Eigen::Isometry3d::Identity()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(
      (*m)->InsertScan(one, Eigen::Isometry3d(Eigen::Translation3d(1e6, 0, 0))).status().code(),
      absl::StatusCode::kInvalidArgument);
  EXPECT_EQ((*m)->version(), 1u);  // refused scans change nothing
}

// A flat 20 x 20 m square at z = 1 and a 2 m box on it: every occupied column comes back once per
// finest cell at its top (pruned leaves filled), at the voxel centre; bad files are refused.
TEST(OccupiedVoxelCentresTest, TopOfEveryOccupiedColumnAtTheVoxelCentres) {
  auto ground = SampleSurface([](double, double) { return 1.0; }, 0, 19.9, 0, 19.9, 0.1);
  Append(ground.get(), *BoxSurface(Eigen::Vector3d(5, 5, 1), Eigen::Vector3d(7, 7, 3), 0.1));
  FusedMapParams p;
  p.resolution = 0.5;
  auto m = FusedMap::Create(*ground, p);
  ASSERT_TRUE(m.ok()) << m.status();
  auto bt = (*m)->SerializeBt();
  ASSERT_TRUE(bt.ok()) << bt.status();
  auto centres = OccupiedVoxelCentres(bt->bytes);
  ASSERT_TRUE(centres.ok()) << centres.status();
  std::set<std::pair<int, int>> columns;
  double top_in_box = -1e9;
  for (const PointT& q : *centres) {
    // Centres of 0.5 m voxels: at odd multiples of 0.25 m.
    for (const double c : {double(q.x), double(q.y), double(q.z)}) {
      const double r = std::fmod(c - 0.25 + 100.0, 0.5);
      EXPECT_LT(std::min(r, 0.5 - r), 1e-4) << c;
    }
    columns.insert({int(std::floor(q.x / 0.5)), int(std::floor(q.y / 0.5))});
    if (q.x > 5.5 && q.x < 6.5 && q.y > 5.5 && q.y < 6.5)
      top_in_box = std::max(top_in_box, double(q.z));
  }
  EXPECT_EQ(columns.size(), 40u * 40u);  // every column of the square
  EXPECT_NEAR(top_in_box, 3.25, 1e-4);   // the box's roof voxel, not the ground under it

  EXPECT_EQ(OccupiedVoxelCentres("").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(OccupiedVoxelCentres("not an octree").status().code(), absl::StatusCode::kDataLoss);
  OccupiedColumnsParams few;
  few.max_points = 100;
  EXPECT_EQ(OccupiedVoxelCentres(bt->bytes, few).status().code(),
            absl::StatusCode::kResourceExhausted);
}

// --- Traversability on analytic terrain ------------------------------------------------------

struct Terrain {
  std::unique_ptr<FusedMap> map;
  absl::StatusOr<TraversabilityGrid> grid = absl::UnknownError("unset");
};

Terrain Analyse(const Cloud& surface, const TraversabilityParams& p = {},
                const std::optional<Eigen::AlignedBox3d>& box = {}) {
  Terrain t;
  auto m = FusedMap::Create(surface);
  if (!m.ok()) {
    t.grid = m.status();
    return t;
  }
  t.map = std::move(*m);
  t.map->Read([&](const FusedMapView& v) { t.grid = ComputeTraversability(v.tree, p, box); });
  return t;
}

// Cells whose centre is at least `margin` inside [x0, x1] x [y0, y1].
template <typename F>
void ForInterior(const TraversabilityGrid& g, double x0, double x1, double y0, double y1,
                 double margin, F f) {
  for (int iy = 0; iy < g.height; ++iy) {
    for (int ix = 0; ix < g.width; ++ix) {
      const Eigen::Vector2d c = g.Centre(ix, iy);
      if (c.x() < x0 + margin || c.x() > x1 - margin || c.y() < y0 + margin ||
          c.y() > y1 - margin) {
        continue;
      }
      f(c, g.at(ix, iy));
    }
  }
}

TEST(TraversabilityTest, SlopesBelowAndAboveTheLimit) {
  for (double deg : {0.0, 8.0, 15.0, 35.0, 45.0}) {
    const double k = std::tan(deg * kDeg);
    auto plane = SampleSurface([k](double x, double) { return k * x; }, -6, 6, -4, 4, 0.05);
    Terrain t = Analyse(*plane);
    ASSERT_TRUE(t.grid.ok()) << t.grid.status();
    const TraversabilityGrid& g = *t.grid;
    int cells = 0, right = 0;
    double slope_sum = 0.0;
    ForInterior(
        g, -6, 6, -4, 4, 1.0, [&](const Eigen::Vector2d& c, const TraversabilityCell& cell) {
          ++cells;
          ASSERT_FALSE(std::isnan(cell.slope_deg)) << "at " << c.transpose();
          slope_sum += cell.slope_deg;
          // Heights are quantised to 0.2 m voxels: a few degrees per cell.
          EXPECT_NEAR(cell.slope_deg, deg, 5.0) << "at " << c.transpose();
          // The highest column's top face: at or above the surface at the centre, by at most half a
          // cell of rise and one voxel.
          EXPECT_GE(cell.ground_height - k * c.x(), -1e-3) << "at " << c.transpose();
          EXPECT_LE(cell.ground_height - k * c.x(), 0.2 * k + 0.2 + 1e-3) << "at " << c.transpose();
          EXPECT_LT(cell.roughness, 0.1);
          const CellClass want = deg <= 25.0 ? CellClass::kTraversable : CellClass::kNotTraversable;
          if (cell.cls == want) ++right;
        });
    ASSERT_GT(cells, 100);
    EXPECT_NEAR(slope_sum / cells, deg, 1.5) << "mean slope at " << deg << " deg";
    EXPECT_GE(right, cells * 95 / 100) << deg << " deg: " << right << " of " << cells;
  }
}

TEST(TraversabilityTest, StepsAboveTheLimitBlockAndKerbsDoNot) {
  for (double h : {0.6, 0.2}) {
    // Ground at z = 0.05 for x < 0 and z = 0.05 + h for x >= 0, with the step's face.
    auto terrain = SampleSurface([h](double x, double) { return x < 0 ? 0.05 : 0.05 + h; }, -5, 5,
                                 -4, 4, 0.05);
    for (double z = 0.05; z < 0.05 + h; z += 0.05) {
      for (double y = -4; y <= 4; y += 0.05) terrain->push_back(PointT(0.0f, float(y), float(z)));
    }
    TraversabilityParams p;
    Terrain t = Analyse(*terrain, p);
    ASSERT_TRUE(t.grid.ok()) << t.grid.status();
    int edge = 0, edge_blocked = 0, away = 0, away_ok = 0;
    ForInterior(*t.grid, -5, 5, -4, 4, 0.5,
                [&](const Eigen::Vector2d& c, const TraversabilityCell& cell) {
                  if (std::abs(c.x()) < 0.4) {
                    ++edge;
                    if (cell.cls == CellClass::kNotTraversable) ++edge_blocked;
                    EXPECT_NEAR(cell.step, h, 0.21) << "at " << c.transpose();
                  } else if (std::abs(c.x()) > 1.0) {
                    ++away;
                    if (cell.cls == CellClass::kTraversable) ++away_ok;
                    EXPECT_LT(cell.step, 0.05);
                  }
                });
    ASSERT_GT(edge, 20);
    ASSERT_GT(away, 100);
    EXPECT_EQ(away_ok, away) << "step " << h;
    if (h > p.max_step) {
      EXPECT_EQ(edge_blocked, edge) << "a " << h << " m step must block";
    } else {
      EXPECT_EQ(edge_blocked, 0) << "a " << h << " m kerb must not block";
    }
  }
}

TEST(TraversabilityTest, OverhangsAboveTheRobotAndHolesAreHandled) {
  // Flat ground with a roof 3 m above part of it, and a 2 x 2 m hole with no data.
  auto ground = SampleSurface([](double, double) { return 0.05; }, -5, 5, -5, 5, 0.05);
  auto scene = std::make_shared<Cloud>();
  for (const PointT& p : *ground) {
    if (std::abs(p.x - 3.0f) < 1.0f && std::abs(p.y - 3.0f) < 1.0f) continue;  // the hole
    scene->push_back(p);
  }
  Append(scene.get(), *SampleSurface([](double, double) { return 3.0; }, -4, 0, -4, 0, 0.05));
  Terrain t = Analyse(*scene);
  ASSERT_TRUE(t.grid.ok()) << t.grid.status();
  const TraversabilityCell* under = t.grid->Find(-2.0, -2.0);
  ASSERT_NE(under, nullptr);
  EXPECT_NEAR(under->ground_height, 0.2, 0.11);  // the ground, not the roof
  EXPECT_EQ(under->cls, CellClass::kTraversable);
  const TraversabilityCell* hole = t.grid->Find(3.0, 3.0);
  ASSERT_NE(hole, nullptr);
  EXPECT_TRUE(std::isnan(hole->ground_height));
  EXPECT_EQ(hole->cls, CellClass::kUnknown);
  // A robot taller than the clearance sees the roof as its ground: not flat there.
  TraversabilityParams tall;
  tall.robot_height = 3.5;
  Terrain t2 = Analyse(*scene, tall);
  ASSERT_TRUE(t2.grid.ok());
  EXPECT_NEAR(t2.grid->Find(-2.0, -2.0)->ground_height, 3.1, 0.11);
  EXPECT_EQ(t2.grid->Find(0.0, -2.0)->cls, CellClass::kNotTraversable);  // the roof's edge
  EXPECT_EQ(t.grid->Count(CellClass::kTraversable) + t.grid->Count(CellClass::kNotTraversable) +
                t.grid->Count(CellClass::kUnknown),
            t.grid->cells.size());
}

TEST(TraversabilityTest, RejectsBadParameters) {
  auto plane = SampleSurface([](double, double) { return 0.0; }, -2, 2, -2, 2, 0.1);
  TraversabilityParams p;
  p.cell_size = 0.1;  // below the 0.2 m voxels
  EXPECT_EQ(Analyse(*plane, p).grid.status().code(), absl::StatusCode::kInvalidArgument);
  p = {};
  p.max_slope_deg = -1;
  EXPECT_EQ(Analyse(*plane, p).grid.status().code(), absl::StatusCode::kInvalidArgument);
  p = {};
  p.max_cells = 10;
  EXPECT_EQ(Analyse(*plane, p).grid.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(
      Analyse(*plane, {}, Eigen::AlignedBox3d(Eigen::Vector3d(1, 1, 1), Eigen::Vector3d(0, 0, 0)))
          .grid.status()
          .code(),
      absl::StatusCode::kInvalidArgument);
  // A box: the grid covers it exactly.
  Terrain t = Analyse(*plane, {},
                      Eigen::AlignedBox3d(Eigen::Vector3d(-1, -1, -1), Eigen::Vector3d(1, 0.6, 1)));
  ASSERT_TRUE(t.grid.ok());
  EXPECT_EQ(t.grid->width, 5);
  EXPECT_EQ(t.grid->height, 4);
}

// --- Renders -----------------------------------------------------------------------------------

std::uint32_t BigEndian(const std::string& s, std::size_t at) {
  return (std::uint32_t(std::uint8_t(s[at])) << 24) |
         (std::uint32_t(std::uint8_t(s[at + 1])) << 16) |
         (std::uint32_t(std::uint8_t(s[at + 2])) << 8) | std::uint32_t(std::uint8_t(s[at + 3]));
}

TEST_F(CarvingTest, RendersShowSourcesAndClasses) {
  DriveAround();
  const Eigen::AlignedBox3d box(Eigen::Vector3d(-14, -14, -1), Eigen::Vector3d(14, 14, 3));
  auto img = RenderSources(*map_, box);
  ASSERT_TRUE(img.ok()) << img.status();
  EXPECT_EQ(img->width, 140);
  EXPECT_EQ(img->height, 140);
  auto pixel = [&](double x, double y) {
    const int col = static_cast<int>(std::floor((x + 14.0) / 0.2));
    const int row = img->height - 1 - static_cast<int>(std::floor((y + 14.0) / 0.2));
    const std::uint8_t* p = &img->rgb[3 * (static_cast<std::size_t>(col) + img->width * row)];
    return Eigen::Vector3i(p[0], p[1], p[2]);
  };
  // B's face column is the robot's; B's middle column holds only the ground the UAV saw under it.
  const Eigen::Vector3i on_b = pixel(-4.5, 4.0), far = pixel(12.0, -12.0);
  EXPECT_GT(on_b[0], on_b[2]) << "B is the robot's: orange";
  EXPECT_GT(far[2], far[0]) << "far ground is the UAV's only: blue";
  auto png = EncodePng(*img);
  ASSERT_TRUE(png.ok()) << png.status();
  ASSERT_GT(png->size(), 33u);
  EXPECT_EQ(png->substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  EXPECT_EQ(BigEndian(*png, 16), 140u);
  EXPECT_EQ(BigEndian(*png, 20), 140u);

  absl::StatusOr<TraversabilityGrid> grid = absl::UnknownError("");
  map_->Read([&](const FusedMapView& v) { grid = ComputeTraversability(v.tree, {}, box); });
  ASSERT_TRUE(grid.ok()) << grid.status();
  // B stands in the robot's map: not traversable; the open ground by it is.
  EXPECT_EQ(grid->Find(-5.0, 4.0)->cls, CellClass::kNotTraversable);
  EXPECT_EQ(grid->Find(0.0, 0.0)->cls, CellClass::kTraversable);
  EXPECT_EQ(grid->Find(5.0, 0.0)->cls, CellClass::kTraversable) << "A is gone";
  auto timg = RenderTraversability(*grid, 2);
  ASSERT_TRUE(timg.ok());
  EXPECT_EQ(timg->width, 2 * grid->width);
  const int ix = static_cast<int>((0.0 + 14.0) / grid->cell_size);
  const int iy = static_cast<int>((0.0 + 14.0) / grid->cell_size);
  const std::uint8_t* px = &timg->rgb[3 * (static_cast<std::size_t>(2 * ix) +
                                           timg->width * (timg->height - 1 - 2 * iy))];
  EXPECT_GT(px[1], px[0]);  // green
  EXPECT_EQ(RenderTraversability(*grid, 0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EncodePng(RgbImage{}).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapalign
