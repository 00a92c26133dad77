// End-to-end tests of the `mapalign` binary: exit codes, one-line errors, the JSON contract.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/sim/scene.h"
#include "core/util/version.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

struct ToolRun {
  int exit_code = -1;
  std::string out;
  std::string err;
};

// Runs `binary args` and returns its exit code, stdout and stderr.
ToolRun RunBinary(const std::string& binary, const std::string& args) {
  // Per process: ctest runs the cases of this file as parallel processes.
  const std::string err_path =
      ::testing::TempDir() + "/tool_test_stderr." + std::to_string(::getpid()) + ".txt";
  const std::string cmd = binary + " " + args + " 2>" + err_path;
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

// Runs the `mapalign` tool with `args`.
ToolRun RunTool(const std::string& args) { return RunBinary(MAPALIGN_TOOL_PATH, args); }

class ToolTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ =
        new std::string(::testing::TempDir() + "/mapalign_tool_test." + std::to_string(::getpid()));
    std::filesystem::create_directories(*dir_);
    // Under the sanitizers a 24 m site with 24 objects (tests/test_util.h, SmallInputs).
    const bool small = testing::SmallInputs();
    SceneParams p;
    p.extent = small ? 24.0 : 40.0;
    p.objects = small ? 24 : 60;
    p.layout_seed = 11;
    auto map = MakeStructuredScene(p);
    p.noise_seed = 9;
    p.spacing = 0.12;
    p.crop_centre = Eigen::Vector2d(3, -2);
    p.crop_radius = small ? 9.0 : 14.0;
    auto sub = MakeStructuredScene(p);
    truth_ = new Eigen::Isometry3d(RandomTransform(31, 10.0).inverse());
    ASSERT_TRUE(SavePcd(*dir_ + "/map.pcd", **map).ok());
    ASSERT_TRUE(SavePcd(*dir_ + "/sub.pcd", *TransformCloud(**sub, truth_->inverse())).ok());
    std::ofstream(*dir_ + "/garbage.ply") << "ply\nformat nonsense\n";
    std::ofstream(*dir_ + "/empty.pcd");
    Cloud nan_cloud;
    for (int i = 0; i < 20; ++i) nan_cloud.push_back(PointT(NAN, 0, 0));
    std::ofstream(*dir_ + "/nan.pcd")
        << "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
           "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\nnan 0 0\n0 nan 0\n";
  }
  static void TearDownTestSuite() {
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete truth_;
  }
  static std::string* dir_;
  static Eigen::Isometry3d* truth_;
};
std::string* ToolTest::dir_ = nullptr;
Eigen::Isometry3d* ToolTest::truth_ = nullptr;

Eigen::Isometry3d FromJson(const nlohmann::json& m) {
  Eigen::Isometry3d T;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) T.matrix()(r, c) = m.at(r * 4 + c).get<double>();
  }
  return T;
}

TEST_F(ToolTest, RegisterPrintsTheJsonContract) {
  const ToolRun r = RunTool("register --map " + *dir_ + "/map.pcd --submap " + *dir_ +
                            "/sub.pcd --voxel-size 0.25 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_TRUE(j.contains("hypotheses") && j.contains("timings_ms") && j.contains("preset"));
  EXPECT_EQ(j["preset"], "default");
  for (const char* k :
       {"keypoints", "descriptors", "matching", "estimation", "refinement", "total"}) {
    EXPECT_TRUE(j["timings_ms"].contains(k)) << k;
  }
  ASSERT_FALSE(j["hypotheses"].empty());
  const auto& h = j["hypotheses"][0];
  ASSERT_EQ(h["T_map_submap"].size(), 16u);
  EXPECT_GE(h["confidence"].get<double>(), 0.0);
  EXPECT_LE(h["confidence"].get<double>(), 1.0);
  EXPECT_GT(h["inliers"].get<int>(), 0);
  const PoseError e = ComputePoseError(FromJson(h["T_map_submap"]), *truth_);
  EXPECT_LT(e.translation, 0.5);
  EXPECT_LT(e.rotation, 2.0 * M_PI / 180.0);
  // The covariance: 36 numbers, symmetric, positive variances.
  ASSERT_EQ(h["covariance"].size(), 36u);
  for (int r = 0; r < 6; ++r) {
    EXPECT_GT(h["covariance"][r * 6 + r].get<double>(), 0.0) << r;
    for (int c = 0; c < r; ++c) {
      EXPECT_NEAR(h["covariance"][r * 6 + c].get<double>(),
                  h["covariance"][c * 6 + r].get<double>(), 1e-12);
    }
  }
}

TEST_F(ToolTest, SavedIndexGivesTheSameAnswer) {
  const std::string idx = *dir_ + "/map.idx";
  const ToolRun build =
      RunTool("index --map " + *dir_ + "/map.pcd --out " + idx + " --voxel-size 0.25");
  ASSERT_EQ(build.exit_code, 0) << build.err;
  const ToolRun direct = RunTool("register --map " + *dir_ + "/map.pcd --submap " + *dir_ +
                                 "/sub.pcd --voxel-size 0.25 --json");
  const ToolRun cached =
      RunTool("register --map-index " + idx + " --submap " + *dir_ + "/sub.pcd --json");
  ASSERT_EQ(direct.exit_code, 0) << direct.err;
  ASSERT_EQ(cached.exit_code, 0) << cached.err;
  const auto a = nlohmann::json::parse(direct.out)["hypotheses"];
  const auto b = nlohmann::json::parse(cached.out)["hypotheses"];
  ASSERT_FALSE(a.empty());
  ASSERT_FALSE(b.empty());
  // The saved index holds what was computed: the same answer to the last bit.
  EXPECT_TRUE(FromJson(a[0]["T_map_submap"]).isApprox(FromJson(b[0]["T_map_submap"]), 1e-12));
  // Another preset than the index's is refused, not silently mixed.
  const ToolRun mixed =
      RunTool("register --map-index " + idx + " --submap " + *dir_ + "/sub.pcd --preset shot");
  EXPECT_EQ(mixed.exit_code, 2);
  EXPECT_NE(mixed.err.find("other feature parameters"), std::string::npos) << mixed.err;
}

TEST_F(ToolTest, BadInputExitsTwoWithOneLine) {
  const std::string sub = " --submap " + *dir_ + "/sub.pcd";
  const std::vector<std::string> cases = {
      std::string(""),
      "register",
      "register --map " + *dir_ + "/missing.pcd" + sub,
      "register --map " + *dir_ + "/garbage.ply" + sub,
      "register --map " + *dir_ + "/empty.pcd" + sub,
      "register --map " + *dir_ + "/nan.pcd" + sub,
      "register --map " + *dir_ + "/map.pcd" + sub + " --preset nope",
      "register --map " + *dir_ + "/map.pcd" + sub + " --voxel-size -1",
      "register --map " + *dir_ + "/map.pcd" + sub + " --voxel-size abc",
      "register --map " + *dir_ + "/map.pcd" + sub + " --bogus",
      "register --map-index " + *dir_ + "/garbage.ply" + sub,
      "frobnicate"};
  for (const std::string& args : cases) {
    const ToolRun r = RunTool(args);
    EXPECT_EQ(r.exit_code, 2) << "args: " << args << "\nstderr: " << r.err;
    EXPECT_FALSE(r.err.empty()) << args;
    if (args.rfind("register --", 0) == 0) {
      // One line of our own, nothing from PCL.
      EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << "\n" << r.err;
    }
  }
}

TEST_F(ToolTest, HelpAndPresets) {
  EXPECT_EQ(RunTool("--help").exit_code, 0);
  // --help after a command prints the usage too (--version: VersionsNameTheCommit).
  for (const char* args : {"register --help", "simulate --help", "eval -h"}) {
    const ToolRun h = RunTool(args);
    EXPECT_EQ(h.exit_code, 0) << args << "\n" << h.err;
    EXPECT_NE(h.out.find("Usage: mapalign "), std::string::npos) << args;
  }
  const ToolRun p = RunTool("presets");
  EXPECT_EQ(p.exit_code, 0);
  EXPECT_NE(p.out.find("shot-fgr-gr"), std::string::npos);
  EXPECT_NE(p.out.find("esf-seg"), std::string::npos);
}

// Every binary's --version names the project's version and the commit of the build (git's short
// HEAD when it was built, or "unknown" outside a git checkout), the same as the library's.
TEST(ToolVersion, VersionsNameTheCommit) {
  const std::string commit = BuildCommit();
  EXPECT_TRUE(
      commit == "unknown" ||
      (commit.size() >= 12 && commit.find_first_not_of("0123456789abcdef") == std::string::npos))
      << commit;
  const std::vector<std::pair<std::string, std::string>> binaries = {
      {"mapalign", MAPALIGN_TOOL_PATH},
      {"mapalign-server", MAPALIGN_SERVER_PATH},
      {"mapalign-client", MAPALIGN_CLIENT_PATH},
      {"mapalign-load", MAPALIGN_LOAD_PATH}};
  for (const auto& [name, path] : binaries) {
    if (path.empty()) continue;  // no service build
    const ToolRun v = RunBinary(path, "--version");
    EXPECT_EQ(v.exit_code, 0) << name << "\n" << v.err;
    EXPECT_EQ(v.out, name + " " + MAPALIGN_VERSION + " (commit " + commit + ")\n");
  }
}

// `COMMAND --help` of mapalign and mapalign-client (CLI11, tools/common/cli.h): exit 0, that
// command's usage and options (and no other command's), an example of it and the footer (exit
// codes).
TEST(ToolHelp, EveryCommandHasItsOwnHelpWithAnExample) {
  struct Tool {
    std::string name, path;
    std::vector<std::pair<std::string, std::string>> commands;  // command, one of its options
  };
  const std::vector<Tool> tools = {{"mapalign",
                                    MAPALIGN_TOOL_PATH,
                                    {{"register", "--submap FILE"},
                                     {"index", "--out FILE"},
                                     {"demo", "--with-gravity"},
                                     {"simulate", "--scene NAME"},
                                     {"submap", "--truth-out FILE"},
                                     {"eval", "--max-scans N"},
                                     {"presets", "-h,--help"}}},
                                   {"mapalign-client",
                                    MAPALIGN_CLIENT_PATH,
                                    {{"maps", "--json"},
                                     {"info", "--map-id ID"},
                                     {"load", "--wait-timeout S"},
                                     {"upload", "--units UNIT"},
                                     {"align", "--gravity GX,GY,GZ"},
                                     {"health", "-h,--help"},
                                     {"bench", "--concurrency C"},
                                     {"localize", "--max-submap-points N"},
                                     {"octomap", "--known-version V"},
                                     {"traversability", "--max-slope DEG"},
                                     {"watch", "--max-updates N"}}}};
  for (const Tool& tool : tools) {
    if (tool.path.empty()) continue;  // no service build
    for (const auto& [c, option] : tool.commands) {
      const ToolRun h = RunBinary(tool.path, c + " --help");
      EXPECT_EQ(h.exit_code, 0) << c << "\n" << h.err;
      EXPECT_NE(h.out.find("Usage: " + tool.name + " " + c + " "), std::string::npos) << h.out;
      EXPECT_NE(h.out.find("\n  " + option), std::string::npos) << c << "\n" << h.out;
      EXPECT_NE(h.out.find("Example:\n  " + tool.name + " "), std::string::npos) << c;
      EXPECT_NE(h.out.find(" " + c + " "), std::string::npos) << c;
      EXPECT_NE(h.out.find("xit codes"), std::string::npos) << c;
      const std::string other = c == "eval" ? " register " : " eval ";
      EXPECT_EQ(h.out.find(other), std::string::npos) << c << ": another command's help";
    }
  }
}

// mapalign-load's help (CLI11): exit 0, every flag with its range or default, an example.
TEST(ToolHelp, LoadHelpListsEveryFlagAndAnExample) {
  if (std::string(MAPALIGN_LOAD_PATH).empty()) GTEST_SKIP() << "no service build";
  const ToolRun h = RunBinary(MAPALIGN_LOAD_PATH, "--help");
  EXPECT_EQ(h.exit_code, 0) << h.err;
  for (const char* want : {"--map-id", "REQUIRED", "--concurrency", "[1 - 256]", "--token-file",
                           "--grid", "Example:", "Exit codes:"}) {
    EXPECT_NE(h.out.find(want), std::string::npos) << want << "\n" << h.out;
  }
}

// mapalign-server's help (CLI11): exit 0, flags with their rule and default, an example, the exit
// codes (the parser's test checks that every flag is listed).
TEST(ToolHelp, ServerHelpListsItsFlagsAndAnExample) {
  if (std::string(MAPALIGN_SERVER_PATH).empty()) GTEST_SKIP() << "no service build";
  for (const char* args : {"--help", "-h", "--workers 0 --help"}) {
    const ToolRun h = RunBinary(MAPALIGN_SERVER_PATH, args);
    EXPECT_EQ(h.exit_code, 0) << args << "\n" << h.err;
    for (const char* want : {"Usage: mapalign-server", "--listen HOST:PORT=127.0.0.1:50051",
                             "--map ID=PATH", "--workers N:[1 - 256]=2", "--insecure",
                             "--max-connection-age-grace-s", "Example:", "Exit codes:"}) {
      EXPECT_NE(h.out.find(want), std::string::npos) << want << "\n" << h.out;
    }
  }
  const ToolRun bad = RunBinary(MAPALIGN_SERVER_PATH, "--insecure --bogus");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_EQ(bad.err, "mapalign-server: unknown flag --bogus\n");
}

}  // namespace
}  // namespace mapalign
