// Crash safety of what the server writes. The real mapalign-server is killed with SIGKILL
//  - while it builds and writes a map's cache entry (in the middle of the write: frozen the moment
//    the temporary file appears, killed if it is still there; or at a random moment of the cold
//    start): a cache file that exists must be whole (its checksum holds), and the restarted
//    server comes up READY, from that file when it was there;
//  - while a robot's Localize session is fused into the map and snapshots are written every
//    0.2 s (in the middle of a snapshot's write, found the same way, or at a random moment): the
//    snapshot that exists must be whole, the restarted server must serve exactly that state
//    (same uid and version), and only the updates of the last snapshot interval may be lost.
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/inotify.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <random>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/fusion/fused_map.h"
#include "core/pipeline/map_index.h"
#include "core/sim/scene.h"
#include "tests/e2e_util.h"
#include "tests/test_util.h"

namespace mapalign {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// One worker, so that a kill lands while the single build or save is under way.
std::vector<std::string> OneWorker(std::vector<std::string> args) {
  args.insert(args.begin(), {"--workers", "1"});
  return args;
}

std::vector<fs::path> Files(const std::string& dir, const std::string& needle) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.find(needle) != std::string::npos) out.push_back(e.path());
  }
  return out;
}

// The finished cache entries (not temporaries).
std::vector<fs::path> CacheEntries(const std::string& dir) {
  std::vector<fs::path> out;
  for (const auto& p : Files(dir, ".mapidx")) {
    if (p.filename().string().find(".tmp.") == std::string::npos) out.push_back(p);
  }
  return out;
}

// Files created in one directory, seen the moment they appear (inotify), not at the next poll.
class DirWatch {
 public:
  explicit DirWatch(const std::string& dir) : fd_(::inotify_init1(IN_NONBLOCK | IN_CLOEXEC)) {
    if (fd_ >= 0) ::inotify_add_watch(fd_, dir.c_str(), IN_CREATE);
  }
  ~DirWatch() {
    if (fd_ >= 0) ::close(fd_);
  }
  DirWatch(const DirWatch&) = delete;
  DirWatch& operator=(const DirWatch&) = delete;

  bool ok() const { return fd_ >= 0; }

  // Waits up to `timeout_ms` for events and reads every pending one: true when a file whose name
  // contains `needle` was created since the last call.
  bool Created(const std::string& needle, int timeout_ms) {
    pollfd p{fd_, POLLIN, 0};
    bool seen = false;
    while (::poll(&p, 1, seen ? 0 : timeout_ms) > 0) {
      alignas(inotify_event) char buf[4096];
      const ssize_t n = ::read(fd_, buf, sizeof buf);
      if (n <= 0) break;
      for (ssize_t i = 0; i < n;) {
        const auto* e = reinterpret_cast<const inotify_event*>(buf + i);
        if (e->len > 0 && std::strstr(e->name, needle.c_str()) != nullptr) seen = true;
        i += static_cast<ssize_t>(sizeof(inotify_event) + e->len);
      }
      timeout_ms = 0;
    }
    return seen;
  }

 private:
  int fd_;
};

// Freezes `server` the moment a temporary file named with `needle` appears in `dir` and tells
// whether it is still there: then the server is stopped between creating it and the rename, so a
// kill now lands in the middle of the write. False (and the server runs on) when the write was
// already over, when `give_up` passes first, or when the server exited.
bool FreezeMidWrite(e2e::ServerProcess& server, DirWatch& watch, const std::string& dir,
                    const std::string& needle, Clock::time_point give_up) {
  while (Clock::now() < give_up && server.Alive()) {
    if (!watch.Created(needle, 5)) continue;
    if (!server.Freeze()) return false;
    if (!Files(dir, needle).empty()) return true;
    server.Resume();
  }
  return false;
}

TEST(CrashTest, KillDuringCacheWritesThenRestart) {
  const std::string dir = ::testing::TempDir() + "/mapalign_crash_" + std::to_string(::getpid());
  const std::string cache = dir + "/cache";
  fs::remove_all(dir);
  fs::create_directories(cache);
  // Under the sanitizers an 18 m site and four rounds (two killed at a write, one at a random
  // time, one with an entry kept): every path of the eight (tests/test_util.h, SmallInputs).
  const bool small = testing::SmallInputs();
  SceneParams p;
  p.extent = small ? 18.0 : 30.0;
  p.objects = small ? 15 : 40;
  p.layout_seed = 4;
  auto map = MakeStructuredScene(p);
  ASSERT_TRUE(map.ok());
  ASSERT_TRUE(SavePcd(dir + "/map.pcd", **map).ok());
  const std::vector<std::string> args = {"--map", "site=" + dir + "/map.pcd", "--cache-dir", cache};

  std::mt19937 rng(20261213);
  double cold_ms = 4000.0;  // refined by the first clean cold start
  int killed_while_writing = 0, restarts_from_cache = 0, rebuilds = 0;
  const auto t_start = Clock::now();
  const int kRounds = small ? 4 : 8;
  for (int round = 0; round < kRounds; ++round) {
    // Most rounds start without a finished entry so that the killed server is writing one.
    if (round % 4 != 3) {
      for (const auto& e : CacheEntries(cache)) fs::remove(e);
    }
    const bool had_entry_before = !CacheEntries(cache).empty();
    // Even rounds: frozen the moment the entry's temporary file appears and killed if the write
    // is still under way. The entry is written once per start, so a write that was already over
    // is retried with a new server (its entry removed), a few times at most.
    const bool at_write = round % 2 == 0;
    for (int attempt = 0; attempt < (at_write ? 6 : 1); ++attempt) {
      DirWatch watch(cache);
      ASSERT_TRUE(watch.ok()) << std::strerror(errno);
      e2e::ServerProcess victim(dir, OneWorker(args));
      const auto t0 = Clock::now();
      if (at_write) {
        const bool mid_write =
            FreezeMidWrite(victim, watch, cache, ".mapidx.tmp.", t0 + std::chrono::seconds(60));
        ASSERT_TRUE(victim.Alive()) << "round " << round << ": the server exited by itself\n"
                                    << victim.Log();
        victim.Signal(SIGKILL);
        if (mid_write) {
          ++killed_while_writing;
          break;
        }
        for (const auto& e : CacheEntries(cache)) fs::remove(e);
        continue;
      }
      std::uniform_real_distribution<double> when(0.0, 1.3 * cold_ms);
      const auto kill_at = t0 + std::chrono::microseconds(static_cast<long>(1000 * when(rng)));
      while (victim.Alive() && Clock::now() < kill_at) {
        std::this_thread::sleep_for(std::chrono::microseconds(200));
      }
      ASSERT_TRUE(victim.Alive()) << "round " << round << ": the server exited by itself\n"
                                  << victim.Log();
      victim.Signal(SIGKILL);
    }
    // Whatever is there under the final name is whole: the write is tmp + fsync + rename.
    const std::vector<fs::path> entries = CacheEntries(cache);
    ASSERT_LE(entries.size(), 1u);
    for (const auto& e : entries) {
      auto idx = MapIndex::Load(e.string());
      ASSERT_TRUE(idx.ok()) << "round " << round << ": torn cache entry: " << idx.status();
    }
    const bool entry_now = !entries.empty();
    EXPECT_TRUE(entry_now || !had_entry_before) << "a good entry disappeared";

    // A normal restart comes up READY: from the entry when there is one, rebuilt otherwise.
    e2e::ServerProcess server(dir, OneWorker(args));
    const int port = server.WaitForPort();
    ASSERT_GT(port, 0) << server.Log();
    auto rc = client::RobotClient::Connect("127.0.0.1:" + std::to_string(port));
    const auto t_ready = Clock::now();
    ASSERT_TRUE(rc->WaitForServing(std::chrono::minutes(3)).ok()) << server.Log();
    auto info = rc->GetMapInfo("site");
    ASSERT_TRUE(info.ok()) << info.status();
    ASSERT_EQ(info->state(), v1::MAP_STATE_READY) << info->error();
    EXPECT_EQ(info->from_cache(), entry_now) << "round " << round << "\n" << server.Log();
    (info->from_cache() ? restarts_from_cache : rebuilds) += 1;
    if (!info->from_cache() && round == 0) {
      cold_ms = std::chrono::duration<double, std::milli>(Clock::now() - t_ready).count() + 500.0;
    }
    EXPECT_EQ(server.Signal(SIGTERM), 0) << server.Log();
    EXPECT_TRUE(Files(cache, ".tmp.").empty())
        << "round " << round << ": the restart left the killed write's temporary\n"
        << server.Log();
    ASSERT_EQ(CacheEntries(cache).size(), 1u) << "a clean run leaves a cache entry";
    ASSERT_TRUE(MapIndex::Load(CacheEntries(cache)[0].string()).ok());
  }
  std::printf(
      "%d rounds in %.0f s: %d kills while the entry was being written, %d restarts from "
      "the cache, %d rebuilds; %zu stale temporaries left\n",
      kRounds, std::chrono::duration<double>(Clock::now() - t_start).count(), killed_while_writing,
      restarts_from_cache, rebuilds, Files(cache, ".tmp.").size());
  EXPECT_GT(killed_while_writing, 0) << "no kill landed during a cache write";
  EXPECT_GT(rebuilds, 0);
  EXPECT_GT(restarts_from_cache, 0);
  fs::remove_all(dir);
}

// The finished fused-map snapshots (not temporaries).
std::vector<fs::path> Snapshots(const std::string& dir) {
  std::vector<fs::path> out;
  for (const auto& p : Files(dir, ".fmap")) {
    if (p.filename().string().find(".tmp.") == std::string::npos) out.push_back(p);
  }
  return out;
}

// One observation of the fused map's state by a robot polling it.
// The whole file, empty when it does not exist.
std::string ReadFile(const std::string& path) {
  std::ifstream f(path);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

// The versions of the server log's "fused snapshot saved: version=N" lines, in order.
std::vector<std::uint64_t> SavedVersions(const std::string& log) {
  static const std::regex kSaved("fused snapshot saved: version=([0-9]+)");
  std::vector<std::uint64_t> out;
  for (std::sregex_iterator it(log.begin(), log.end(), kSaved), end; it != end; ++it) {
    out.push_back(std::stoull((*it)[1].str()));
  }
  return out;
}

struct SeenVersion {
  std::uint64_t uid = 0;
  std::uint64_t version = 0;
};

TEST(CrashTest, KillDuringFusedMapSnapshotsThenRestart) {
  const std::string dir =
      ::testing::TempDir() + "/mapalign_snapcrash_" + std::to_string(::getpid());
  const std::string cache = dir + "/cache";
  fs::remove_all(dir);
  fs::create_directories(cache);
  const std::string run = dir + "/run";
  const e2e::CommandRun sim =
      e2e::RunCommand(std::string(MAPALIGN_TOOL_PATH) +
                          " simulate --scene outdoor --seed 1 --scans 40 --out " + run,
                      dir + "/sim.err");
  ASSERT_EQ(sim.exit_code, 0) << sim.err;
  constexpr double kIntervalS = 0.2;
  const std::vector<std::string> args = {"--map",
                                         "site=" + run + "/map.pcd",
                                         "--voxel-size",
                                         "0.5",
                                         "--cache-dir",
                                         cache,
                                         "--fusion-snapshot-interval",
                                         std::to_string(kIntervalS)};

  std::mt19937 rng(20261214);
  int kills_during_write = 0, restarts_from_snapshot = 0, checked_loss_bounds = 0;
  std::uint64_t max_lost = 0;
  const auto t_start = Clock::now();
  constexpr int kRounds = 4;
  for (int round = 0; round <= kRounds; ++round) {
    // The state a restart must serve: the snapshot under its final name, if any.
    std::optional<std::pair<std::uint64_t, std::uint64_t>> saved;  // uid, version
    {
      const auto snaps = Snapshots(cache);
      ASSERT_LE(snaps.size(), 1u);
      if (!snaps.empty()) {
        auto loaded = FusedMap::LoadSnapshot(snaps[0].string());
        ASSERT_TRUE(loaded.ok()) << "round " << round << ": torn snapshot: " << loaded.status();
        saved = std::make_pair((*loaded)->uid(), (*loaded)->version());
      }
    }
    const std::size_t log_start = ReadFile(dir + "/server.log").size();  // the log is appended to
    e2e::ServerProcess server(dir, OneWorker(args));
    const int port = server.WaitForPort();
    ASSERT_GT(port, 0) << server.Log();
    auto rc = client::RobotClient::Connect("127.0.0.1:" + std::to_string(port));
    ASSERT_TRUE(rc->WaitForServing(std::chrono::minutes(3)).ok()) << server.Log();
    auto info = rc->GetMapInfo("site");
    ASSERT_TRUE(info.ok()) << info.status();
    ASSERT_EQ(info->state(), v1::MAP_STATE_READY) << info->error();
    client::OctoMapCall probe;  // a 1 m box: the header tells the version, little data moves
    probe.bbox =
        Eigen::AlignedBox3d(Eigen::Vector3d(-0.5, -0.5, -0.5), Eigen::Vector3d(0.5, 0.5, 0.5));
    auto first = rc->GetOctoMap("site", probe);
    ASSERT_TRUE(first.ok()) << first.status();
    if (saved) {
      EXPECT_EQ(first->header.uid(), saved->first)
          << "round " << round << ": not the snapshot's map";
      EXPECT_EQ(first->header.version(), saved->second) << "round " << round;
      restarts_from_snapshot += first->header.uid() == saved->first ? 1 : 0;
    }
    if (round == kRounds) {  // the last restart only checks the state the last kill left
      EXPECT_EQ(server.Signal(SIGTERM), 0) << server.Log();
      break;
    }

    // A robot localizes (its confident answers are fused) while another polls the version.
    std::thread robot([&] {
      e2e::RunCommand(std::string(MAPALIGN_CLIENT_PATH) +
                          " --server 127.0.0.1:" + std::to_string(port) +
                          " localize --map-id site --run " + run + "/manifest.json",
                      dir + "/robot.err");
    });
    std::mutex seen_mu;
    std::vector<SeenVersion> seen;
    std::atomic<bool> stop_polling{false};
    std::thread poller([&] {
      while (!stop_polling) {
        auto r = rc->GetOctoMap("site", probe);
        if (r.ok()) {
          std::lock_guard<std::mutex> lock(seen_mu);
          seen.push_back({r->header.uid(), r->header.version()});
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    });
    const std::uint64_t v0 = first->header.version();
    auto latest_version = [&] {
      std::lock_guard<std::mutex> lock(seen_mu);
      return seen.empty() ? v0 : seen.back().version;
    };
    // Even rounds: the moment a snapshot's temporary file appears once the map has moved on by a
    // few scans. Odd rounds: a random moment 1-6 s into the session.
    DirWatch watch(cache);
    ASSERT_TRUE(watch.ok()) << std::strerror(errno);
    // A write counts only when the server, frozen, still has the temporary file: then the kill
    // lands between its creation and the rename. Otherwise the server goes on to its next save.
    const bool at_write = round % 2 == 0;
    const double kill_after_s = std::uniform_real_distribution<double>(1.0, 6.0)(rng);
    const auto t0 = Clock::now();
    if (at_write) {
      while (latest_version() < v0 + 3 && Clock::now() < t0 + std::chrono::seconds(60)) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
      watch.Created(".fmap.tmp.", 0);  // the saves before the map moved on do not count
      kills_during_write +=
          FreezeMidWrite(server, watch, cache, ".fmap.tmp.", t0 + std::chrono::seconds(120)) ? 1
                                                                                             : 0;
    } else {
      while (Clock::now() < t0 + std::chrono::duration<double>(kill_after_s)) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      }
    }
    server.Signal(SIGKILL);
    stop_polling = true;
    poller.join();
    robot.join();  // its stream breaks with the server: UNAVAILABLE

    // Every save the server logged as done before it died must be in the snapshot: the log line
    // is written after the rename, so it is the event that proves the save, with no time slack.
    const auto snaps = Snapshots(cache);
    ASSERT_LE(snaps.size(), 1u);
    std::uint64_t must_have = v0, last_seen = v0;
    const std::uint64_t uid_seen = first->header.uid();
    for (const std::uint64_t v : SavedVersions(server.Log().substr(log_start))) {
      must_have = std::max(must_have, v);
    }
    for (const SeenVersion& v : seen) {
      if (v.uid == uid_seen) last_seen = std::max(last_seen, v.version);
    }
    if (snaps.empty()) {
      EXPECT_EQ(must_have, v0) << "round " << round << ": a save was logged but no snapshot is "
                               << "there\n"
                               << server.Log();
      continue;
    }
    auto loaded = FusedMap::LoadSnapshot(snaps[0].string());
    ASSERT_TRUE(loaded.ok()) << "round " << round << ": torn snapshot: " << loaded.status();
    EXPECT_EQ((*loaded)->uid(), uid_seen);
    EXPECT_GE((*loaded)->version(), must_have)
        << "round " << round << ": a logged save is not in the snapshot\n"
        << server.Log();
    if (must_have > v0) ++checked_loss_bounds;
    if (last_seen > (*loaded)->version())
      max_lost = std::max(max_lost, last_seen - (*loaded)->version());
  }
  std::printf(
      "%d rounds in %.0f s: %d kills while a snapshot was being written, %d restarts serving the "
      "snapshot's uid and version, %d rounds where the loss bound was checked, at most %llu "
      "updates lost\n",
      kRounds, std::chrono::duration<double>(Clock::now() - t_start).count(), kills_during_write,
      restarts_from_snapshot, checked_loss_bounds, static_cast<unsigned long long>(max_lost));
  EXPECT_GT(kills_during_write, 0) << "no kill landed during a snapshot write";
  EXPECT_GT(restarts_from_snapshot, 0) << "no restart came back from a snapshot";
  EXPECT_GT(checked_loss_bounds, 0) << "no round logged a save of an update before its kill";
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mapalign
