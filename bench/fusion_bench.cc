// Fused-map figures on the simulated outdoor site (~80 x 80 m): building the base from the UAV
// map, inserting UGV scans (points/s), serialising .bt, computing traversability, and GetOctoMap
// latency through an in-process server (full map, a 20 m box, and the up-to-date short answer).
// Prints one JSON object. Usage: mapalign_fusion_bench [--scans N]
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <vector>

#include "client/robot_client.h"
#include "core/fusion/fused_map.h"
#include "core/fusion/render.h"
#include "core/fusion/traversability.h"
#include "core/sim/scenario.h"
#include "server/server.h"

namespace {

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mapalign;
  spdlog::set_level(spdlog::level::warn);
  int scans = 30;
  for (int i = 1; i + 1 < argc; ++i) {
    if (std::strcmp(argv[i], "--scans") == 0) scans = std::atoi(argv[i + 1]);
  }
  auto site = MakeOutdoorSite();
  if (!site.ok()) return 1;
  auto uav = SimulateUavMap(*site);
  if (!uav.ok()) return 1;
  auto t0 = Clock::now();
  auto fused = FusedMap::Create(**uav);
  if (!fused.ok()) return 1;
  const double create_ms = Ms(t0);
  UgvRunParams rp;
  rp.scans = scans;
  auto run = SimulateUgvRun(*site, rp);
  if (!run.ok()) return 1;
  std::vector<double> per_scan;
  std::size_t points = 0;
  double insert_ms = 0.0;
  for (const UgvScan& s : run->scans) {
    t0 = Clock::now();
    auto u = (*fused)->InsertScan(*s.points, s.T_map_scan);
    const double ms = Ms(t0);
    if (!u.ok()) return 1;
    per_scan.push_back(ms);
    insert_ms += ms;
    points += s.points->size();
  }
  t0 = Clock::now();
  auto bt = (*fused)->SerializeBt();
  const double serialize_ms = Ms(t0);
  const FusedMapStats st = (*fused)->Stats();
  absl::StatusOr<TraversabilityGrid> grid = absl::UnknownError("");
  t0 = Clock::now();
  (*fused)->Read([&](const FusedMapView& v) { grid = ComputeTraversability(v.tree); });
  const double trav_ms = Ms(t0);
  t0 = Clock::now();
  auto png = EncodePng(*RenderTraversability(*grid, 4));
  const double png_ms = Ms(t0);

  // The RPC: an in-process server with the same UAV map (indexed once), and the run localised.
  const std::string dir = "/tmp/mapalign_fusion_bench_" + std::to_string(::getpid());
  server::ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.cache_dir = dir;
  auto server = server::Server::Start(o);
  if (!server.ok()) return 1;
  auto client = client::RobotClient::Connect("127.0.0.1:" + std::to_string((*server)->port()));
  if (!client->UploadMap("site", **uav).ok()) return 1;
  auto ready = (*server)->maps().WaitSettled("site");
  if (!ready.ok() || ready->fused == nullptr) return 1;
  for (const UgvScan& s : run->scans) {
    if (!ready->fused->InsertScan(*s.points, s.T_map_scan).ok()) return 1;
  }
  std::vector<double> full_ms, box_ms, short_ms;
  std::size_t full_bytes = 0, box_bytes = 0;
  const Eigen::Vector3d c = run->scans.back().T_map_scan.translation();
  client::OctoMapCall box;
  box.bbox = Eigen::AlignedBox3d(c - Eigen::Vector3d(10, 10, 5), c + Eigen::Vector3d(10, 10, 10));
  for (int i = 0; i < 10; ++i) {
    auto r = client->GetOctoMap("site");
    if (!r.ok()) return 1;
    full_ms.push_back(r->round_trip_ms);
    full_bytes = r->bt.size();
    auto b = client->GetOctoMap("site", box);
    if (!b.ok()) return 1;
    box_ms.push_back(b->round_trip_ms);
    box_bytes = b->bt.size();
    client::OctoMapCall known;
    known.known_version = r->header.version();
    auto k = client->GetOctoMap("site", known);
    if (!k.ok() || !k->header.up_to_date()) return 1;
    short_ms.push_back(k->round_trip_ms);
  }
  server->reset();
  std::filesystem::remove_all(dir);

  nlohmann::json j = {{"site", "outdoor (MakeOutdoorSite, ~80 x 80 m)"},
                      {"uav_points", (*uav)->size()},
                      {"resolution_m", 0.2},
                      {"create_ms", create_ms},
                      {"scans", run->scans.size()},
                      {"scan_points_mean", points / std::max<std::size_t>(1, run->scans.size())},
                      {"insert_ms_per_scan_median", Median(per_scan)},
                      {"insert_points_per_s", points / (insert_ms / 1000.0)},
                      {"leaf_nodes", st.leaf_nodes},
                      {"robot_voxels", st.robot_voxels},
                      {"bt_bytes", bt->bytes.size()},
                      {"serialize_ms", serialize_ms},
                      {"traversability_ms", trav_ms},
                      {"traversability_cells", grid->cells.size()},
                      {"traversability_png_ms", png_ms},
                      {"traversability_png_bytes", png->size()},
                      {"get_octomap_full_ms_median", Median(full_ms)},
                      {"get_octomap_full_bytes", full_bytes},
                      {"get_octomap_box20m_ms_median", Median(box_ms)},
                      {"get_octomap_box20m_bytes", box_bytes},
                      {"get_octomap_up_to_date_ms_median", Median(short_ms)}};
  std::cout << j.dump(2) << "\n";
  return 0;
}
