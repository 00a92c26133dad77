// End to end: the real mapalign-server binary on a loopback port, driven by the real
// mapalign-client, compared with the offline `mapalign register` on the same files.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/sim/scene.h"
#include "tests/e2e_util.h"
#include "tests/metrics_scrape.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

Eigen::Isometry3d FromJson(const nlohmann::json& m) {
  Eigen::Isometry3d T;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) T.matrix()(r, c) = m.at(r * 4 + c).get<double>();
  }
  return T;
}

using e2e::CommandRun;
using e2e::RunCommand;
using e2e::ServerProcess;

class E2eTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = ::testing::TempDir() + "/mapalign_e2e_" + std::to_string(::getpid());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  // The tool test's site: a 40 m map and a sub-map of it under a random rigid motion; `offset`
  // moves the map file far from the origin (the reader recentres it).
  void WriteSite(const Eigen::Vector3d& offset = Eigen::Vector3d::Zero()) {
    // Under the sanitizers a 24 m site with 24 objects (tests/test_util.h, SmallInputs).
    const bool small = testing::SmallInputs();
    SceneParams p;
    p.extent = small ? 24.0 : 40.0;
    p.objects = small ? 24 : 60;
    p.layout_seed = 11;
    auto map = MakeStructuredScene(p);
    ASSERT_TRUE(map.ok());
    p.noise_seed = 9;
    p.spacing = 0.12;
    p.crop_centre = Eigen::Vector2d(3, -2);
    p.crop_radius = small ? 9.0 : 14.0;
    auto sub = MakeStructuredScene(p);
    ASSERT_TRUE(sub.ok());
    const Eigen::Isometry3d T_map_sub = RandomTransform(31, 10.0).inverse();
    truth_ = Eigen::Translation3d(offset) * T_map_sub;  // in the map file's frame
    ASSERT_TRUE(SavePcd(dir_ + "/map.pcd",
                        *TransformCloud(**map, Eigen::Isometry3d(Eigen::Translation3d(offset))))
                    .ok());
    ASSERT_TRUE(SavePcd(dir_ + "/sub.pcd", *TransformCloud(**sub, T_map_sub.inverse())).ok());
  }

  CommandRun Client(int port, const std::string& args) {
    return RunCommand(std::string(MAPALIGN_CLIENT_PATH) +
                          " --server 127.0.0.1:" + std::to_string(port) + " " + args,
                      dir_ + "/client.err");
  }

  std::string dir_;
  Eigen::Isometry3d truth_ = Eigen::Isometry3d::Identity();
};

void ExpectSameBest(const nlohmann::json& a, const nlohmann::json& b) {
  ASSERT_FALSE(a["hypotheses"].empty());
  ASSERT_FALSE(b["hypotheses"].empty());
  // The same inputs give the same answer to the last bit (JSON carries every digit of a double).
  EXPECT_TRUE(FromJson(a["hypotheses"][0]["T_map_submap"])
                  .isApprox(FromJson(b["hypotheses"][0]["T_map_submap"]), 1e-12));
}

TEST_F(E2eTest, ClientAlignMatchesOfflineRegister) {
  WriteSite();
  ServerProcess server(dir_, {"--workers", "1", "--map", "site=" + dir_ + "/map.pcd"});
  const int port = server.WaitForPort();
  ASSERT_GT(port, 0) << server.Log();
  auto rc = client::RobotClient::Connect("127.0.0.1:" + std::to_string(port));
  ASSERT_TRUE(rc->WaitForServing(std::chrono::minutes(4)).ok()) << server.Log();

  const CommandRun served =
      Client(port, "align --map-id site --submap " + dir_ + "/sub.pcd --json");
  ASSERT_EQ(served.exit_code, 0) << served.err;
  const CommandRun offline = RunCommand(std::string(MAPALIGN_TOOL_PATH) + " register --map " +
                                            dir_ + "/map.pcd --submap " + dir_ + "/sub.pcd --json",
                                        dir_ + "/tool.err");
  ASSERT_EQ(offline.exit_code, 0) << offline.err;
  const auto a = nlohmann::json::parse(served.out);
  const auto b = nlohmann::json::parse(offline.out);
  // The same contract: the same keys at the top and in the timings, diagnostics and hypotheses.
  for (const char* k : {"hypotheses", "timings_ms", "preset", "diagnostics"}) {
    EXPECT_TRUE(a.contains(k)) << k;
  }
  for (const char* part : {"timings_ms", "diagnostics"}) {
    for (const auto& [k, v] : b[part].items()) EXPECT_TRUE(a[part].contains(k)) << part << "." << k;
  }
  EXPECT_EQ(a["preset"], b["preset"]);
  ExpectSameBest(a, b);
  for (const auto& [k, v] : b["hypotheses"][0].items()) EXPECT_TRUE(a["hypotheses"][0].contains(k));
  const PoseError e = ComputePoseError(FromJson(a["hypotheses"][0]["T_map_submap"]), truth_);
  EXPECT_LT(e.translation, 0.5);
  EXPECT_LT(e.rotation, 2.0 * M_PI / 180.0);

  // --png draws the fused map fetched from the server with the sub-map at each hypothesis.
  const CommandRun png =
      Client(port, "align --map-id site --submap " + dir_ + "/sub.pcd --png " + dir_ + "/p.png");
  ASSERT_EQ(png.exit_code, 0) << png.err;
  EXPECT_NE(png.out.find("picture: " + dir_ + "/p.png"), std::string::npos) << png.out;
  std::ifstream png_file(dir_ + "/p.png", std::ios::binary);
  std::string magic(8, '\0');
  png_file.read(magic.data(), 8);
  EXPECT_EQ(magic, std::string("\x89PNG\r\n\x1a\n", 8));

  // `upload --wait` returns once the map is READY (not while LOADING), and prints no progress
  // when stderr is not a terminal.
  const CommandRun up =
      Client(port, "upload --map-id again --map " + dir_ + "/map.pcd --wait --json");
  ASSERT_EQ(up.exit_code, 0) << up.err;
  EXPECT_EQ(nlohmann::json::parse(up.out)["state"], "READY") << up.out;
  EXPECT_EQ(up.err.find('%'), std::string::npos) << up.err;

  // `maps` lists it; exit codes: bad input 2 (one line), server/connection errors 3.
  const CommandRun maps = Client(port, "maps --json");
  ASSERT_EQ(maps.exit_code, 0) << maps.err;
  EXPECT_EQ(nlohmann::json::parse(maps.out)[0]["state"], "READY");
  const CommandRun unknown = Client(port, "align --map-id nope --submap " + dir_ + "/sub.pcd");
  EXPECT_EQ(unknown.exit_code, 2) << unknown.err;
  const CommandRun missing = Client(port, "align --map-id site --submap " + dir_ + "/missing.pcd");
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_EQ(std::count(missing.err.begin(), missing.err.end(), '\n'), 1) << missing.err;
  const CommandRun no_flag = Client(port, "align --map-id site");
  EXPECT_EQ(no_flag.exit_code, 2);
  // `align` and `bench` refuse an unknown grid mode before any call.
  for (const std::string command : {"align", "bench"}) {
    const CommandRun bad_grid =
        Client(port, command + " --map-id site --grid sometimes --submap " + dir_ + "/sub.pcd");
    EXPECT_EQ(bad_grid.exit_code, 2) << command << ": " << bad_grid.err;
    EXPECT_NE(bad_grid.err.find("--grid: expected auto, only or off"), std::string::npos)
        << command << ": " << bad_grid.err;
  }
  const CommandRun grid_only =
      Client(port, "align --map-id site --grid only --json --submap " + dir_ + "/sub.pcd");
  ASSERT_EQ(grid_only.exit_code, 0) << grid_only.err;
  EXPECT_EQ(nlohmann::json::parse(grid_only.out)["diagnostics"]["correspondences"], 0)
      << grid_only.out;
  // `bench` takes the same grid modes.
  const CommandRun bench_grid =
      Client(port, "bench --map-id site --grid only --submap " + dir_ + "/sub.pcd --repeat 2");
  ASSERT_EQ(bench_grid.exit_code, 0) << bench_grid.err;
  EXPECT_EQ(nlohmann::json::parse(bench_grid.out)["errors"], 0) << bench_grid.out;
  const CommandRun other =
      Client(port, "align --map-id site --preset shot --submap " + dir_ + "/sub.pcd");
  EXPECT_EQ(other.exit_code, 3) << other.err;  // FAILED_PRECONDITION: the map's parameters differ
  EXPECT_EQ(server.Stop(), 0) << server.Log();
  const CommandRun down = Client(port, "maps");
  EXPECT_EQ(down.exit_code, 3) << down.err;
}

// Each start's metrics count the index cache: a miss (absent) cold, a hit warm, a miss (unusable)
// for the corrupt entry.
TEST_F(E2eTest, RestartLoadsTheCacheAndRebuildsACorruptOne) {
  WriteSite();
  const std::vector<std::string> args = {
      "--workers",     "1",         "--map",      "site=" + dir_ + "/map.pcd", "--cache-dir",
      dir_ + "/cache", "--metrics", "127.0.0.1:0"};
  // `miss`: the reason of the expected cache miss, or nullptr for a hit.
  auto start = [&](bool expect_cache, const char* miss) -> std::string {
    ServerProcess server(dir_, args);
    const int port = server.WaitForPort();
    EXPECT_GT(port, 0) << server.Log();
    if (port <= 0) return "";
    auto rc = client::RobotClient::Connect("127.0.0.1:" + std::to_string(port));
    EXPECT_TRUE(rc->WaitForServing(std::chrono::minutes(4)).ok()) << server.Log();
    // The exposer's port (127.0.0.1:0 lets the kernel pick): logged before the gRPC port is
    // written; the log file collects every start, so the last line is this one's.
    const std::string log = server.Log();
    const std::regex logged(R"(metrics on port ([0-9]+))");
    int metrics_port = 0;
    for (std::sregex_iterator it(log.begin(), log.end(), logged), end; it != end; ++it) {
      metrics_port = std::stoi((*it)[1]);
    }
    EXPECT_GT(metrics_port, 0) << log;
    if (metrics_port <= 0) return "";
    auto metrics = scrape::Scrape::Get(metrics_port);
    EXPECT_TRUE(metrics.ok()) << metrics.status();
    if (!metrics.ok()) return "";
    EXPECT_EQ(metrics->Sum("mapalign_index_cache_hits_total"), miss == nullptr ? 1.0 : 0.0);
    EXPECT_EQ(metrics->Sum("mapalign_index_cache_misses_total"), miss == nullptr ? 0.0 : 1.0);
    if (miss != nullptr) {
      EXPECT_EQ(metrics->Sum("mapalign_index_cache_misses_total", {{"reason", miss}}), 1.0) << miss;
    }
    // mapalign_build_info names what --version prints.
    const auto build = metrics->Matching("mapalign_build_info");
    EXPECT_EQ(build.size(), 1u);
    if (build.size() == 1) {
      const CommandRun version =
          RunCommand(std::string(MAPALIGN_SERVER_PATH) + " --version", dir_ + "/version.err");
      EXPECT_EQ(version.out, "mapalign-server " + build[0].labels.at("version") + " (commit " +
                                 build[0].labels.at("commit") + ")\n");
      EXPECT_EQ(build[0].value, 1.0);
    }
    auto info = rc->GetMapInfo("site");
    EXPECT_TRUE(info.ok()) << info.status();
    if (!info.ok()) return "";
    EXPECT_EQ(info->state(), v1::MAP_STATE_READY);
    EXPECT_EQ(info->from_cache(), expect_cache) << server.Log();
    const CommandRun info_cli = Client(port, "info --map-id site --json");
    EXPECT_EQ(info_cli.exit_code, 0) << info_cli.err;
    EXPECT_EQ(nlohmann::json::parse(info_cli.out)["from_cache"].get<bool>(), expect_cache);
    const CommandRun served =
        Client(port, "align --map-id site --submap " + dir_ + "/sub.pcd --json");
    EXPECT_EQ(served.exit_code, 0) << served.err;
    EXPECT_FALSE(nlohmann::json::parse(served.out)["hypotheses"].empty());
    EXPECT_EQ(server.Stop(), 0) << server.Log();
    std::printf("start (%s): map READY in %.0f ms (index built in %.0f ms)\n",
                expect_cache ? "warm" : "cold", info->load_ms(), info->build_ms());
    return info->cache_path();
  };
  const std::string cache = start(false, "absent");
  ASSERT_FALSE(cache.empty());
  ASSERT_TRUE(std::filesystem::exists(cache));
  start(true, nullptr);
  // A corrupt cache file is detected (checksum), logged, rebuilt and rewritten.
  {
    std::fstream f(cache, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(100);
    f.put('\x5a');
  }
  start(false, "unusable");
  start(true, nullptr);
}

// A robot drives 40 m through the simulated outdoor site (`mapalign simulate`: ray-cast UAV map,
// 16-beam LiDAR scans every 0.8 m, odometry frame = the first scan's) and replays it through
// `mapalign-client localize`: the session converges to the ground truth within 3 m / 5 deg.
TEST_F(E2eTest, LocalizeOnASimulatedRunConverges) {
  const std::string run = dir_ + "/run";
  const CommandRun sim =
      RunCommand(std::string(MAPALIGN_TOOL_PATH) +
                     " simulate --scene outdoor --seed 1 --scans 50 --out " + run,
                 dir_ + "/sim.err");
  ASSERT_EQ(sim.exit_code, 0) << sim.err;
  ServerProcess server(dir_, {"--workers", "1", "--map", "site=" + run + "/map.pcd", "--voxel-size",
                              "0.5", "--cache-dir", dir_ + "/cache"});
  const int port = server.WaitForPort();
  ASSERT_GT(port, 0) << server.Log();
  bool serving = false;
  for (int i = 0; i < 300 && !serving; ++i) {  // the map index is built at start (~5-20 s)
    serving = Client(port, "health").exit_code == 0;
    if (!serving) std::this_thread::sleep_for(std::chrono::milliseconds(500));
  }
  ASSERT_TRUE(serving) << server.Log();
  const CommandRun loc = Client(port, "localize --map-id site --run " + run +
                                          "/manifest.json --max-scans 50 --png " + dir_ + "/l.png");
  ASSERT_EQ(loc.exit_code, 0) << loc.out << loc.err;
  std::smatch m;
  ASSERT_TRUE(
      std::regex_search(loc.out, m, std::regex(R"(final: e_t ([0-9.]+) m, e_r ([0-9.]+) deg)")))
      << loc.out;
  EXPECT_LT(std::stod(m[1]), 3.0) << loc.out;
  EXPECT_LT(std::stod(m[2]), 5.0) << loc.out;
  // Each update names the scans in the sub-map it aligned, never more than had arrived.
  const std::regex update(R"(sub-map of scans 0-([0-9]+) \(([0-9]+) points; ([0-9]+) received\))");
  int updates = 0;
  for (std::sregex_iterator it(loc.out.begin(), loc.out.end(), update), end; it != end; ++it) {
    ++updates;
    EXPECT_LE(std::stoul((*it)[1]) + 1, std::stoul((*it)[3])) << (*it)[0];
    EXPECT_GT(std::stoul((*it)[2]), 0u) << (*it)[0];
  }
  EXPECT_GT(updates, 0) << loc.out;
  // --png: the last update's hypotheses over the fused map, with the scans it aligned.
  EXPECT_NE(loc.out.find("picture: " + dir_ + "/l.png"), std::string::npos) << loc.out;
  std::ifstream png_file(dir_ + "/l.png", std::ios::binary);
  std::string magic(8, '\0');
  png_file.read(magic.data(), 8);
  EXPECT_EQ(magic, std::string("\x89PNG\r\n\x1a\n", 8));
  EXPECT_EQ(server.Stop(), 0);
}

// A --map that cannot be loaded ends the server with a non-zero exit code and a message naming
// it (instead of NOT_SERVING forever); --keep-serving-on-map-failure serves the other maps.
TEST_F(E2eTest, StartupMapFailureExitsUnlessAskedToKeepServing) {
  WriteSite();
  {
    std::ofstream bad(dir_ + "/corrupt.pcd");
    bad << "# .PCD v0.7\nFIELDS x y z\nthis is not a point cloud\n";
  }
  {
    ServerProcess server(dir_, {"--map", "bad=" + dir_ + "/corrupt.pcd"});
    // Bounded: the map fails at once (reading it), the server must not wait for anything.
    EXPECT_EQ(server.WaitForExit(std::chrono::seconds(120)), 1) << server.Log();
    EXPECT_NE(server.Log().find("start-up map 'bad' failed to load"), std::string::npos)
        << server.Log();
  }
  ServerProcess server(dir_, {"--map", "bad=" + dir_ + "/corrupt.pcd", "--map",
                              "good=" + dir_ + "/map.pcd", "--keep-serving-on-map-failure"});
  const int port = server.WaitForPort();
  ASSERT_GT(port, 0) << server.Log();
  auto client = client::RobotClient::Connect("127.0.0.1:" + std::to_string(port));
  ASSERT_TRUE(client->WaitForServing(std::chrono::seconds(240)).ok()) << server.Log();
  auto bad = client->GetMapInfo("bad");
  ASSERT_TRUE(bad.ok()) << bad.status();
  EXPECT_EQ(bad->state(), v1::MAP_STATE_FAILED);
  auto good = client->GetMapInfo("good");
  ASSERT_TRUE(good.ok()) << good.status();
  EXPECT_EQ(good->state(), v1::MAP_STATE_READY);
  EXPECT_TRUE(server.Alive());
  // The CLI prints the server's ErrorInfo reason (and metadata) with the code.
  const CommandRun unknown = Client(port, "info --map-id nope");
  EXPECT_EQ(unknown.exit_code, 2);
  EXPECT_NE(unknown.err.find("[NOT_FOUND reason=UNKNOWN_MAP map_id=nope]"), std::string::npos)
      << unknown.err;
  const CommandRun not_ready = Client(port, "align --map-id bad --submap " + dir_ + "/sub.pcd");
  EXPECT_EQ(not_ready.exit_code, 3);
  EXPECT_NE(not_ready.err.find("reason=MAP_NOT_READY map_id=bad state=FAILED"), std::string::npos)
      << not_ready.err;
  EXPECT_EQ(server.Stop(), 0);
}

}  // namespace
}  // namespace mapalign
