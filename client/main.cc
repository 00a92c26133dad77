// mapalign-client: talks to mapalign-server (maps, info, load, upload, align, health).
#include <pcl/common/common.h>
#include <pcl/console/print.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "client/fusion_cmd.h"
#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/fusion/render.h"
#include "core/util/file.h"
#include "core/util/version.h"
#include "net/token.h"
#include "proto/convert.h"
#include "proto/errors.h"
#include "tools/common/args.h"
#include "tools/common/cli.h"
#include "tools/common/progress.h"
#include "tools/common/result_json.h"
#include "tools/common/run_manifest.h"
#include "tools/common/units.h"

namespace mapalign::client {
namespace {

constexpr int kExitOk = 0;
constexpr int kExitBadInput = 2;
constexpr int kExitServer = 3;

const tools::OptionSpec kIdOpt{"map-id", "ID", "the map (required)"};
const tools::OptionSpec kJsonOpt{"json", "", "one JSON object on stdout"};
const tools::OptionSpec kUnitsOpt{"units", "UNIT", "unit of .las files: metres (default) or feet"};
const tools::OptionSpec kPresetOpt{"preset", "NAME", "per-call preset (must match the map's)"};
const tools::OptionSpec kGridOpt{"grid", "MODE",
                                 "the cross-view search: auto, only (the grid alone, descriptor\n"
                                 "stages skipped: faster on aerial maps) or off (default: the\n"
                                 "preset's)"};
const tools::OptionSpec kVoxelOpt{"voxel-size", "M",
                                  "per-call voxel size [m] (default: the map's)"};

// `load` and `upload` options after the map's source: waiting for READY.
std::vector<tools::OptionSpec> WithWait(std::vector<tools::OptionSpec> options) {
  options.push_back({"wait", "", "return once the map is READY (exit 3 when it FAILED)"});
  options.push_back({"wait-timeout", "S", "give up waiting after S seconds (default 600; exit 3)"});
  options.push_back({"quiet", "", "no progress on stderr"});
  options.push_back(kJsonOpt);
  return options;
}

// The connection flags every command takes (before or after it).
std::vector<tools::OptionSpec> ConnectionOptions() {
  return {{"server", "HOST:PORT", "the server; default $MAPALIGN_SERVER, else 127.0.0.1:50051"},
          {"ca", "FILE", "TLS: PEM CA the server's certificate must chain to (implies TLS)"},
          {"tls", "", "TLS with the system's CA roots"},
          {"cert", "FILE", "client certificate for mutual TLS, with --key (implies TLS)"},
          {"key", "FILE", "client key for mutual TLS"},
          {"token", "TOKEN", "bearer token (shows in `ps`: prefer --token-file)"},
          {"token-file", "FILE",
           "bearer token: the file's first line; neither given: the file\n$MAPALIGN_TOKEN_FILE "
           "names, if set"},
          {"lb-policy", "NAME",
           "gRPC load balancing: pick_first (default) or round_robin (spreads\ncalls over every "
           "address of a dns:/// target; docs/deployment.md)"},
          {"keepalive-time-s", "S",
           "ping the server after S s without traffic (default 30; 0: never;\nbelow the server's "
           "--keepalive-min-ping-interval-s, 15, it closes\nthe connection)"}};
}

// The end of every help text: how errors print, the exit codes.
constexpr char kClientFooter[] =
    "Errors print `[CODE reason=REASON key=value ...]`: the server's google.rpc.ErrorInfo (the\n"
    "proto lists the reasons); \"busy, retry later\" refusals are retried (up to 4 attempts,\n"
    "the server's RetryInfo delay) before they are reported.\n"
    "Exit codes: 0 success (also when no hypothesis is confident), 2 bad input (flags,\n"
    "unreadable file, rejected by the server as invalid or unknown), 3 server or connection\n"
    "error (unreachable, TLS handshake refused, busy, not ready, deadline, internal). A\n"
    "missing, wrong or insufficient token (UNAUTHENTICATED, PERMISSION_DENIED) is 2.";

tools::ToolSpec ClientSpec() {
  tools::ToolSpec t;
  t.program = "mapalign-client";
  t.description = "mapalign-client: talks to mapalign-server (maps, alignment, fused map, health).";
  t.common = ConnectionOptions();
  t.footer = kClientFooter;
  const std::string wait_details =
      "--wait returns once the map is READY (exit 3 when it FAILED or S seconds passed); on a\n"
      "terminal the progress goes to stderr (--quiet: not).";
  t.commands = {
      {"maps",
       "maps on the server and their state",
       "",
       "mapalign-client --server station:50051 --ca ca.pem --token-file robot.token maps",
       {kJsonOpt}},
      {"info",
       "one map: state, progress, from_cache, sizes",
       "",
       "mapalign-client info --map-id site --json",
       {kIdOpt, kJsonOpt}},
      {"load", "the server loads one of its files as a map", wait_details,
       "mapalign-client load --map-id site --path /maps/site.las --wait",
       WithWait({kIdOpt, {"path", "SERVER_PATH", "the file, on the server (required)"}})},
      {"upload", "streams a local map file to the server", wait_details,
       "mapalign-client upload --map-id site --map uav.las --units feet --wait",
       WithWait({kIdOpt, {"map", "FILE", "the map (.pcd, .ply, .las) (required)"}, kUnitsOpt})},
      {"align",
       "registers a sub-map into a map on the server: ranked hypotheses",
       "--json prints what `mapalign register --json` prints; --png draws the fused map around\n"
       "the hypotheses (fetched from the server) from above, with the sub-map at each hypothesis.",
       "mapalign-client align --map-id site --submap scan.pcd --gravity 0,0,-9.81 --json",
       {kIdOpt,
        {"submap", "FILE", "the sub-map, in its own frame (required)"},
        kPresetOpt,
        kVoxelOpt,
        {"max-hypotheses", "K", "hypotheses returned at most, 1..100 (default: the preset's)"},
        {"min-confidence", "C", "hypotheses less probable than C in [0,1] are not returned"},
        {"seed", "N", "seed of the random stages (default 42)"},
        kUnitsOpt,
        {"timeout", "S", "deadline of the call [s] (default 120)"},
        {"estimator", "NAME", "ransac, fgr or clique (default: the preset's)"},
        kGridOpt,
        {"gravity", "GX,GY,GZ", "the sub-map's gravity in its own frame (4-DoF search)"},
        {"prior", "X,Y,Z,R", "approximate position in the map file's frame and radius R [m]"},
        {"png", "FILE", "a top-down picture of the hypotheses on the fused map"},
        kJsonOpt}},
      {"health", "exits 0 when the server is SERVING", "", "mapalign-client health", {}},
      {"bench",
       "N alignments from C threads: latency and throughput",
       "Prints one JSON object: round trip, server-side pipeline time, receive and queue time\n"
       "(percentiles, ms) and throughput.",
       "mapalign-client bench --map-id site --submap scan.pcd --repeat 20 --concurrency 2",
       {kIdOpt,
        {"submap", "FILE", "the sub-map (required)"},
        {"repeat", "N", "alignments (default 10)"},
        {"concurrency", "C", "threads calling at once, 1..256 (default 1)"},
        kPresetOpt,
        kVoxelOpt,
        kGridOpt,
        kUnitsOpt}},
      {"localize",
       "replays a simulated run scan by scan in a Localize session",
       "Replays a `mapalign simulate` run; prints each T_map_odom update as it arrives and, per\n"
       "update, its error against the manifest's ground truth; --png draws the last update's\n"
       "hypotheses as `align --png` does.",
       "mapalign-client localize --map-id site --run runs/site-1/manifest.json --json",
       {kIdOpt,
        {"run", "MANIFEST", "the run's manifest.json (required)"},
        {"max-scans", "N", "scans sent (default: all)"},
        kPresetOpt,
        kVoxelOpt,
        {"max-submap-points", "N",
         "the server thins each sub-map to N points (default 0: its cap)"},
        kGridOpt,
        {"png", "FILE", "a top-down picture of the last update's hypotheses"},
        kJsonOpt}}};
  for (tools::CommandSpec& c : FusionCommandSpecs()) t.commands.push_back(std::move(c));
  return t;
}

// Exit code of a status: input the user can fix (2) vs the server or the network (3).
int Fail(const absl::Status& s, bool from_server) {
  // The server's ErrorInfo reason (and metadata, RetryInfo delay) after the code, for scripts.
  const std::string details = wire::DetailsText(s);
  std::cerr << "mapalign-client: " << (from_server ? "server: " : "") << s.message() << " ["
            << absl::StatusCodeToString(s.code()) << (details.empty() ? "" : " ") << details
            << "]\n";
  if (!from_server) return kExitBadInput;
  switch (s.code()) {
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kNotFound:
    case absl::StatusCode::kAlreadyExists:
    case absl::StatusCode::kOutOfRange:
    case absl::StatusCode::kUnauthenticated:
    case absl::StatusCode::kPermissionDenied:
      return kExitBadInput;
    default:
      return kExitServer;
  }
}

const char* StateName(v1::MapState s) {
  switch (s) {
    case v1::MAP_STATE_LOADING:
      return "LOADING";
    case v1::MAP_STATE_READY:
      return "READY";
    case v1::MAP_STATE_FAILED:
      return "FAILED";
    default:
      return "UNSPECIFIED";
  }
}

nlohmann::json MapJson(const v1::MapInfo& m) {
  return {{"map_id", m.map_id()},
          {"state", StateName(m.state())},
          {"progress", m.progress()},
          {"error", m.error()},
          {"source", m.source()},
          {"from_cache", m.from_cache()},
          {"cache_path", m.cache_path()},
          {"preset", m.preset()},
          {"voxel_size", m.voxel_size()},
          {"input_points", m.input_points()},
          {"voxel_points", m.voxel_points()},
          {"descriptors", m.descriptors()},
          {"build_ms", m.build_ms()},
          {"load_ms", m.load_ms()}};
}

void PrintMap(const v1::MapInfo& m) {
  std::printf("%-20s %-8s %5.0f%%  %9llu points  %s%s%s\n", m.map_id().c_str(),
              StateName(m.state()), 100.0 * m.progress(),
              static_cast<unsigned long long>(m.input_points()), m.source().c_str(),
              m.from_cache() ? "  (from cache)" : "",
              m.error().empty() ? "" : ("  error: " + m.error()).c_str());
}

std::string RequireId(const tools::Args& a, absl::Status* s) {
  auto id = a.Get("map-id");
  if (!id) *s = absl::InvalidArgumentError("--map-id is required");
  return id.value_or("");
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * (v.size() - 1) + 0.5)];
}

nlohmann::json Summary(const std::vector<double>& v) {
  return {{"p50", Percentile(v, 0.5)},
          {"p90", Percentile(v, 0.9)},
          {"max", Percentile(v, 1.0)},
          {"min", Percentile(v, 0.0)}};
}

// Latency of the service on one sub-map: what a robot sees (round trip) against what the pipeline
// costs on the server (the same Align the offline tool runs), the rest being transfer and queueing.
int Bench(RobotClient& client, const std::string& id, const tools::Args& a,
          const LoadOptions& load) {
  if (!a.Has("submap")) return Fail(absl::InvalidArgumentError("--submap is required"), false);
  auto repeat = a.GetInt("repeat", 10);
  auto conc = a.GetInt("concurrency", 1);
  auto voxel = a.GetDouble("voxel-size", 0.0);
  for (const absl::Status& st : {repeat.status(), conc.status(), voxel.status()}) {
    if (!st.ok()) return Fail(st, false);
  }
  if (*repeat < 1 || *repeat > 100000 || *conc < 1 || *conc > 256) {
    return Fail(absl::InvalidArgumentError("--repeat must be >= 1, --concurrency 1..256"), false);
  }
  auto sub = LoadCloud(*a.Get("submap"), load);
  if (!sub.ok()) return Fail(sub.status(), false);
  AlignCall call;
  call.preset = a.Get("preset").value_or("");
  call.voxel_size = *voxel;
  call.grid_mode = a.Get("grid").value_or("");
  if (absl::Status s = ValidateCall(call); !s.ok()) {
    return Fail(absl::InvalidArgumentError(absl::StrCat("--", s.message())), false);
  }
  std::mutex mu;
  std::vector<double> round_trip, pipeline, receive, queue;
  absl::Status first_error;
  int errors = 0;
  std::atomic<long long> next{0};
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::thread> threads;
  for (long long t = 0; t < *conc; ++t) {
    threads.emplace_back([&] {
      while (next.fetch_add(1) < *repeat) {
        auto r = client.Align(id, *sub->cloud, call);
        std::lock_guard<std::mutex> lock(mu);
        if (!r.ok()) {
          if (errors++ == 0) first_error = r.status();
          continue;
        }
        round_trip.push_back(r->round_trip_ms);
        pipeline.push_back(r->timings_ms.total);
        receive.push_back(r->receive_ms);
        queue.push_back(r->queue_ms);
      }
    });
  }
  for (auto& t : threads) t.join();
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (round_trip.empty()) return Fail(first_error, true);
  std::vector<double> overhead;
  for (std::size_t i = 0; i < round_trip.size(); ++i)
    overhead.push_back(round_trip[i] - pipeline[i]);
  nlohmann::json j = {{"map_id", id},
                      {"submap_points", sub->cloud->size()},
                      {"requests", *repeat},
                      {"concurrency", *conc},
                      {"errors", errors},
                      {"throughput_per_s", round_trip.size() / wall_s},
                      {"round_trip_ms", Summary(round_trip)},
                      {"server_pipeline_ms", Summary(pipeline)},
                      {"service_overhead_ms", Summary(overhead)},
                      {"receive_ms", Summary(receive)},
                      {"queue_ms", Summary(queue)}};
  if (errors > 0) j["first_error"] = std::string(first_error.message());
  std::cout << j.dump() << "\n";
  return kExitOk;
}

int WritePlacementsPng(RobotClient& client, const std::string& id, const Cloud& sub,
                       const AlignResult& r, const std::string& path, bool quiet);

// The scans of `scans` up to seq `last` in their odometry frame (what a Localize update aligned,
// before the server's cap on sub-map points), every n-th point so that at most max_points remain.
CloudPtr OdometryCloud(const std::vector<LocalizeScan>& scans, std::uint64_t last,
                       std::size_t max_points) {
  std::size_t total = 0;
  for (const auto& s : scans) {
    if (s.seq <= last) total += s.points.size();
  }
  const std::size_t step = std::max<std::size_t>(1, (total + max_points - 1) / max_points);
  auto out = std::make_shared<Cloud>();
  std::size_t i = 0;
  for (const auto& s : scans) {
    if (s.seq > last) continue;
    const Eigen::Isometry3f T = s.T_odom_scan.cast<float>();
    for (const Eigen::Vector3f& p : s.points) {
      if (i++ % step != 0 || !p.allFinite()) continue;
      const Eigen::Vector3f q = T * p;
      out->push_back(PointT(q.x(), q.y(), q.z()));
    }
  }
  return out;
}

// The first `n` scans of `run` (its manifest in `folder`), as a Localize session sends them.
// A bad file is bad input, found before the session starts.
absl::StatusOr<std::vector<LocalizeScan>> ReadRunScans(const tools::RunManifest& run,
                                                       const std::filesystem::path& folder,
                                                       std::size_t n) {
  std::vector<LocalizeScan> scans;
  for (std::size_t i = 0; i < n; ++i) {
    auto cloud = LoadCloud((folder / run.scans[i].file).string());
    if (!cloud.ok()) return cloud.status();
    if (cloud->offset.norm() > 0) {
      return absl::InvalidArgumentError("a scan far from its sensor origin (recentred)");
    }
    LocalizeScan s;
    s.seq = i;
    s.stamp = static_cast<double>(i);
    s.T_odom_scan = run.scans[i].T_odom_scan;
    s.points = ToPoints(*cloud->cloud);
    scans.push_back(std::move(s));
  }
  return scans;
}

// Prints one Localize update (JSON line or text) with the error `e` of its best hypothesis
// against the ground truth (none: no confident answer yet).
void PrintUpdate(const LocalizeUpdate& u, const std::optional<PoseError>& e, bool json) {
  if (json) {
    nlohmann::json hyps = nlohmann::json::array();
    for (const auto& h : u.hypotheses) {
      hyps.push_back(tools::HypothesisToJson(h, "T_map_odom", h.T_map_submap));
    }
    nlohmann::json j = {{"seq", u.seq},
                        {"scans", u.scans},
                        {"submap_points", u.submap_points},
                        {"align_ms", u.timings_ms.total},
                        {"hypotheses", hyps}};
    if (e)
      j["error"] = {{"translation_m", e->translation},
                    {"rotation_deg", e->rotation * 180.0 / M_PI}};
    std::cout << j.dump() << std::endl;
    return;
  }
  // seq is the last scan in the aligned sub-map; `scans` counts what had arrived by then.
  if (e) {
    std::printf(
        "sub-map of scans 0-%llu (%zu points; %zu received): best probability %.3f, e_t "
        "%.2f m, e_r %.2f deg\n",
        static_cast<unsigned long long>(u.seq), u.submap_points, u.scans,
        u.hypotheses[0].confidence, e->translation, e->rotation * 180.0 / M_PI);
    for (std::size_t i = 0; i < u.hypotheses.size(); ++i) {
      std::fputs(
          tools::HypothesisText(i + 1, u.hypotheses[i], u.hypotheses[i].T_map_submap).c_str(),
          stdout);
    }
  } else {
    std::printf(
        "sub-map of scans 0-%llu (%zu points; %zu received): no confident answer "
        "yet\n",
        static_cast<unsigned long long>(u.seq), u.submap_points, u.scans);
  }
  std::fflush(stdout);
}

// Replays a run manifest's scans in one Localize session.
int Localize(RobotClient& client, const std::string& id, const tools::Args& a) {
  if (!a.Has("run")) return Fail(absl::InvalidArgumentError("--run is required"), false);
  auto run = tools::ReadManifest(*a.Get("run"));
  if (!run.ok()) return Fail(run.status(), false);
  auto max_scans = a.GetInt("max-scans", static_cast<long long>(run->scans.size()));
  auto voxel = a.GetDouble("voxel-size", 0.0);
  auto max_points = a.GetInt("max-submap-points", 0);
  for (const absl::Status& st : {max_scans.status(), voxel.status(), max_points.status()}) {
    if (!st.ok()) return Fail(st, false);
  }
  if (*max_scans < 1 || *max_points < 0) {
    return Fail(absl::InvalidArgumentError("--max-scans must be >= 1, --max-submap-points >= 0"),
                false);
  }
  auto scans = ReadRunScans(*run, std::filesystem::path(*a.Get("run")).parent_path(),
                            std::min<std::size_t>(run->scans.size(), *max_scans));
  if (!scans.ok()) return Fail(scans.status(), false);
  // Ground truth in the map file's frame (the frame the server answers in).
  const Eigen::Isometry3d truth = Eigen::Translation3d(run->map_offset) * run->T_map_odom;
  LocalizeCall call;
  call.align.preset = a.Get("preset").value_or("");
  call.align.voxel_size = *voxel;
  call.align.grid_mode = a.Get("grid").value_or("");
  if (absl::Status s = ValidateCall(call.align); !s.ok()) {
    return Fail(absl::InvalidArgumentError(absl::StrCat("--", s.message())), false);
  }
  call.max_submap_points = static_cast<std::size_t>(*max_points);
  const bool json = a.Has("json");
  std::size_t next = 0;
  std::optional<PoseError> last_error;
  std::optional<LocalizeUpdate> last_update;
  const absl::Status s = client.Localize(
      id,
      [&]() -> std::optional<LocalizeScan> {
        if (next >= scans->size()) return std::nullopt;
        return (*scans)[next++];
      },
      [&](const LocalizeUpdate& u) {
        last_error.reset();
        if (!u.hypotheses.empty()) {
          last_error = ComputePoseError(u.hypotheses[0].T_map_submap, truth);
        }
        last_update = u;
        PrintUpdate(u, last_error, json);
      },
      call);
  if (!s.ok()) return Fail(s, true);
  if (!json) {
    if (last_error) {
      const bool ok = IsSuccess(*last_error, 3.0, 5.0 * M_PI / 180.0);
      std::printf("final: e_t %.2f m, e_r %.2f deg -> %s\n", last_error->translation,
                  last_error->rotation * 180.0 / M_PI, ok ? "SUCCESS (3 m / 5 deg)" : "FAILURE");
    } else {
      std::printf("final: no confident answer\n");
    }
  }
  if (auto png = a.Get("png")) {
    // The last update's hypotheses (T_map_odom) with the sub-map it aligned, in the odometry frame.
    AlignResult r;
    if (last_update) r.hypotheses = last_update->hypotheses;
    const CloudPtr sub = OdometryCloud(*scans, last_update ? last_update->seq : 0, 500000);
    return WritePlacementsPng(client, id, *sub, r, *png, json);
  }
  return kExitOk;
}

// Writes `path`: the fused map around the hypotheses of `r` seen from above, with `sub` (the
// recentred sub-map that was sent) at each hypothesis; the map comes from the server (GetOctoMap
// of that region), so the robot needs no copy of it. The exit code.
int WritePlacementsPng(RobotClient& client, const std::string& id, const Cloud& sub,
                       const AlignResult& r, const std::string& path, bool quiet) {
  if (r.hypotheses.empty()) {
    std::fprintf(stderr, "--png: no hypothesis to draw, %s not written\n", path.c_str());
    return kExitOk;
  }
  auto info = client.GetMapInfo(id);
  if (!info.ok()) return Fail(info.status(), true);
  // Hypotheses are in the map file's frame, the fused map in the recentred one.
  const Eigen::Translation3d to_fused(-info->offset_x(), -info->offset_y(), -info->offset_z());
  pcl::PointXYZ lo, hi;
  pcl::getMinMax3D(sub, lo, hi);
  std::vector<Eigen::Isometry3d> poses;
  Eigen::AlignedBox3d box;
  for (const auto& h : r.hypotheses) {
    poses.push_back(to_fused * h.T_map_submap);
    for (int c = 0; c < 8; ++c) {
      const Eigen::Vector3d corner((c & 1) ? hi.x : lo.x, (c & 2) ? hi.y : lo.y,
                                   (c & 4) ? hi.z : lo.z);
      box.extend(poses.back() * corner);
    }
  }
  // Some of the map beside the placements, and every height (a roof above, a pit below).
  const double margin = 10.0 + 0.25 * box.sizes().head<2>().maxCoeff();  // [m]
  box.min() -= Eigen::Vector3d(margin, margin, 200.0);
  box.max() += Eigen::Vector3d(margin, margin, 200.0);
  OctoMapCall call;
  call.bbox = box;
  auto reply = client.GetOctoMap(id, call);
  if (!reply.ok()) return Fail(reply.status(), true);
  auto map = OccupiedVoxelCentres(reply->bt);
  if (!map.ok()) return Fail(map.status(), true);
  if (map->empty()) {
    return Fail(absl::FailedPreconditionError(
                    "--png: the fused map has no occupied voxel around the hypotheses"),
                true);
  }
  auto image = RenderPlacements(*map, sub, poses);
  if (!image.ok()) return Fail(image.status(), false);
  auto bytes = EncodePng(*image);
  if (!bytes.ok()) return Fail(bytes.status(), false);
  if (absl::Status s = WriteFileAtomically(path, *bytes); !s.ok()) return Fail(s, false);
  if (!quiet) {
    std::printf(
        "picture: %s (%d x %d pixels; the fused map in grey, %zu voxels at %.2f m, the sub-map at "
        "#1 red, #2 cyan, #3 yellow, #4 green, #5 magenta)\n",
        path.c_str(), image->width, image->height, map->size(), reply->header.resolution());
  }
  return kExitOk;
}

// `maps`: every map on the server, as a table or JSON.
int Maps(RobotClient& client, const tools::Args& a) {
  auto maps = client.ListMaps();
  if (!maps.ok()) return Fail(maps.status(), true);
  if (a.Has("json")) {
    nlohmann::json j = nlohmann::json::array();
    for (const auto& m : *maps) j.push_back(MapJson(m));
    std::cout << j.dump() << "\n";
  } else {
    if (maps->empty()) std::printf("no maps\n");
    for (const auto& m : *maps) PrintMap(m);
  }
  return kExitOk;
}

// `info`, `load` and `upload` of map `id`, with `--wait` for READY; prints the map's state.
int MapCommand(RobotClient& client, const std::string& cmd, const std::string& id,
               const tools::Args& a, const LoadOptions& load) {
  // --wait's bound, checked before anything is sent.
  auto wait_s = a.GetDouble("wait-timeout", 600.0);
  if (!wait_s.ok()) return Fail(wait_s.status(), false);
  if (!(*wait_s > 0)) return Fail(absl::InvalidArgumentError("--wait-timeout must be > 0"), false);
  absl::StatusOr<v1::MapInfo> info = absl::UnknownError("unset");
  if (cmd == "info") {
    info = client.GetMapInfo(id);
  } else if (cmd == "load") {
    if (!a.Has("path")) return Fail(absl::InvalidArgumentError("--path is required"), false);
    info = client.LoadMap(id, *a.Get("path"));
  } else {
    if (!a.Has("map")) return Fail(absl::InvalidArgumentError("--map is required"), false);
    auto map = LoadCloud(*a.Get("map"), load);
    if (!map.ok()) return Fail(map.status(), false);
    tools::Progress sending("uploading " + id, static_cast<double>(map->cloud->size()), "points",
                            !a.Has("quiet"));
    info = client.UploadMap(id, *map->cloud, [&sending](std::size_t sent) {
      sending.Update(static_cast<double>(sent));
    });
  }
  if (!info.ok()) return Fail(info.status(), true);
  if (a.Has("wait")) {
    tools::Progress indexing("map " + id + ":", 1.0, "", !a.Has("quiet"));
    info = client.WaitForMap(
        id, std::chrono::milliseconds(static_cast<long long>(*wait_s * 1000.0)),
        [&indexing](const v1::MapInfo& m) { indexing.Update(m.progress(), "loading"); });
    if (!info.ok()) {
      indexing.Update(0.0, "stopped");
    } else if (info->state() == v1::MAP_STATE_READY) {
      indexing.Update(1.0, "ready");
    } else {
      indexing.Update(info->progress(), "failed");
    }
    indexing.Finish();
    if (!info.ok()) return Fail(info.status(), true);
  }
  if (a.Has("json")) {
    std::cout << MapJson(*info).dump() << "\n";
  } else {
    PrintMap(*info);
  }
  if (a.Has("wait") && info->state() == v1::MAP_STATE_FAILED) return kExitServer;
  return kExitOk;
}

// The call `align`'s flags ask for. INVALID_ARGUMENT naming the flag for a bad value.
absl::StatusOr<AlignCall> AlignCallFrom(const tools::Args& a) {
  AlignCall call;
  call.preset = a.Get("preset").value_or("");
  auto voxel = a.GetDouble("voxel-size", 0.0);
  auto k = a.GetInt("max-hypotheses", 0);
  auto seed = a.GetInt("seed", 42);
  for (const absl::Status& st : {voxel.status(), k.status(), seed.status()}) {
    if (!st.ok()) return st;
  }
  if (a.Has("voxel-size") && !(*voxel > 0)) {
    return absl::InvalidArgumentError("--voxel-size must be > 0");
  }
  if (a.Has("max-hypotheses") && (*k < 1 || *k > 100)) {
    return absl::InvalidArgumentError("--max-hypotheses must be 1..100");
  }
  if (*seed < 0) return absl::InvalidArgumentError("--seed must be >= 0");
  call.voxel_size = *voxel;
  call.max_hypotheses = static_cast<int>(*k);
  call.seed = static_cast<std::uint64_t>(*seed);
  if (a.Has("min-confidence")) {
    auto c = a.GetDouble("min-confidence", 0.3);
    if (!c.ok()) return c.status();
    if (*c < 0 || *c > 1) {
      return absl::InvalidArgumentError("--min-confidence must be in [0,1]");
    }
    call.min_confidence = *c;
  }
  call.estimator = a.Get("estimator").value_or("");
  if (!call.estimator.empty() && call.estimator != "ransac" && call.estimator != "fgr" &&
      call.estimator != "clique") {
    return absl::InvalidArgumentError("--estimator: expected ransac, fgr or clique");
  }
  if (a.Has("gravity")) {
    auto g = a.GetNumbers("gravity", 3);
    if (!g.ok()) return g.status();
    call.gravity = Eigen::Vector3d((*g)[0], (*g)[1], (*g)[2]);
  }
  if (a.Has("prior")) {
    auto p = a.GetNumbers("prior", 4);
    if (!p.ok()) return p.status();
    PositionPrior prior;
    prior.position = Eigen::Vector3d((*p)[0], (*p)[1], (*p)[2]);
    prior.radius = (*p)[3];
    call.prior = prior;
  }
  // The one check of gravity and prior (core/types), here so that bad flags are bad input (2).
  if (absl::Status s = ValidateAlignRequest(AlignRequestOf(call)); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--gravity / --prior: ", s.message()));
  }
  call.grid_mode = a.Get("grid").value_or("");
  if (absl::Status s = ValidateCall(call); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--", s.message()));
  }
  return call;
}

// `align`: registers --submap into map `id` on the server and prints the hypotheses.
int AlignCommand(RobotClient& client, const std::string& id, const tools::Args& a,
                 const LoadOptions& load) {
  if (!a.Has("submap")) return Fail(absl::InvalidArgumentError("--submap is required"), false);
  auto call = AlignCallFrom(a);
  if (!call.ok()) return Fail(call.status(), false);
  // Read locally first so that a bad file is bad input (2), never a server error.
  auto sub = LoadCloud(*a.Get("submap"), load);
  if (!sub.ok()) return Fail(sub.status(), false);
  auto reply = client.Align(id, *sub->cloud, *call);
  if (!reply.ok()) return Fail(reply.status(), true);
  // The core result, for the printers the offline tool shares.
  AlignResult r;
  r.hypotheses = reply->hypotheses;
  r.timings_ms = reply->timings_ms;
  r.diagnostics = wire::DiagnosticsFromProto(reply->diagnostics);
  if (a.Has("json")) {
    std::cout << tools::ResultToJson(r, reply->preset, Eigen::Vector3d::Zero(), sub->offset).dump()
              << "\n";
    if (auto png = a.Get("png")) return WritePlacementsPng(client, id, *sub->cloud, r, *png, true);
    return kExitOk;
  }
  std::printf("map %s, preset %s, request %s: %zu hypotheses (%zu correspondences)\n",
              reply->map_id.c_str(), reply->preset.c_str(), reply->request_id.c_str(),
              r.hypotheses.size(), r.diagnostics.correspondences);
  for (std::size_t i = 0; i < r.hypotheses.size(); ++i) {
    const auto& h = r.hypotheses[i];
    const Eigen::Isometry3d T =
        tools::ToFileFrame(h.T_map_submap, Eigen::Vector3d::Zero(), sub->offset);
    std::fputs(tools::HypothesisText(i + 1, h, T).c_str(), stdout);
  }
  if (r.hypotheses.empty()) std::printf("no confident answer\n");
  std::printf("time [ms]: align %.1f on the server, queue %.1f, receive %.1f, round trip %.1f\n",
              r.timings_ms.total, reply->queue_ms, reply->receive_ms, reply->round_trip_ms);
  if (auto png = a.Get("png")) return WritePlacementsPng(client, id, *sub->cloud, r, *png, false);
  return kExitOk;
}

// Runs command `cmd` with its options `a` against `server`; the exit code.
int Run(const std::string& server, const RobotClientOptions& connection, const std::string& cmd,
        const tools::Args& a) {
  auto load = tools::LoadOptionsFrom(a);
  if (!load.ok()) return Fail(load.status(), false);
  RobotClientOptions copts = connection;
  if (cmd == "align") {
    auto t = a.GetDouble("timeout", 120.0);
    if (!t.ok()) return Fail(t.status(), false);
    if (!(*t > 0)) return Fail(absl::InvalidArgumentError("--timeout must be > 0"), false);
    copts.timeout = std::chrono::milliseconds(static_cast<long long>(*t * 1000));
  }
  auto created = RobotClient::Create(server, copts);
  if (!created.ok()) return Fail(created.status(), false);
  RobotClient& client = **created;
  if (cmd == "health") {
    auto serving = client.IsServing();
    if (!serving.ok()) return Fail(serving.status(), true);
    std::printf("%s\n", *serving ? "SERVING" : "NOT_SERVING");
    return *serving ? kExitOk : kExitServer;
  }
  if (cmd == "maps") return Maps(client, a);
  absl::Status s;
  const std::string id = RequireId(a, &s);
  if (!s.ok()) return Fail(s, false);
  if (cmd == "info" || cmd == "load" || cmd == "upload")
    return MapCommand(client, cmd, id, a, *load);
  if (cmd == "bench") return Bench(client, id, a, *load);
  if (cmd == "localize") return Localize(client, id, a);
  if (IsFusionCommand(cmd)) return RunFusionCommand(client, cmd, id, a, Fail);
  return AlignCommand(client, id, a, *load);
}

// The server and the connection options from the common flags and the environment; the
// command line overrides MAPALIGN_SERVER and MAPALIGN_TOKEN_FILE. INVALID_ARGUMENT for a bad value.
absl::Status ConnectionFrom(const tools::Args& c, std::string* server,
                            RobotClientOptions* connection) {
  *server =
      c.Get("server").value_or(tools::EnvValue("MAPALIGN_SERVER").value_or("127.0.0.1:50051"));
  connection->ca = c.Get("ca").value_or("");
  connection->cert = c.Get("cert").value_or("");
  connection->key = c.Get("key").value_or("");
  connection->token = c.Get("token").value_or("");
  connection->tls = c.Has("tls");
  connection->channel.lb_policy = c.Get("lb-policy").value_or(connection->channel.lb_policy);
  if (const std::string& lb = connection->channel.lb_policy;
      !lb.empty() && lb != "round_robin" && lb != "pick_first") {
    return absl::InvalidArgumentError(
        absl::StrCat("--lb-policy: expected round_robin or pick_first, got '", lb, "'"));
  }
  if (auto keepalive = c.Get("keepalive-time-s")) {
    double s = 0;
    if (!absl::SimpleAtod(*keepalive, &s) || !(s >= 0) || s > 86400) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--keepalive-time-s: expected seconds in [0, 86400], got '", *keepalive, "'"));
    }
    connection->channel.keepalive_time =
        std::chrono::milliseconds(static_cast<long long>(s * 1000));
  }
  std::string token_file = c.Get("token-file").value_or("");
  if (token_file.empty() && connection->token.empty()) {
    token_file = tools::EnvValue("MAPALIGN_TOKEN_FILE").value_or("");
  }
  if (!token_file.empty()) {
    if (!connection->token.empty()) {
      return absl::InvalidArgumentError("give --token or --token-file, not both");
    }
    auto token = net::ReadTokenFile(token_file);
    if (!token.ok()) return token.status();
    connection->token = std::move(*token);
  }
  return absl::OkStatus();
}

int Main(int argc, char** argv) {
  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
  auto line =
      tools::ParseCommandLine(ClientSpec(), mapalign::VersionLine("mapalign-client"), argc, argv);
  if (!line.ok()) return Fail(line.status(), false);
  if (!line->output.empty()) {
    std::cout << line->output;
    return kExitOk;
  }
  std::string server;
  RobotClientOptions connection;
  if (absl::Status s = ConnectionFrom(line->common, &server, &connection); !s.ok()) {
    return Fail(s, false);
  }
  return Run(server, connection, line->command, line->args);
}

}  // namespace
}  // namespace mapalign::client

int main(int argc, char** argv) {
  try {
    return mapalign::client::Main(argc, argv);
  } catch (const std::exception& e) {
    std::cerr << "mapalign-client: internal error: " << e.what() << "\n";
    return 1;
  }
}
