// End to end under load: the real mapalign-server on a loopback port driven by the real
// mapalign-load. A bounded run (a few dozen calls, concurrency 4, Align and Localize) must finish
// with zero failures and correct answers; an overload run beyond the queue bound must reject the
// excess fast with RESOURCE_EXHAUSTED while the accepted calls still answer correctly, and the
// server must stay healthy with bounded memory.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/sim/scene.h"
#include "tests/e2e_util.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

using e2e::CommandRun;
using e2e::RunCommand;
using e2e::ServerProcess;

class E2eLoadTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = ::testing::TempDir() + "/mapalign_e2e_load_" + std::to_string(::getpid());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    WriteSite();
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  // A 40 m synthetic site (the e2e server test's) and a 9 m-radius sub-map of it under a random
  // rigid motion; the truth goes to truth.json for mapalign-load --truth.
  void WriteSite() {
    // Under the sanitizers a 24 m site with 24 objects (tests/test_util.h, SmallInputs).
    const bool small = testing::SmallInputs();
    SceneParams p;
    p.extent = small ? 24.0 : 40.0;
    p.objects = small ? 24 : 60;
    p.layout_seed = 11;
    auto map = MakeStructuredScene(p);
    ASSERT_TRUE(map.ok());
    p.noise_seed = 9;
    p.spacing = 0.15;
    p.crop_centre = Eigen::Vector2d(3, -2);
    p.crop_radius = 9.0;
    auto sub = MakeStructuredScene(p);
    ASSERT_TRUE(sub.ok());
    submap_points_ = (*sub)->size();
    const Eigen::Isometry3d T_map_sub = RandomTransform(31, 10.0).inverse();
    ASSERT_TRUE(SavePcd(dir_ + "/map.pcd", **map).ok());
    ASSERT_TRUE(SavePcd(dir_ + "/sub.pcd", *TransformCloud(**sub, T_map_sub.inverse())).ok());
    nlohmann::json truth = nlohmann::json::array();
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) truth.push_back(T_map_sub.matrix()(r, c));
    }
    std::ofstream(dir_ + "/truth.json") << nlohmann::json{{"T_map_submap", truth}}.dump();
  }

  CommandRun Load(int port, const std::string& args) {
    return RunCommand(std::string(MAPALIGN_LOAD_PATH) +
                          " --server 127.0.0.1:" + std::to_string(port) + " " + args,
                      dir_ + "/load.err");
  }

  nlohmann::json ReadJson(const std::string& path) {
    std::ifstream f(path);
    return nlohmann::json::parse(f, nullptr, /*allow_exceptions=*/false);
  }

  // The server answers health SERVING and one more alignment, correctly, through the real client.
  void ExpectHealthy(int port) {
    auto rc = client::RobotClient::Connect("127.0.0.1:" + std::to_string(port));
    auto serving = rc->IsServing();
    ASSERT_TRUE(serving.ok()) << serving.status();
    EXPECT_TRUE(*serving);
    const CommandRun after =
        Load(port, "--map-id site --submap " + dir_ + "/sub.pcd --requests 1 --concurrency 1 " +
                       "--truth " + dir_ + "/truth.json --json " + dir_ + "/after.json --quiet");
    ASSERT_EQ(after.exit_code, 0) << after.err;
    const auto j = ReadJson(dir_ + "/after.json");
    EXPECT_EQ(j["ok"], 1) << j.dump(2);
    EXPECT_EQ(j["truth"]["correct"], 1) << j.dump(2);
  }

  std::string dir_;
  std::size_t submap_points_ = 0;
};

TEST_F(E2eLoadTest, BoundedRunHasNoFailuresAndCorrectAnswers) {
  ServerProcess server(dir_, {"--map", "site=" + dir_ + "/map.pcd", "--workers", "2", "--max-queue",
                              "8", "--threads", "1"});
  const int port = server.WaitForPort();
  ASSERT_GT(port, 0) << server.Log();
  auto rc = client::RobotClient::Connect("127.0.0.1:" + std::to_string(port));
  ASSERT_TRUE(rc->WaitForServing(std::chrono::minutes(4)).ok()) << server.Log();

  // 24 calls (12 under the sanitizers), 4 in flight (within workers + queue: none may be refused),
  // 1 in 4 a Localize session.
  // Each call's deadline is generous: a call waits for the one ahead of it on its worker, and this
  // test is about no failures and right answers, not latency (the sanitizer build is 10x slower).
  const int n = testing::SmallInputs() ? 12 : 24;
  const std::string json = dir_ + "/run.json";
  const CommandRun run =
      Load(port, "--map-id site --submap " + dir_ + "/sub.pcd --concurrency 4 --requests " +
                     std::to_string(n) + " " + "--mix align=0.75,localize=0.25 --truth " + dir_ +
                     "/truth.json --json " + json + " --timeout 240 --max-time 480");
  ASSERT_EQ(run.exit_code, 0) << run.err << run.out;
  std::printf("%s", run.out.c_str());
  // The text report names every figure the issue asks for.
  for (const char* k : {"count", "requests/s", "fastest", "slowest", "average", "p50", "p90", "p99",
                        "status codes", "OK"}) {
    EXPECT_NE(run.out.find(k), std::string::npos) << k;
  }
  const auto j = ReadJson(json);
  ASSERT_TRUE(j.is_object()) << "not JSON";
  EXPECT_EQ(j["count"], n);
  EXPECT_EQ(j["issued"], n);
  EXPECT_EQ(j["stopped_by"], "requests");
  EXPECT_EQ(j["failed"], 0) << j.dump(2);
  EXPECT_EQ(j["status_codes"].size(), 1u) << j["status_codes"].dump();
  EXPECT_EQ(j["status_codes"]["OK"], n);
  EXPECT_EQ(j["methods"]["align"]["count"], n * 3 / 4);
  EXPECT_EQ(j["methods"]["localize"]["count"], n / 4);
  EXPECT_EQ(j["submap_points"][0], submap_points_);
  // Every answer (Align, and each session's last update) is the true pose.
  EXPECT_EQ(j["truth"]["judged"], n);
  EXPECT_EQ(j["truth"]["correct"], n) << j.dump(2);
  // Sane figures: ordered percentiles inside [fastest, slowest], a rate that matches count / time.
  const auto& l = j["latency_ms"];
  const double fastest = l["fastest"], p50 = l["p50"], p90 = l["p90"], p99 = l["p99"],
               slowest = l["slowest"], avg = l["average"];
  EXPECT_GT(fastest, 0.0);
  EXPECT_LE(fastest, p50);
  EXPECT_LE(p50, p90);
  EXPECT_LE(p90, p99);
  EXPECT_LE(p99, slowest);
  EXPECT_GE(avg, fastest);
  EXPECT_LE(avg, slowest);
  const double rate = j["requests_per_s"], wall = j["wall_s"];
  EXPECT_GT(wall, 0.0);
  EXPECT_NEAR(rate, n / wall, 1e-6);
  // Four in flight on two workers: the server's queue time shows, and the pipeline did run.
  EXPECT_GT(j["server_align_ms"]["p50"].get<double>(), 1.0);

  // A per-call grid mode reaches the server as a valid request: without the grid (the descriptors
  // alone solve this pair) every Align and Localize answer is still right.
  const CommandRun off =
      Load(port, "--map-id site --submap " + dir_ + "/sub.pcd --concurrency 2 --requests 4 " +
                     "--mix align=0.5,localize=0.5 --grid off --truth " + dir_ + "/truth.json " +
                     "--json " + dir_ + "/off.json --quiet --timeout 240 --max-time 480");
  ASSERT_EQ(off.exit_code, 0) << off.err;
  const auto jo = ReadJson(dir_ + "/off.json");
  EXPECT_EQ(jo["status_codes"]["OK"], 4) << jo.dump(2);
  EXPECT_EQ(jo["truth"]["correct"], 4) << jo.dump(2);

  EXPECT_TRUE(server.Alive());
  ExpectHealthy(port);
  EXPECT_EQ(server.Stop(), 0) << server.Log();
}

TEST_F(E2eLoadTest, OverloadIsRejectedFastAndTheServerStaysHealthy) {
  ServerProcess server(dir_, {"--map", "site=" + dir_ + "/map.pcd", "--workers", "1", "--max-queue",
                              "1", "--threads", "1"});
  const int port = server.WaitForPort();
  ASSERT_GT(port, 0) << server.Log();
  auto rc = client::RobotClient::Connect("127.0.0.1:" + std::to_string(port));
  ASSERT_TRUE(rc->WaitForServing(std::chrono::minutes(4)).ok()) << server.Log();
  const long rss_ready = server.StatusKb("VmRSS");

  // 16 in flight against room for 2 (one running, one waiting): the excess is refused at once.
  const std::string json = dir_ + "/overload.json";
  const CommandRun run =
      Load(port, "--map-id site --submap " + dir_ + "/sub.pcd --concurrency 16 --requests 48 " +
                     "--truth " + dir_ + "/truth.json --json " + json + " --max-time 240");
  ASSERT_EQ(run.exit_code, 0) << run.err << run.out;
  std::printf("%s", run.out.c_str());
  const auto j = ReadJson(json);
  ASSERT_TRUE(j.is_object()) << "not JSON";
  EXPECT_EQ(j["count"], 48);
  const long long ok = j["status_codes"].value("OK", 0LL);
  const long long busy = j["status_codes"].value("RESOURCE_EXHAUSTED", 0LL);
  EXPECT_GT(busy, 0) << j.dump(2);
  EXPECT_GT(ok, 0) << j.dump(2);
  EXPECT_EQ(ok + busy, 48) << "only OK and RESOURCE_EXHAUSTED expected: " << j.dump(2);
  // Accepted calls still answer correctly.
  EXPECT_EQ(j["truth"]["correct"], ok) << j.dump(2);
  // Rejected fast: a refusal costs less than the quickest accepted alignment.
  const double busy_p90 = j["latency_ms_by_status"]["RESOURCE_EXHAUSTED"]["p90"];
  const double ok_fastest = j["latency_ms_by_status"]["OK"]["fastest"];
  EXPECT_LT(busy_p90, ok_fastest) << j.dump(2);
  const std::string first = j["first_error"].value("RESOURCE_EXHAUSTED", "");
  EXPECT_FALSE(first.empty());

  // Still up, still serving, memory bounded (what it held when ready plus a margin for two jobs).
  EXPECT_TRUE(server.Alive());
  ExpectHealthy(port);
  const long hwm = server.StatusKb("VmHWM");
  std::printf("server RSS when ready %ld kB, peak %ld kB\n", rss_ready, hwm);
  EXPECT_GT(hwm, 0);
  EXPECT_LT(hwm, rss_ready + 1024 * 1024) << "peak grew by more than 1 GiB under overload";
  EXPECT_EQ(server.Stop(), 0) << server.Log();
}

TEST_F(E2eLoadTest, RefusesRemoteTargetsAndUnboundedRuns) {
  // Refused before any channel is made: no traffic leaves the machine.
  CommandRun r = RunCommand(
      std::string(MAPALIGN_LOAD_PATH) + " --server 203.0.113.7:50051 --map-id site --points 1000",
      dir_ + "/remote.err");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("not a loopback address"), std::string::npos) << r.err;
  for (const std::string bad : {"--requests 100001", "--duration 601", "--concurrency 257",
                                "--concurrency 0", "--mix align=0,localize=0", "--mix foo=1",
                                "--points 10", "--max-time 1000", "--grid sometimes"}) {
    r = RunCommand(std::string(MAPALIGN_LOAD_PATH) +
                       " --server 127.0.0.1:1 --map-id site --points 1000 " + bad,
                   dir_ + "/bad.err");
    EXPECT_EQ(r.exit_code, 2) << bad << ": " << r.err;
  }
  // A loopback target with no server: exit 3 (unreachable), after the pre-flight check only.
  r = RunCommand(std::string(MAPALIGN_LOAD_PATH) +
                     " --server 127.0.0.1:1 --map-id site --points 1000 --requests 1",
                 dir_ + "/down.err");
  EXPECT_EQ(r.exit_code, 3) << r.err;
}

}  // namespace
}  // namespace mapalign
