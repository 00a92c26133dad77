// mapalign against Open3D and PCL global registration on the shared pairs and a synthetic
// cross-modal suite, in one run. Prints a table (and writes JSON or markdown with --out FILE).
//
//   mapalign_peer_bench [--data DIR] [--synthetic N] [--only SUBSTRING] [--no-peers]
//                       [--repeat N] [--out FILE.json|FILE.md]
//
// --repeat N runs every method N times on each pair, the methods interleaved (mapalign, then the
// peers, N rounds), and reports the run of median time: the host's speed drifts by up to 1.4x
// between runs, and a ratio of medians of interleaved runs is what can be compared across runs.
// The JSON output also holds every run ("runs": pair, method, round, times, errors, success), the
// pairs, and "meta": the build's commit, the date (UTC), the machine (nproc, CPU model, RAM) and
// the load average at the start and end; scripts/bench_table.py renders docs/benchmarks.md's
// tables from it.
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "bench/cloud_points.h"
#include "bench/peers.h"
#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/map_index.h"
#include "core/pipeline/presets.h"
#include "core/sim/scene.h"
#include "core/util/version.h"
#include "tools/common/result_json.h"

#ifndef MAPALIGN_DATA_DIR
#define MAPALIGN_DATA_DIR "../shared/data"
#endif

namespace mapalign::bench {
namespace {

using Clock = std::chrono::steady_clock;
constexpr double kDeg = M_PI / 180.0;

double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

struct Pair {
  std::string name;
  CloudPtr map;
  CloudPtr submap;
  Eigen::Isometry3d T_map_submap = Eigen::Isometry3d::Identity();  ///< ground truth
  double voxel = 0.25;
  double max_t = 1.0;      ///< success thresholds [m]
  double max_r = 5.0;      ///< [deg]
  bool synthetic = false;  ///< also scored at the paper's 3 m / 5 deg
};

struct Row {
  std::string pair;
  std::string method;
  bool returned = false;  ///< a transform came back (mapalign: at least one hypothesis)
  bool success = false;
  std::string paper_success;  ///< synthetic pairs: "y"/"n" at 3 m / 5 deg; else empty
  double e_t = NAN;
  double e_r_deg = NAN;
  double time_ms = 0.0;         ///< mapalign: Align only (map side precomputed); peers: total
  double included_ms = 0.0;     ///< mapalign: MapIndex::Build + Align; peers: total
  double without_map_ms = 0.0;  ///< mapalign: Align; peers: total minus the map's preprocessing
  std::string stages;           ///< per-stage breakdown
  std::string note;
  StageTimings align_timings;
  StageTimings build_timings;
  int round = 0;  ///< which interleaved round (0-based) this run was
  // Peers: the parts of time_ms (see PeerResult), the voxel of their features and, for the tuned
  // peer, the sub-map spacing it measured.
  double peer_preprocessing_ms = 0.0;
  double peer_source_preprocessing_ms = 0.0;
  double peer_registration_ms = 0.0;
  double peer_refinement_ms = 0.0;
  double feature_voxel = 0.0;
  double spacing = 0.0;
  std::size_t source_points = 0;
  std::size_t target_points = 0;
  double fitness = NAN;
};

std::optional<Eigen::Isometry3d> ReadTransform(const std::string& path) {
  std::ifstream in(path);
  if (!in) return std::nullopt;
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      if (!(in >> M(r, c))) return std::nullopt;
    }
  }
  Eigen::Isometry3d T;
  T.matrix() = M;
  return T;
}

CloudPtr Load(const std::string& path, std::string* error) {
  auto loaded = LoadCloud(path);
  if (!loaded.ok()) {
    *error = std::string(loaded.status().message());
    return nullptr;
  }
  if (!loaded->offset.isZero()) {
    *error = path + " was recentred; the ground truth would not apply";
    return nullptr;
  }
  return loaded->cloud;
}

// One shared pair; returns nullopt (and says why) when its files are missing.
std::optional<Pair> LoadShared(const std::string& dir, const std::string& name,
                               const std::string& map_file, const std::string& sub_file,
                               const std::string& gt_file, double voxel, double max_t,
                               double max_r) {
  Pair p;
  p.name = name;
  p.voxel = voxel;
  p.max_t = max_t;
  p.max_r = max_r;
  std::string error;
  p.map = Load(dir + "/" + map_file, &error);
  if (p.map) p.submap = Load(dir + "/" + sub_file, &error);
  const auto gt = ReadTransform(dir + "/" + gt_file);
  if (!gt) error = "cannot read " + dir + "/" + gt_file;
  if (!p.map || !p.submap || !gt) {
    std::fprintf(stderr, "SKIPPING pair %s: %s\n", name.c_str(), error.c_str());
    return std::nullopt;
  }
  p.T_map_submap = *gt;
  return p;
}

// A synthetic cross-modal pair: dense, noisier aerial-like map; sparser, local ground sub-map
// under a random SE(3).
std::optional<Pair> MakeSynthetic(int seed) {
  CrossModalPairParams params;
  params.seed = static_cast<std::uint64_t>(seed);
  params.crop_centre =
      RandomTransform(static_cast<std::uint64_t>(seed) + 300, 8.0).translation().head<2>();
  auto pair = MakeCrossModalPair(params);
  if (!pair.ok()) {
    std::fprintf(stderr, "SKIPPING synthetic seed %d: scene generation failed\n", seed);
    return std::nullopt;
  }
  Pair p;
  p.name = "synthetic-" + std::to_string(seed);
  p.voxel = 0.25;
  p.max_t = 1.0;
  p.max_r = 5.0;
  p.synthetic = true;
  p.map = pair->map;
  p.submap = pair->submap;
  p.T_map_submap = pair->T_map_submap;
  return p;
}

void Score(const Pair& pair, const Eigen::Isometry3d& T, Row& row) {
  const PoseError e = ComputePoseError(T, pair.T_map_submap);
  row.e_t = e.translation;
  row.e_r_deg = e.rotation / kDeg;
  row.success = IsSuccess(e, pair.max_t, pair.max_r * kDeg);
  if (pair.synthetic) row.paper_success = IsSuccess(e, 3.0, 5.0 * kDeg) ? "y" : "n";
}

std::string StageText(const StageTimings& t) {
  char buf[160];
  std::snprintf(
      buf, sizeof(buf), "pre %.0f / kp %.0f / desc %.0f / match %.0f / est %.0f / ref %.0f",
      t.preprocessing, t.keypoints, t.descriptors, t.matching, t.estimation, t.refinement);
  return buf;
}

// mapalign with `preset`: the map side built once (timed apart), then Align.
Row RunMapalign(const Pair& pair, const std::string& preset) {
  Row row;
  row.pair = pair.name;
  row.method = "mapalign/" + preset;
  PresetOverrides ov;
  ov.voxel_size = pair.voxel;
  ov.seed = 42;
  auto options = MakePreset(preset, ov);
  if (!options.ok()) {
    row.note = std::string(options.status().message());
    return row;
  }
  const auto t0 = Clock::now();
  auto index = MapIndex::Build(*pair.map, *options);
  const double build_ms = MsSince(t0);
  if (!index.ok()) {
    row.note = "build: " + std::string(index.status().message());
    return row;
  }
  row.build_timings = index->info().build_timings;
  const auto t1 = Clock::now();
  auto result = Align(*index, *pair.submap, *options);
  const double align_ms = MsSince(t1);
  row.time_ms = align_ms;
  row.included_ms = build_ms + align_ms;
  row.without_map_ms = align_ms;
  if (!result.ok()) {
    row.note = "align: " + std::string(result.status().message());
    return row;
  }
  row.align_timings = result->timings_ms;
  row.stages = StageText(result->timings_ms) + " (map side " +
               std::to_string(static_cast<int>(build_ms)) + ")";
  if (result->hypotheses.empty()) {
    if (pair.synthetic) row.paper_success = "n";
    row.note = "no confident hypothesis";
    return row;
  }
  row.returned = true;
  Score(pair, result->hypotheses.front().T_map_submap, row);
  char buf[64];
  std::snprintf(buf, sizeof(buf), "conf %.2f, %zu hyp", result->hypotheses.front().confidence,
                result->hypotheses.size());
  row.note = buf;
  return row;
}

Row FromPeer(const Pair& pair, const PeerResult& r) {
  Row row;
  row.pair = pair.name;
  row.method = r.method;
  row.time_ms = r.total_ms;
  row.included_ms = r.total_ms;
  row.without_map_ms = r.source_preprocessing_ms + r.registration_ms;
  row.peer_preprocessing_ms = r.preprocessing_ms;
  row.peer_source_preprocessing_ms = r.source_preprocessing_ms;
  row.peer_registration_ms = r.registration_ms;
  row.peer_refinement_ms = r.refinement_ms;
  row.feature_voxel = r.feature_voxel;
  row.spacing = r.spacing;
  row.source_points = r.source_points;
  row.target_points = r.target_points;
  char buf[200];
  if (r.refinement_ms > 0.0) {
    std::snprintf(buf, sizeof(buf),
                  "pre %.0f (sub-map %.0f) / reg %.0f (of it ICP %.0f) (%zu/%zu pts at %.3g m)",
                  r.preprocessing_ms, r.source_preprocessing_ms, r.registration_ms, r.refinement_ms,
                  r.source_points, r.target_points, r.feature_voxel);
  } else {
    std::snprintf(buf, sizeof(buf), "pre %.0f (sub-map %.0f) / reg %.0f (%zu/%zu pts)",
                  r.preprocessing_ms, r.source_preprocessing_ms, r.registration_ms, r.source_points,
                  r.target_points);
  }
  row.stages = buf;
  if (!r.ok) {
    row.note = r.error;
    if (pair.synthetic) row.paper_success = "n";
    return row;
  }
  row.returned = true;
  Eigen::Isometry3d T;
  T.matrix() = r.T_target_source;
  Score(pair, T, row);
  row.fitness = r.fitness;
  std::snprintf(buf, sizeof(buf), "fitness %.2f", r.fitness);
  row.note = buf;
  if (r.spacing > 0.0) {
    std::snprintf(buf, sizeof(buf), ", spacing %.3g m -> voxel %.3g m", r.spacing, r.feature_voxel);
    row.note += buf;
  }
  return row;
}

// The run of median time (time_ms) among repeats of one method on one pair; its note says how many
// repeats there were and, if they did not all agree, how many succeeded.
Row MedianRun(std::vector<Row> runs) {
  if (runs.size() == 1) return runs.front();
  int successes = 0;
  for (const Row& r : runs) successes += r.success ? 1 : 0;
  std::sort(runs.begin(), runs.end(),
            [](const Row& a, const Row& b) { return a.time_ms < b.time_ms; });
  Row out = runs[(runs.size() - 1) / 2];
  char buf[96];
  std::snprintf(buf, sizeof(buf), "; median of %zu runs (%.0f-%.0f ms)", runs.size(),
                runs.front().time_ms, runs.back().time_ms);
  out.note += buf;
  if (successes != 0 && successes != static_cast<int>(runs.size())) {
    std::snprintf(buf, sizeof(buf), "; %d/%zu runs succeeded", successes, runs.size());
    out.note += buf;
  }
  return out;
}

std::string Num(double v, int prec) {
  if (!std::isfinite(v)) return "-";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.*f", prec, v);
  return buf;
}

std::string RowsMarkdown(const std::vector<Row>& rows) {
  std::ostringstream s;
  s << "| pair | method | success | at 3 m/5 deg | e_t [m] | e_r [deg] | time [ms] | "
       "incl. map side [ms] | stages [ms] | note |\n|---|---|---|---|---|---|---|---|---|---|\n";
  for (const Row& r : rows) {
    s << "| " << r.pair << " | " << r.method << " | " << (r.success ? "y" : "n") << " | "
      << (r.paper_success.empty() ? "" : r.paper_success) << " | " << Num(r.e_t, 3) << " | "
      << Num(r.e_r_deg, 2) << " | " << Num(r.time_ms, 0) << " | " << Num(r.included_ms, 0) << " | "
      << r.stages << " | " << r.note << " |\n";
  }
  return s.str();
}

struct Ratio {
  std::string pair;
  std::string peer;
  double peer_ms = 0.0;
  double vs_precomputed = 0.0;  ///< peer time / mapalign default Align time (>1: mapalign faster)
  double vs_included = 0.0;     ///< peer time / mapalign default Build + Align time
  double peer_without_map_ms = 0.0;         ///< peer time without the map's preprocessing
  double without_map_vs_precomputed = 0.0;  ///< that / mapalign default Align time
};

std::vector<Ratio> Ratios(const std::vector<Row>& rows) {
  std::vector<Ratio> out;
  std::map<std::string, const Row*> base;
  for (const Row& r : rows) {
    if (r.method == "mapalign/default") base[r.pair] = &r;
  }
  for (const Row& r : rows) {
    if (r.method.rfind("mapalign/", 0) == 0) continue;
    auto it = base.find(r.pair);
    if (it == base.end() || it->second->time_ms <= 0) continue;
    out.push_back({r.pair, r.method, r.time_ms, r.time_ms / it->second->time_ms,
                   r.time_ms / it->second->included_ms, r.without_map_ms,
                   r.without_map_ms / it->second->time_ms});
  }
  return out;
}

std::string RatiosMarkdown(const std::vector<Ratio>& ratios) {
  std::ostringstream s;
  s << "| pair | peer | peer time [ms] | peer / mapalign (precomputed) | peer / mapalign "
       "(included) | peer w/o map preprocessing [ms] | that / mapalign (precomputed) |\n"
       "|---|---|---|---|---|---|---|\n";
  for (const Ratio& r : ratios) {
    s << "| " << r.pair << " | " << r.peer << " | " << Num(r.peer_ms, 0) << " | "
      << Num(r.vs_precomputed, 2) << "x | " << Num(r.vs_included, 2) << "x | "
      << Num(r.peer_without_map_ms, 0) << " | " << Num(r.without_map_vs_precomputed, 2) << "x |\n";
  }
  return s.str();
}

nlohmann::json Finite(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

// One run (one method, one pair, one round) with everything a table needs.
nlohmann::json RunJson(const Row& r) {
  nlohmann::json o = {{"pair", r.pair},
                      {"method", r.method},
                      {"round", r.round},
                      {"returned", r.returned},
                      {"success", r.success},
                      {"time_ms", r.time_ms},
                      {"included_ms", r.included_ms},
                      {"without_map_ms", r.without_map_ms},
                      {"e_t_m", Finite(r.e_t)},
                      {"e_r_deg", Finite(r.e_r_deg)},
                      {"note", r.note}};
  if (!r.paper_success.empty()) o["success_3m_5deg"] = r.paper_success == "y";
  if (r.method.rfind("mapalign/", 0) == 0) {
    o["align_timings_ms"] = tools::TimingsToJson(r.align_timings);
    o["build_timings_ms"] = tools::TimingsToJson(r.build_timings);
    o["build_ms"] = r.included_ms - r.time_ms;
  } else {
    o["preprocessing_ms"] = r.peer_preprocessing_ms;
    o["source_preprocessing_ms"] = r.peer_source_preprocessing_ms;
    o["registration_ms"] = r.peer_registration_ms;
    o["refinement_ms"] = r.peer_refinement_ms;
    o["feature_voxel_m"] = r.feature_voxel;
    if (r.spacing > 0.0) o["submap_spacing_m"] = r.spacing;
    o["source_points"] = r.source_points;
    o["target_points"] = r.target_points;
    o["fitness"] = Finite(r.fitness);
  }
  return o;
}

std::string ReadFirstLine(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  return line;
}

// The machine: cores, CPU model, RAM (/proc), and the load average now.
nlohmann::json MachineJson() {
  nlohmann::json m;
  m["nproc"] = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
  std::ifstream cpu("/proc/cpuinfo");
  std::string line;
  while (std::getline(cpu, line)) {
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      m["cpu_model"] = colon == std::string::npos ? line : line.substr(colon + 2);
      break;
    }
  }
  std::ifstream mem("/proc/meminfo");
  while (std::getline(mem, line)) {
    if (line.rfind("MemTotal:", 0) == 0) {
      m["ram_kib"] = std::atoll(line.c_str() + 9);
      break;
    }
  }
  return m;
}

nlohmann::json LoadAverage() {
  double l1 = 0, l5 = 0, l15 = 0;
  if (std::sscanf(ReadFirstLine("/proc/loadavg").c_str(), "%lf %lf %lf", &l1, &l5, &l15) != 3) {
    return nullptr;
  }
  return nlohmann::json::array({l1, l5, l15});
}

std::string UtcNow() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

nlohmann::json ToJson(const std::vector<Row>& rows, const std::vector<Ratio>& ratios) {
  nlohmann::json j;
  j["rows"] = nlohmann::json::array();
  for (const Row& r : rows) {
    nlohmann::json o = {{"pair", r.pair},
                        {"method", r.method},
                        {"returned", r.returned},
                        {"success", r.success},
                        {"time_ms", r.time_ms},
                        {"included_ms", r.included_ms},
                        {"without_map_ms", r.without_map_ms},
                        {"stages", r.stages},
                        {"note", r.note}};
    if (!r.paper_success.empty()) o["success_3m_5deg"] = r.paper_success == "y";
    o["e_t_m"] = std::isfinite(r.e_t) ? nlohmann::json(r.e_t) : nlohmann::json(nullptr);
    o["e_r_deg"] = std::isfinite(r.e_r_deg) ? nlohmann::json(r.e_r_deg) : nlohmann::json(nullptr);
    if (r.method.rfind("mapalign/", 0) == 0) {
      o["align_timings_ms"] = tools::TimingsToJson(r.align_timings);
      o["build_timings_ms"] = tools::TimingsToJson(r.build_timings);
    }
    j["rows"].push_back(o);
  }
  j["ratios"] = nlohmann::json::array();
  for (const Ratio& r : ratios) {
    j["ratios"].push_back(
        {{"pair", r.pair},
         {"peer", r.peer},
         {"peer_ms", r.peer_ms},
         {"peer_over_mapalign_precomputed", r.vs_precomputed},
         {"peer_over_mapalign_included", r.vs_included},
         {"peer_without_map_ms", r.peer_without_map_ms},
         {"peer_without_map_over_mapalign_precomputed", r.without_map_vs_precomputed}});
  }
  return j;
}

int Usage() {
  std::fprintf(stderr,
               "usage: mapalign_peer_bench [--data DIR] [--synthetic N] [--only SUBSTRING] "
               "[--no-peers] [--repeat N] [--out FILE.json|FILE.md]\n");
  return 2;
}

int Main(int argc, char** argv) {
  std::string data = MAPALIGN_DATA_DIR;
  std::string out;
  std::string only;
  int synthetic = 5;
  int repeat = 1;
  bool peers = true;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* { return i + 1 < argc ? argv[++i] : nullptr; };
    const char* v = nullptr;
    if (a == "--data" && (v = next())) {
      data = v;
    } else if (a == "--out" && (v = next())) {
      out = v;
    } else if (a == "--only" && (v = next())) {
      only = v;
    } else if (a == "--synthetic" && (v = next())) {
      synthetic = std::atoi(v);
    } else if (a == "--repeat" && (v = next())) {
      repeat = std::atoi(v);
      if (repeat < 1 || repeat > 50) return Usage();
    } else if (a == "--no-peers") {
      peers = false;
    } else {
      return Usage();
    }
  }

  std::vector<std::function<std::optional<Pair>()>> makers = {
      [&] {
        return LoadShared(data + "/3dmatch-redkitchen", "3dmatch-redkitchen", "cloud_bin_0.ply",
                          "cloud_bin_4.ply", "T_0_4.txt", 0.05, 0.3, 5.0);
      },
      [&]() -> std::optional<Pair> {
        auto p = LoadShared(data + "/kitti00", "kitti00", "000000.pcd", "000001.pcd", "T_0_1.txt",
                            0.5, 2.0, 5.0);
        if (!p) return p;
        // Consecutive frames are nearly aligned: rotate the sub-map so no method gets a prior.
        const Eigen::Isometry3d R = RandomTransform(2024, 0.0);
        p->submap = TransformCloud(*p->submap, R);
        p->T_map_submap = p->T_map_submap * R.inverse();
        return p;
      },
      [&] {
        return LoadShared(data + "/hdl400", "hdl400", "target.ply", "source.ply",
                          "T_target_source.txt", 0.3, 0.5, 2.0);
      },
  };
  for (int s = 1; s <= synthetic; ++s) {
    makers.push_back([s] { return MakeSynthetic(s); });
  }
  const std::vector<std::string> presets = {"default", "shot", "fpfh", "fpfh-fgr"};

  // What the JSON output records besides the results: the build, the date, the machine.
  nlohmann::json meta = {{"commit", BuildCommit()},
                         {"version", BuildVersion()},
                         {"date_utc", UtcNow()},
                         {"machine", MachineJson()},
                         {"load_average_start", LoadAverage()},
                         {"repeat", repeat},
                         {"synthetic", synthetic},
                         {"only", only},
                         {"peers", peers},
                         {"data_dir", data}};
  nlohmann::json pairs_json = nlohmann::json::array();
  std::vector<Row> all_runs;  // every run of every method, in the order they ran

  std::vector<Row> rows;
  for (const auto& make : makers) {
    std::optional<Pair> pair = make();
    if (!pair) continue;
    if (!only.empty() && pair->name.find(only) == std::string::npos) continue;
    std::printf("== %s: map %zu pts, sub-map %zu pts, voxel %.2f m, success <= %.2f m / %.1f deg\n",
                pair->name.c_str(), pair->map->size(), pair->submap->size(), pair->voxel,
                pair->max_t, pair->max_r);
    std::fflush(stdout);
    std::vector<std::string> order;                // methods in the order of the first round
    std::map<std::string, std::vector<Row>> runs;  // method -> one row per round
    int round = 0;
    auto collect = [&](Row r) {
      r.round = round;
      if (runs[r.method].empty()) order.push_back(r.method);
      runs[r.method].push_back(r);
      all_runs.push_back(r);
    };
    pairs_json.push_back({{"pair", pair->name},
                          {"map_points", pair->map->size()},
                          {"submap_points", pair->submap->size()},
                          {"voxel_m", pair->voxel},
                          {"max_t_m", pair->max_t},
                          {"max_r_deg", pair->max_r},
                          {"synthetic", pair->synthetic}});
    const Points source = peers ? ToPoints(*pair->submap) : Points();
    const Points target = peers ? ToPoints(*pair->map) : Points();
    for (round = 0; round < repeat; ++round) {
      for (const std::string& preset : presets) collect(RunMapalign(*pair, preset));
      if (peers) {
        for (const PeerResult& r : RunOpen3dPeers(source, target, pair->voxel, 42)) {
          collect(FromPeer(*pair, r));
        }
        collect(FromPeer(*pair, RunOpen3dTuned(source, target, pair->voxel, 42)));
        collect(FromPeer(*pair, RunPclPrerejective(source, target, pair->voxel, 42)));
      }
    }
    auto report = [&](const Row& r) {
      std::printf("  %-24s %s  e_t %8s m  e_r %7s deg  %8.0f ms (incl. map %8.0f)  %s  %s\n",
                  r.method.c_str(), r.success ? "y" : "n", Num(r.e_t, 3).c_str(),
                  Num(r.e_r_deg, 2).c_str(), r.time_ms, r.included_ms, r.stages.c_str(),
                  r.note.c_str());
      std::fflush(stdout);
      rows.push_back(r);
    };
    for (const std::string& method : order) report(MedianRun(runs[method]));
  }
  if (rows.empty()) {
    std::fprintf(stderr, "no pair ran (data dir %s)\n", data.c_str());
    return 1;
  }
  const std::vector<Ratio> ratios = Ratios(rows);
  const std::string table = RowsMarkdown(rows);
  const std::string ratio_table = RatiosMarkdown(ratios);
  std::printf("\n%s\nTime ratios (peer time / mapalign default time; > 1: mapalign faster):\n\n%s",
              table.c_str(), ratio_table.c_str());
  if (!out.empty()) {
    std::ofstream f(out);
    if (out.size() >= 5 && out.compare(out.size() - 5, 5, ".json") == 0) {
      nlohmann::json j = ToJson(rows, ratios);
      meta["date_utc_end"] = UtcNow();
      meta["load_average_end"] = LoadAverage();
      j["meta"] = meta;
      j["pairs"] = pairs_json;
      j["runs"] = nlohmann::json::array();
      for (const Row& r : all_runs) j["runs"].push_back(RunJson(r));
      f << j.dump(2) << "\n";
    } else {
      f << table << "\n" << ratio_table;
    }
    if (!f) {
      std::fprintf(stderr, "cannot write %s\n", out.c_str());
      return 1;
    }
  }
  return 0;
}

}  // namespace
}  // namespace mapalign::bench

int main(int argc, char** argv) { return mapalign::bench::Main(argc, argv); }
