// FusionService of an in-process mapalign server (GetOctoMap, WatchOctoMap, GetTraversability)
// with good and bad input, the fused map grown by a Localize session (end to end), snapshots
// across a restart, and the mapalign-client commands.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <octomap/OcTree.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "client/robot_client.h"
#include "core/fusion/fused_map.h"
#include "core/fusion/traversability.h"
#include "core/sim/scene.h"
#include "proto/fusion_convert.h"
#include "server/server.h"
#include "tests/test_paths.h"

namespace mapalign {
namespace {

using std::chrono::milliseconds;

class Gate {
 public:
  void Pass() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return open_; });
  }
  void Close() {
    std::lock_guard<std::mutex> lock(mu_);
    open_ = false;
  }
  void Open() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      open_ = true;
    }
    cv_.notify_all();
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool open_ = true;
};

SceneParams Site(double extent = 30.0) {
  SceneParams p;
  p.extent = extent;
  p.objects = 40;
  p.spacing = 0.12;
  p.layout_seed = 21;
  p.noise_seed = 3;
  return p;
}

std::unique_ptr<octomap::OcTree> ReadBt(const std::string& bytes) {
  std::istringstream in(bytes);
  auto t = std::make_unique<octomap::OcTree>(0.1);
  if (!t->readBinary(in)) return nullptr;
  return t;
}

double OccupiedShare(const octomap::OcTree& t, const std::vector<Eigen::Vector3d>& points) {
  octomap::KeySet keys;
  for (const auto& p : points) keys.insert(t.coordToKey(p.x(), p.y(), p.z()));
  std::size_t occ = 0;
  for (const auto& k : keys) {
    const octomap::OcTreeNode* n = t.search(k);
    if (n != nullptr && t.isNodeOccupied(n)) ++occ;
  }
  return keys.empty() ? 0.0 : double(occ) / double(keys.size());
}

struct CommandRun {
  int code = -1;
  std::string out;
};

CommandRun RunClient(const std::string& args) {
  CommandRun r;
  FILE* p = popen((std::string(MAPALIGN_CLIENT_PATH) + " " + args + " 2>/dev/null").c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  std::size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) r.out.append(buf, n);
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string ReadFile(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

class FusionServiceTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    spdlog::set_level(spdlog::level::warn);
    dir_ = new std::string(::testing::TempDir() + "/mapalign_fusion_svc_" +
                           std::to_string(::getpid()));
    std::filesystem::create_directories(*dir_);
    auto map = MakeStructuredScene(Site());
    ASSERT_TRUE(map.ok());
    map_ = new CloudPtr(*map);
    server::ServerOptions o;
    o.listen = "127.0.0.1:0";
    o.workers = 1;
    o.max_queue = 2;
    o.cache_dir = *dir_ + "/cache";
    server::ServerHooks hooks;
    hooks.before_build = [](const std::string& id) {
      if (id == "held") held_gate_.Pass();
    };
    auto s = server::Server::Start(o, hooks);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = s->release();
    target_ = new std::string("127.0.0.1:" + std::to_string(server_->port()));
    client_ = client::RobotClient::Connect(*target_).release();
    ASSERT_TRUE(client_->UploadMap("site", **map_).ok());
    auto settled = server_->maps().WaitSettled("site");
    ASSERT_TRUE(settled.ok());
    ASSERT_EQ(settled->state, server::MapState::kReady) << settled->error;
    ASSERT_NE(settled->fused, nullptr) << settled->fusion_error;
  }
  static void TearDownTestSuite() {
    held_gate_.Open();
    delete client_;
    delete server_;
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete map_;
    delete target_;
  }

  static std::shared_ptr<FusedMap> Fused(const std::string& id = "site") {
    auto m = server_->maps().Get(id);
    return m.ok() ? m->fused : nullptr;
  }

  // A scan of the site seen from `o` (sensor frame = map axes): the map's points within 6 m.
  static CloudPtr NearbyPoints(const Eigen::Vector3d& o) {
    auto c = std::make_shared<Cloud>();
    for (const PointT& p : **map_) {
      const Eigen::Vector3d q = p.getVector3fMap().cast<double>() - o;
      if (q.head<2>().norm() < 6.0) c->push_back(PointT(float(q.x()), float(q.y()), float(q.z())));
    }
    return c;
  }

  static std::string* dir_;
  static CloudPtr* map_;
  static server::Server* server_;
  static std::string* target_;
  static client::RobotClient* client_;
  static Gate held_gate_;
};
std::string* FusionServiceTest::dir_ = nullptr;
CloudPtr* FusionServiceTest::map_ = nullptr;
server::Server* FusionServiceTest::server_ = nullptr;
std::string* FusionServiceTest::target_ = nullptr;
client::RobotClient* FusionServiceTest::client_ = nullptr;
Gate FusionServiceTest::held_gate_;

TEST_F(FusionServiceTest, GetOctoMapLoadsWithOctoMapsReaderWithTheServersLeafCount) {
  const auto t0 = std::chrono::steady_clock::now();
  auto reply = client_->GetOctoMap("site");
  const double ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(reply.ok()) << reply.status();
  const v1::OctoMapHeader& h = reply->header;
  const FusedMapStats st = Fused()->Stats();
  std::printf("[fusion] GetOctoMap: %zu bytes, %zu chunks, %llu leaves, %.1f ms\n",
              reply->bt.size(), reply->chunks, static_cast<unsigned long long>(h.leaf_nodes()), ms);
  EXPECT_FALSE(h.up_to_date());
  EXPECT_EQ(h.map_id(), "site");
  EXPECT_EQ(h.version(), st.version);
  EXPECT_EQ(h.uid(), st.uid);
  EXPECT_DOUBLE_EQ(h.resolution(), 0.2);
  EXPECT_EQ(h.total_bytes(), reply->bt.size());
  auto tree = ReadBt(reply->bt);
  ASSERT_NE(tree, nullptr);
  EXPECT_EQ(tree->getNumLeafNodes(), st.leaf_nodes);
  EXPECT_EQ(h.leaf_nodes(), st.leaf_nodes);
  // The map's points are occupied in what the client got.
  std::vector<Eigen::Vector3d> pts;
  for (std::size_t i = 0; i < (*map_)->size(); i += 97) {
    pts.push_back((**map_)[i].getVector3fMap().cast<double>());
  }
  EXPECT_EQ(OccupiedShare(*tree, pts), 1.0);
  // Small chunks carry the same bytes.
  client::OctoMapCall small;
  small.chunk_bytes = 1024;
  auto again = client_->GetOctoMap("site", small);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->bt, reply->bt);
  EXPECT_EQ(again->chunks, (reply->bt.size() + 1023) / 1024);
}

TEST_F(FusionServiceTest, AClientWithTheCurrentVersionGetsAShortAnswer) {
  const std::uint64_t v = Fused()->version();
  client::OctoMapCall call;
  call.known_version = v;
  auto reply = client_->GetOctoMap("site", call);
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_TRUE(reply->header.up_to_date());
  EXPECT_EQ(reply->header.version(), v);
  EXPECT_TRUE(reply->bt.empty());
  EXPECT_EQ(reply->chunks, 0u);
  call.known_uid = Fused()->uid();
  EXPECT_TRUE(client_->GetOctoMap("site", call)->header.up_to_date());
  // Another version, or the same number of another map history: the whole map.
  call.known_uid = Fused()->uid() ^ 1;
  auto other = client_->GetOctoMap("site", call);
  ASSERT_TRUE(other.ok());
  EXPECT_FALSE(other->header.up_to_date());
  EXPECT_FALSE(other->bt.empty());
  call.known_uid = 0;
  call.known_version = v + 7;
  EXPECT_FALSE(client_->GetOctoMap("site", call)->header.up_to_date());
  // To a file: nothing is written for a current version.
  const std::string path = *dir_ + "/current.bt";
  call.known_version = v;
  ASSERT_TRUE(client_->GetOctoMapToFile("site", path, call).ok());
  EXPECT_FALSE(std::filesystem::exists(path));
}

TEST_F(FusionServiceTest, GetOctoMapOfABoxAndBadRequests) {
  const Eigen::AlignedBox3d box(Eigen::Vector3d(-4, -3, -1), Eigen::Vector3d(5, 2, 3));
  client::OctoMapCall call;
  call.bbox = box;
  auto reply = client_->GetOctoMap("site", call);
  ASSERT_TRUE(reply.ok()) << reply.status();
  auto cut = Fused()->ExtractBox(box);
  ASSERT_TRUE(cut.ok());
  auto tree = ReadBt(reply->bt);
  ASSERT_NE(tree, nullptr);
  EXPECT_EQ(tree->getNumLeafNodes(), (*cut)->getNumLeafNodes());
  EXPECT_EQ(reply->header.leaf_nodes(), (*cut)->getNumLeafNodes());
  EXPECT_GT(tree->getNumLeafNodes(), 100u);
  auto b = wire::BoxFromProto(reply->header.bbox());
  ASSERT_TRUE(b.ok());
  EXPECT_TRUE(b->isApprox(box));
  for (auto it = tree->begin_leafs(), end = tree->end_leafs(); it != end; ++it) {
    ASSERT_TRUE(box.contains(Eigen::Vector3d(it.getX(), it.getY(), it.getZ())));
  }

  auto code = [&](const v1::GetOctoMapRequest& req) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    auto r = client_->fusion_stub().GetOctoMap(&ctx, req);
    v1::GetOctoMapResponse m;
    int n = 0;
    while (r->Read(&m)) ++n;
    const grpc::Status s = r->Finish();
    if (!s.ok()) {
      EXPECT_EQ(n, 0) << "an error after data";
    }
    return s.error_code();
  };
  v1::GetOctoMapRequest req;
  req.set_map_id("site");
  wire::BoxToProto(Eigen::AlignedBox3d(Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1, 1, 1)),
                   req.mutable_bbox());
  req.mutable_bbox()->set_min_x(2.0);  // min > max
  EXPECT_EQ(code(req), grpc::StatusCode::INVALID_ARGUMENT);
  req.mutable_bbox()->set_min_x(std::nan(""));
  EXPECT_EQ(code(req), grpc::StatusCode::INVALID_ARGUMENT);
  req.clear_bbox();
  req.set_chunk_bytes(10);
  EXPECT_EQ(code(req), grpc::StatusCode::INVALID_ARGUMENT);
  req.set_chunk_bytes(0);
  req.set_map_id("nope");
  EXPECT_EQ(code(req), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(client_->GetOctoMap("nope").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(FusionServiceTest, EveryRpcSaysFailedPreconditionWhileTheMapLoads) {
  held_gate_.Close();
  SceneParams sp = Site(12.0);
  auto small = MakeStructuredScene(sp);
  ASSERT_TRUE(small.ok());
  ASSERT_TRUE(client_->UploadMap("held", **small).ok());
  EXPECT_EQ(client_->GetOctoMap("held").status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(client_->GetTraversability("held").status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(client_->WatchOctoMap("held", [](const v1::OctoMapUpdate&) { return true; }).code(),
            absl::StatusCode::kFailedPrecondition);
  // The command line says 3 (a server condition, not bad input).
  EXPECT_EQ(
      RunClient("--server " + *target_ + " octomap --map-id held --out " + *dir_ + "/h.bt").code,
      3);
  held_gate_.Open();
  auto settled = server_->maps().WaitSettled("held");
  ASSERT_TRUE(settled.ok());
  EXPECT_TRUE(client_->GetOctoMap("held").ok());
}

TEST_F(FusionServiceTest, WatchOctoMapStreamsVersionsAndChangedBoxes) {
  auto fused = Fused();
  std::mutex mu;
  std::condition_variable cv;
  std::vector<v1::OctoMapUpdate> got;
  absl::Status watch_status;
  std::thread watcher([&] {
    watch_status = client_->WatchOctoMap(
        "site",
        [&](const v1::OctoMapUpdate& u) {
          std::lock_guard<std::mutex> lock(mu);
          got.push_back(u);
          cv.notify_all();
          return true;
        },
        /*max_updates=*/2, milliseconds(30000));
  });
  auto wait_for = [&](std::size_t n) {
    std::unique_lock<std::mutex> lock(mu);
    return cv.wait_for(lock, std::chrono::seconds(20), [&] { return got.size() >= n; });
  };
  ASSERT_TRUE(wait_for(1));
  const std::uint64_t v0 = got[0].version();
  EXPECT_TRUE(got[0].initial());
  EXPECT_EQ(got[0].uid(), fused->uid());
  std::vector<Eigen::Vector3d> origins = {{1.0, 1.0, 1.0}, {-3.0, 2.0, 1.0}};
  std::vector<FusionUpdate> updates;
  for (std::size_t i = 0; i < origins.size(); ++i) {
    auto scan = NearbyPoints(origins[i]);
    auto u = fused->InsertScan(*scan, Eigen::Isometry3d(Eigen::Translation3d(origins[i])));
    ASSERT_TRUE(u.ok()) << u.status();
    updates.push_back(*u);
    ASSERT_TRUE(wait_for(2 + i));
  }
  watcher.join();
  ASSERT_TRUE(watch_status.ok()) << watch_status;
  ASSERT_EQ(got.size(), 3u);
  for (std::size_t i = 0; i < updates.size(); ++i) {
    const v1::OctoMapUpdate& m = got[1 + i];
    EXPECT_FALSE(m.initial());
    EXPECT_EQ(m.version(), v0 + 1 + i);
    EXPECT_EQ(m.version(), updates[i].version);
    EXPECT_EQ(m.points(), updates[i].points);
    auto box = wire::BoxFromProto(m.changed());
    ASSERT_TRUE(box.ok());
    EXPECT_TRUE(box->isApprox(updates[i].changed));
    EXPECT_TRUE(box->contains(origins[i]));
  }
  // The client may stop at any time: OK.
  int seen = 0;
  EXPECT_TRUE(
      client_->WatchOctoMap("site", [&](const v1::OctoMapUpdate&) { return ++seen < 1; }).ok());
  EXPECT_EQ(seen, 1);
  EXPECT_EQ(client_->WatchOctoMap("nope", [](const v1::OctoMapUpdate&) { return true; }).code(),
            absl::StatusCode::kNotFound);
}

TEST_F(FusionServiceTest, GetTraversabilityWithGoodAndBadInput) {
  client::TraversabilityCall call;
  call.want_png = true;
  call.want_source_png = true;
  auto reply = client_->GetTraversability("site", call);
  ASSERT_TRUE(reply.ok()) << reply.status();
  const TraversabilityGrid& g = reply->grid;
  EXPECT_EQ(g.cells.size(), static_cast<std::size_t>(g.width) * g.height);
  EXPECT_NEAR(g.width * g.cell_size, 30.0, 1.0);
  EXPECT_DOUBLE_EQ(g.cell_size, 0.4);
  EXPECT_EQ(g.version, Fused()->version());
  EXPECT_EQ(reply->uid, Fused()->uid());
  const std::size_t t = g.Count(CellClass::kTraversable), n = g.Count(CellClass::kNotTraversable);
  EXPECT_GT(t, g.cells.size() / 3) << "the site is mostly open ground";
  EXPECT_GT(n, 50u) << "the site has 40 objects";
  const std::string sig("\x89PNG\r\n\x1a\n", 8);
  EXPECT_EQ(reply->png.substr(0, 8), sig);
  EXPECT_EQ(reply->source_png.substr(0, 8), sig);
  // The same grid as the library computes on the server's map.
  absl::StatusOr<TraversabilityGrid> direct = absl::UnknownError("");
  Fused()->Read([&](const FusedMapView& v) { direct = ComputeTraversability(v.tree); });
  ASSERT_TRUE(direct.ok());
  ASSERT_EQ(direct->cells.size(), g.cells.size());
  for (std::size_t i = 0; i < g.cells.size(); ++i) ASSERT_EQ(direct->cells[i].cls, g.cells[i].cls);
  // A box and other limits.
  call = {};
  call.bbox = Eigen::AlignedBox3d(Eigen::Vector3d(-5, -5, -2), Eigen::Vector3d(5, 5, 5));
  call.params.cell_size = 0.5;
  call.params.max_slope_deg = 10;
  auto boxed = client_->GetTraversability("site", call);
  ASSERT_TRUE(boxed.ok()) << boxed.status();
  EXPECT_EQ(boxed->grid.width, 20);
  EXPECT_EQ(boxed->grid.height, 20);
  EXPECT_DOUBLE_EQ(boxed->grid.params.max_slope_deg, 10.0);
  EXPECT_TRUE(boxed->png.empty());

  auto code = [&](const client::TraversabilityCall& c, const std::string& id = "site") {
    return client_->GetTraversability(id, c).status().code();
  };
  client::TraversabilityCall bad;
  bad.params.cell_size = -1;
  EXPECT_EQ(code(bad), absl::StatusCode::kInvalidArgument);
  bad = {};
  bad.params.cell_size = 0.05;  // below the voxel size
  EXPECT_EQ(code(bad), absl::StatusCode::kInvalidArgument);
  bad = {};
  bad.bbox = Eigen::AlignedBox3d(Eigen::Vector3d(-500, -500, 0), Eigen::Vector3d(500, 500, 1));
  EXPECT_EQ(code(bad), absl::StatusCode::kInvalidArgument);  // 6 M cells
  bad = {};
  bad.params.max_slope_deg = 95;
  EXPECT_EQ(code(bad), absl::StatusCode::kInvalidArgument);
  bad = {};
  bad.want_png = true;
  bad.png_pixels_per_cell = 100;
  EXPECT_EQ(code(bad), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code({}, "nope"), absl::StatusCode::kNotFound);
  v1::GetTraversabilityRequest req;
  req.set_map_id("site");
  req.mutable_bbox()->set_min_z(1.0);  // min > max = 0
  grpc::ClientContext ctx;
  v1::GetTraversabilityResponse resp;
  EXPECT_EQ(client_->fusion_stub().GetTraversability(&ctx, req, &resp).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
}

// End to end: a robot localised through the server extends the fused map, and the map a client
// fetches holds the robot's points where the ground truth puts them.
TEST_F(FusionServiceTest, ALocalizeSessionExtendsTheFusedMapWhereTheTruthPutsIt) {
  // A new object (0.8 x 0.8 x 1.2 m) where the UAV map has nothing above the ground.
  Eigen::Vector2d spot;
  bool found = false;
  for (double x = -3.0; x <= 3.0 && !found; x += 0.5) {
    for (double y = -3.0; y <= 1.0 && !found; y += 0.5) {
      bool clear = true;
      for (const PointT& p : **map_) {
        if (std::hypot(p.x - x, p.y - y) < 1.5 && p.z > 0.25) {
          clear = false;
          break;
        }
      }
      if (clear) {
        spot = {x, y};
        found = true;
      }
    }
  }
  ASSERT_TRUE(found) << "no free spot near the run";
  // Map frame; its samples sit 5 cm off the 0.2 m voxel faces, so that float rounding along the
  // wire and the transforms cannot move a point into the neighbouring voxel.
  std::vector<Eigen::Vector3d> object;
  spot += Eigen::Vector2d(0.05, 0.05);
  for (double z = 0.45; z <= 1.2; z += 0.1) {
    for (double s = -0.4; s <= 0.4 + 1e-9; s += 0.1) {
      for (const Eigen::Vector2d& d : {Eigen::Vector2d(s, -0.4), Eigen::Vector2d(s, 0.4),
                                       Eigen::Vector2d(-0.4, s), Eigen::Vector2d(0.4, s)}) {
        object.push_back(Eigen::Vector3d(spot.x() + d.x(), spot.y() + d.y(), z));
      }
    }
  }
  auto before = client_->GetOctoMap("site");
  ASSERT_TRUE(before.ok());
  auto before_tree = ReadBt(before->bt);
  ASSERT_NE(before_tree, nullptr);
  EXPECT_LT(OccupiedShare(*before_tree, object), 0.05);

  const Eigen::Isometry3d T_map_odom = RandomTransform(23, 6.0);
  std::vector<client::LocalizeScan> scans;
  const double xs[] = {-6.0, -2.0, 2.0, 6.0};
  for (int i = 0; i < 4; ++i) {
    SceneParams sp = Site();
    sp.noise_seed = 100 + i;
    sp.spacing = 0.15;
    sp.crop_centre = Eigen::Vector2d(xs[i], -0.5 * i);
    sp.crop_radius = 9.0;
    auto crop = MakeStructuredScene(sp);
    ASSERT_TRUE(crop.ok());
    for (const Eigen::Vector3d& p : object) {
      if ((p.head<2>() - sp.crop_centre).norm() < sp.crop_radius) {
        (*crop)->push_back(PointT(float(p.x()), float(p.y()), float(p.z())));
      }
    }
    const Eigen::Isometry3d T_map_scan = Eigen::Translation3d(xs[i], -0.5 * i, 0.5) *
                                         Eigen::AngleAxisd(0.3 * i, Eigen::Vector3d::UnitZ());
    client::LocalizeScan scan;
    scan.seq = static_cast<std::uint64_t>(i);
    scan.stamp = i;
    scan.T_odom_scan = T_map_odom.inverse() * T_map_scan;
    scan.points = ToPoints(*TransformCloud(**crop, T_map_scan.inverse()));
    scans.push_back(scan);
  }
  std::size_t next = 0;
  std::vector<client::LocalizeUpdate> updates;
  const absl::Status s = client_->Localize(
      "site",
      [&]() -> std::optional<client::LocalizeScan> {
        if (next >= scans.size()) return std::nullopt;
        return scans[next++];
      },
      [&](const client::LocalizeUpdate& u) { updates.push_back(u); });
  ASSERT_TRUE(s.ok()) << s;
  ASSERT_FALSE(updates.empty());
  ASSERT_FALSE(updates.back().hypotheses.empty());
  const Eigen::Isometry3d est = updates.back().hypotheses[0].T_map_submap;
  const double e_t = (est.translation() - T_map_odom.translation()).norm();
  const double e_r = Eigen::AngleAxisd(est.rotation().transpose() * T_map_odom.rotation()).angle();
  std::printf("[fusion] localize: %zu updates, last confidence %.3f, e_t %.3f m, e_r %.2f deg\n",
              updates.size(), updates.back().hypotheses[0].confidence, e_t, e_r * 180.0 / M_PI);
  ASSERT_GE(updates.back().hypotheses[0].confidence, server::ServerOptions{}.fusion_min_confidence);

  client::OctoMapCall call;
  call.known_version = before->header.version();
  call.known_uid = before->header.uid();
  auto after = client_->GetOctoMap("site", call);
  ASSERT_TRUE(after.ok()) << after.status();
  ASSERT_FALSE(after->header.up_to_date()) << "the session changed nothing";
  // Every scan of the session was fused (once accepted, the buffered ones too).
  EXPECT_EQ(after->header.version(), before->header.version() + scans.size());
  EXPECT_GT(after->header.robot_voxels(), 1000u);
  auto tree = ReadBt(after->bt);
  ASSERT_NE(tree, nullptr);
  EXPECT_EQ(tree->getNumLeafNodes(), after->header.leaf_nodes());
  const double share = OccupiedShare(*tree, object);
  std::printf("[fusion] the new object's voxels occupied after the session: %.3f\n", share);
  EXPECT_GT(share, 0.9);
  // The robot's view of the old site agrees with the UAV's where the truth puts it.
  std::vector<Eigen::Vector3d> seen;
  for (const client::LocalizeScan& scan : scans) {
    const Eigen::Isometry3d T_map_scan = T_map_odom * scan.T_odom_scan;
    for (std::size_t i = 0; i < scan.points.size(); i += 50) {
      seen.push_back(T_map_scan * scan.points[i].cast<double>());
    }
  }
  EXPECT_GT(OccupiedShare(*tree, seen), 0.9);
}

TEST_F(FusionServiceTest, TheClientCommands) {
  const std::string srv = "--server " + *target_ + " ";
  const std::string bt = *dir_ + "/cli.bt";
  CommandRun r = RunClient(srv + "octomap --map-id site --out " + bt + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  auto tree = ReadBt(ReadFile(bt));
  ASSERT_NE(tree, nullptr);
  EXPECT_EQ(tree->getNumLeafNodes(), j["leaf_nodes"].get<std::size_t>());
  EXPECT_EQ(j["version"].get<std::uint64_t>(), Fused()->version());
  // The current version: nothing written.
  std::filesystem::remove(bt);
  r = RunClient(srv + "octomap --map-id site --out " + bt + " --known-version " +
                std::to_string(Fused()->version()));
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("is current"), std::string::npos) << r.out;
  EXPECT_FALSE(std::filesystem::exists(bt));
  r = RunClient(srv + "octomap --map-id site --out " + bt + " --bbox -2,-2,-1,2,2,3");
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(ReadBt(ReadFile(bt)), nullptr);
  // Bad input: 2.
  EXPECT_EQ(RunClient(srv + "octomap --map-id site --out " + bt + " --bbox 1,2,3").code, 2);
  EXPECT_EQ(RunClient(srv + "octomap --map-id site --out " + bt + " --bbox 3,0,0,1,1,1").code, 2);
  EXPECT_EQ(RunClient(srv + "octomap --map-id site").code, 2);
  EXPECT_EQ(RunClient(srv + "octomap --map-id nope --out " + bt).code, 2);
  EXPECT_EQ(RunClient(srv + "traversability --map-id site --cell-size -3").code, 2);
  // Traversability with pictures.
  const std::string png = *dir_ + "/t.png", src = *dir_ + "/s.png";
  r = RunClient(srv + "traversability --map-id site --png " + png + " --source-png " + src +
                " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  j = nlohmann::json::parse(r.out);
  const int w = j["width"], h = j["height"];
  ASSERT_EQ(j["rows"].size(), static_cast<std::size_t>(h));
  EXPECT_EQ(j["rows"][0].get<std::string>().size(), static_cast<std::size_t>(w));
  EXPECT_EQ(j["traversable"].get<std::size_t>() + j["not_traversable"].get<std::size_t>() +
                j["unknown"].get<std::size_t>(),
            static_cast<std::size_t>(w * h));
  EXPECT_EQ(ReadFile(png).substr(0, 4), "\x89PNG");
  EXPECT_EQ(ReadFile(src).substr(0, 4), "\x89PNG");
  // A picture that cannot be written is the user's path to fix: 2.
  EXPECT_EQ(RunClient(srv + "traversability --map-id site --png " + *dir_ + "/no/such/t.png").code,
            2);
  // An unreachable server: 3.
  EXPECT_EQ(RunClient("--server 127.0.0.1:1 traversability --map-id site").code, 3);
}

// Snapshots: a restarted server reloads the fused map (version, uid, tree) from its cache dir; a
// corrupt snapshot is replaced by a fresh build from the UAV map.
TEST(FusionRestartTest, TheFusedMapSurvivesARestart) {
  spdlog::set_level(spdlog::level::warn);
  const std::string dir =
      ::testing::TempDir() + "/mapalign_fusion_restart_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  auto map = MakeStructuredScene(Site(14.0));
  ASSERT_TRUE(map.ok());
  server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.cache_dir = dir + "/cache";
  o.fusion_snapshot_interval_s = 0;  // at shutdown only
  o.fusion_min_confidence = 2.0;     // never: a Localize session must not change the map
  auto start = [&]() -> std::pair<std::unique_ptr<server::Server>, server::MapSnapshot> {
    auto s = server::Server::Start(o);
    EXPECT_TRUE(s.ok()) << s.status();
    auto c = client::RobotClient::Connect("127.0.0.1:" + std::to_string((*s)->port()));
    EXPECT_TRUE(c->UploadMap("m", **map).ok());
    auto settled = (*s)->maps().WaitSettled("m");
    EXPECT_TRUE(settled.ok());
    return {std::move(*s), *settled};
  };
  std::uint64_t version = 0, uid = 0;
  std::string bytes;
  {
    auto [server, snap] = start();
    ASSERT_NE(snap.fused, nullptr);
    EXPECT_FALSE(snap.fused_from_snapshot);
    CloudPtr scan = TransformCloud(**map, Eigen::Isometry3d(Eigen::Translation3d(-1, -1, -1)));
    ASSERT_TRUE(
        snap.fused->InsertScan(*scan, Eigen::Isometry3d(Eigen::Translation3d(1, 1, 1))).ok());
    // A session below the fusion threshold leaves the map alone.
    auto c = client::RobotClient::Connect("127.0.0.1:" + std::to_string(server->port()));
    bool sent = false;
    const absl::Status ls = c->Localize(
        "m",
        [&]() -> std::optional<client::LocalizeScan> {
          if (sent) return std::nullopt;
          sent = true;
          client::LocalizeScan s;
          s.points = ToPoints(**map);
          return s;
        },
        [](const client::LocalizeUpdate&) {});
    EXPECT_TRUE(ls.ok()) << ls;
    version = snap.fused->version();
    EXPECT_EQ(version, 2u);
    uid = snap.fused->uid();
    bytes = snap.fused->SerializeBt()->bytes;
  }  // shutdown saves the snapshot
  {
    auto [server, snap] = start();
    ASSERT_NE(snap.fused, nullptr);
    EXPECT_TRUE(snap.fused_from_snapshot);
    EXPECT_EQ(snap.fused->version(), version);
    EXPECT_EQ(snap.fused->uid(), uid);
    auto c = client::RobotClient::Connect("127.0.0.1:" + std::to_string(server->port()));
    auto reply = c->GetOctoMap("m");
    ASSERT_TRUE(reply.ok());
    EXPECT_EQ(reply->bt, bytes);
  }
  // Corrupt every snapshot: the next start rebuilds from the UAV map.
  for (const auto& e : std::filesystem::directory_iterator(dir + "/cache")) {
    if (e.path().extension() != ".fmap") continue;
    std::fstream f(e.path(), std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(200);
    f.put('\x5a');
  }
  {
    auto [server, snap] = start();
    ASSERT_NE(snap.fused, nullptr);
    EXPECT_FALSE(snap.fused_from_snapshot);
    EXPECT_EQ(snap.fused->version(), 1u);
    EXPECT_NE(snap.fused->uid(), uid);
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mapalign
