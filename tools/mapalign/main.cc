// mapalign: the offline tool. Registers a sub-map into a map, builds map indexes, runs the demo.
#include <pcl/console/print.h>

#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/eval/protocol.h"
#include "core/fusion/render.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/presets.h"
#include "core/sim/scene.h"
#include "core/util/file.h"
#include "core/util/version.h"
#include "tools/common/args.h"
#include "tools/common/cli.h"
#include "tools/common/progress.h"
#include "tools/common/result_json.h"
#include "tools/common/run_manifest.h"
#include "tools/common/units.h"
#include "tools/mapalign/commands.h"

namespace mapalign::tools {
namespace {

constexpr int kExitOk = 0;

// Options several commands share.
const OptionSpec kPresetOpt{"preset", "NAME", "a preset (`mapalign presets`); default: default"};
const OptionSpec kVoxelOpt{"voxel-size", "M",
                           "working voxel [m]; default: chosen from the map's point spacing"};
const OptionSpec kRadiusOpt{"descriptor-radius", "M",
                            "descriptor support radius [m]; default: the preset's, from the voxel"};
const OptionSpec kEstimatorOpt{"estimator", "NAME", "ransac, fgr or clique; default: the preset's"};
const OptionSpec kThreadsOpt{"threads", "N", "OpenMP threads (default 0: all cores)"};
const OptionSpec kUnitsOpt{"units", "UNIT", "unit of .las files: metres (default) or feet"};
const OptionSpec kGridOpt{"grid", "MODE",
                          "the cross-view search on height-above-terrain grids: auto (the\n"
                          "default preset's: with the descriptors, for sub-maps >= 20 m across),\n"
                          "only (descriptor stages skipped) or off"};

CommandSpec RegisterSpec() {
  return {
      "register",
      "registers a sub-map into a map: ranked hypotheses T_map_submap",
      "Prints ranked hypotheses T_map_submap (p_map = T * p_sub), each with its probability\n"
      "(the rest is \"none of these\") and standard deviations. Give --map or --map-index.\n"
      "Without --gravity the grid search estimates gravity from the sub-map.",
      "mapalign register --map uav.las --submap scan.pcd --json",
      {{"map", "FILE", "the UAV map (.pcd, .ply, .las)"},
       {"map-index", "FILE", "a map index saved by `mapalign index` (keeps its preset, voxel)"},
       {"submap", "FILE", "the robot's sub-map, in its own frame (required)"},
       kPresetOpt,
       kVoxelOpt,
       kRadiusOpt,
       kEstimatorOpt,
       {"seed", "N", "seed of the random stages (default 42)"},
       kThreadsOpt,
       {"max-hypotheses", "K", "hypotheses reported at most, 1..100 (default: the preset's)"},
       {"min-confidence", "C",
        "hypotheses less probable than C in [0,1] are not reported\n(default: the preset's)"},
       kUnitsOpt,
       {"submap-descriptor-voxel", "M",
        "the sub-map's descriptors on a cloud this coarse [m]; 0 (default):\nthe working voxel"},
       {"gravity", "X,Y,Z",
        "the sub-map's gravity direction in its own frame (IMU; any length\n"
        "> 0): yaw + translation are searched (4-DoF), ICP stays 6-DoF"},
       {"prior", "X,Y,Z,R",
        "approximate position in the map file's frame [m] and radius R > 0\n"
        "[m]: only map key-points within R in xy of it are matched"},
       kGridOpt,
       {"png", "FILE", "a top-down picture of the map with the sub-map at each hypothesis"},
       {"json", "", "one JSON object on stdout"}}};
}

CommandSpec IndexSpec() {
  return {"index",
          "computes the map side once and saves it (`register --map-index`)",
          "On a terminal its progress goes to stderr (--quiet: not).",
          "mapalign index --map uav.las --out uav.idx",
          {{"map", "FILE", "the UAV map (.pcd, .ply, .las) (required)"},
           {"out", "FILE", "the index to write (required)"},
           kPresetOpt,
           kVoxelOpt,
           kRadiusOpt,
           kThreadsOpt,
           kUnitsOpt,
           kGridOpt,
           {"quiet", "", "no progress on stderr"}}};
}

CommandSpec DemoSpec() {
  return {
      "demo",
      "synthesises a site, registers its ground sub-map and checks the answer",
      "Synthesises a site (an aerial-like map and a ground-like sub-map under a random SE(3)),\n"
      "registers it and reports the error against the ground truth.",
      "mapalign demo --seed 3",
      {{"seed", "N", "seed of the site (default 7)"},
       kPresetOpt,
       kVoxelOpt,
       kRadiusOpt,
       kEstimatorOpt,
       {"with-gravity", "", "give the registration the sub-map's true gravity (4-DoF search)"},
       {"json", "", "one JSON object on stdout"}}};
}

CommandSpec PresetsSpec() {
  return {"presets", "lists the preset names", "", "mapalign presets", {}};
}

ToolSpec MapalignSpec() {
  return {"mapalign",
          "mapalign: registers a ground robot's sub-map into a UAV map, with no initial guess;\n"
          "builds map indexes, simulates runs and evaluates the registration.",
          {},
          "Files: .pcd, .ply, .las (uncompressed LAS 1.2-1.4; --units sets their unit, default\n"
          "metres).\n"
          "Exit codes: 0 success (also when no hypothesis is confident), 2 bad input, 1 internal\n"
          "error.",
          {RegisterSpec(), IndexSpec(), DemoSpec(), SimulateSpec(), SubmapSpec(), EvalSpec(),
           PresetsSpec()}};
}

// One line on stderr and the tool's exit code for `s` (shared with simulate/eval).
int Fail(const absl::Status& s) { return ReportFailure(s); }

// Options from --preset and the overrides; `fallback_*` come from a loaded index.
absl::StatusOr<AlignParams> OptionsFrom(const Args& a, const std::string& fallback_preset,
                                        double fallback_voxel, double fallback_radius) {
  PresetOverrides ov;
  auto voxel = a.GetDouble("voxel-size", fallback_voxel);
  auto radius = a.GetDouble("descriptor-radius", fallback_radius);
  auto threads = a.GetInt("threads", 0);
  auto seed = a.GetInt("seed", 42);
  for (const absl::Status& s : {voxel.status(), radius.status(), threads.status(), seed.status()}) {
    if (!s.ok()) return s;
  }
  if (a.Has("voxel-size") && !(*voxel > 0))
    return absl::InvalidArgumentError("--voxel-size must be > 0");
  if (*threads < 0 || *threads > 1024)
    return absl::InvalidArgumentError("--threads must be 0..1024");
  if (*seed < 0) return absl::InvalidArgumentError("--seed must be >= 0");
  ov.voxel_size = *voxel;
  ov.descriptor_radius = *radius;
  ov.threads = static_cast<int>(*threads);
  ov.seed = static_cast<std::uint64_t>(*seed);
  auto o = MakePreset(a.Get("preset").value_or(fallback_preset), ov);
  if (!o.ok()) return o.status();
  if (auto g = a.Get("grid")) {
    if (*g == "auto") {
      o->crossview.mode = CrossViewMode::kAuto;
    } else if (*g == "only") {
      o->crossview.mode = CrossViewMode::kOnly;
    } else if (*g == "off") {
      o->crossview.mode = CrossViewMode::kOff;
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat("--grid: expected auto, only or off, got '", *g, "'"));
    }
  }
  if (auto e = a.Get("estimator")) {
    auto kind = ParseEstimatorKind(*e);
    if (!kind.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--estimator: expected ransac, fgr or clique, got '", *e, "'"));
    }
    o->estimator = *kind;
  }
  auto dv = a.GetDouble("submap-descriptor-voxel", 0.0);
  if (!dv.ok()) return dv.status();
  if (*dv < 0) return absl::InvalidArgumentError("--submap-descriptor-voxel must be >= 0");
  o->submap_descriptor_voxel = *dv;
  auto k = a.GetInt("max-hypotheses", o->hypotheses.max_hypotheses);
  if (!k.ok()) return k.status();
  if (*k < 1 || *k > 100) return absl::InvalidArgumentError("--max-hypotheses must be 1..100");
  o->hypotheses.max_hypotheses = static_cast<int>(*k);
  auto c = a.GetDouble("min-confidence", o->hypotheses.min_confidence);
  if (!c.ok()) return c.status();
  if (*c < 0 || *c > 1) return absl::InvalidArgumentError("--min-confidence must be in [0,1]");
  o->hypotheses.min_confidence = *c;
  return o;
}

// What --gravity and --prior give the registration (ValidateAlignRequest's errors, naming the
// flag). The prior is in the map file's frame: subtract a recentred map's offset.
absl::StatusOr<AlignRequest> RequestFrom(const Args& a) {
  AlignRequest r;
  if (a.Has("gravity")) {
    auto v = a.GetNumbers("gravity", 3);
    if (!v.ok()) return v.status();
    r.submap_gravity = Eigen::Vector3d((*v)[0], (*v)[1], (*v)[2]);
  }
  if (a.Has("prior")) {
    auto v = a.GetNumbers("prior", 4);
    if (!v.ok()) return v.status();
    PositionPrior prior;
    prior.position = Eigen::Vector3d((*v)[0], (*v)[1], (*v)[2]);
    prior.radius = (*v)[3];
    r.prior = prior;
  }
  if (absl::Status s = ValidateAlignRequest(r); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--gravity / --prior: ", s.message()));
  }
  return r;
}

// The working voxel when --voxel-size is not given: chosen from the map (ChooseVoxelSize); else 0
// (OptionsFrom then reads the flag).
absl::StatusOr<double> VoxelFor(const Args& a, const Cloud& map) {
  if (a.Has("voxel-size")) return 0.0;
  return ChooseVoxelSize(map);
}

void PrintText(const AlignResult& r, const std::string& preset, const Eigen::Vector3d& map_off,
               const Eigen::Vector3d& sub_off) {
  std::printf("preset %s: %zu hypotheses (%zu correspondences, %zu sub-map key-points)\n",
              preset.c_str(), r.hypotheses.size(), r.diagnostics.correspondences,
              r.diagnostics.keypoints);
  for (std::size_t i = 0; i < r.hypotheses.size(); ++i) {
    const auto& h = r.hypotheses[i];
    std::fputs(HypothesisText(i + 1, h, ToFileFrame(h.T_map_submap, map_off, sub_off)).c_str(),
               stdout);
  }
  if (r.hypotheses.empty()) std::printf("no confident answer\n");
  const auto& t = r.timings_ms;
  std::printf(
      "time [ms]: preprocessing %.1f, keypoints %.1f, descriptors %.1f, matching %.1f, "
      "estimation %.1f, refinement %.1f, total %.1f\n",
      t.preprocessing, t.keypoints, t.descriptors, t.matching, t.estimation, t.refinement, t.total);
}

int Register(const Args& a) {
  if (a.Has("map") == a.Has("map-index")) {
    return Fail(absl::InvalidArgumentError("give exactly one of --map or --map-index"));
  }
  if (!a.Has("submap")) return Fail(absl::InvalidArgumentError("--submap is required"));
  auto load = LoadOptionsFrom(a);
  if (!load.ok()) return Fail(load.status());
  auto request = RequestFrom(a);
  if (!request.ok()) return Fail(request.status());

  absl::StatusOr<MapIndex> index = absl::UnknownError("unset");
  Eigen::Vector3d map_offset = Eigen::Vector3d::Zero();
  absl::StatusOr<AlignParams> options = absl::UnknownError("unset");
  if (auto path = a.Get("map-index")) {
    index = MapIndex::Load(*path);
    if (!index.ok()) return Fail(index.status());
    // The index knows its preset and radii; flags may only restate them.
    options = OptionsFrom(a, index->info().preset, index->info().voxel_size,
                          index->info().descriptor_radius);
    // Offsets of recentred map files are not stored in the index: such maps are indexed in the
    // recentred frame, stated in `mapalign index` output.
    // A loaded index builds its descriptor tree on first use: here, unless the request skips the
    // descriptor stages, so that the request's times are its own (as the server's, which builds
    // it after the map is READY).
    if (options.ok() && options->crossview.mode != CrossViewMode::kOnly) {
      if (absl::Status s = index->WarmUp(); !s.ok()) return Fail(s);
    }
  } else {
    auto map = LoadCloud(*a.Get("map"), *load);
    if (!map.ok()) return Fail(map.status());
    auto voxel = VoxelFor(a, *map->cloud);
    if (!voxel.ok()) return Fail(voxel.status());
    options = OptionsFrom(a, "default", *voxel, 0.0);
    if (!options.ok()) return Fail(options.status());
    map_offset = map->offset;
    index = MapIndex::Build(*map->cloud, *options);
    if (!index.ok()) return Fail(index.status());
  }
  if (!options.ok()) return Fail(options.status());
  auto sub = LoadCloud(*a.Get("submap"), *load);
  if (!sub.ok()) return Fail(sub.status());
  // The prior is given in the file's coordinates; the map is processed recentred.
  if (request->prior) request->prior->position -= map_offset;
  auto result = Align(*index, *sub->cloud, *options, *request);
  if (!result.ok()) return Fail(result.status());
  if (a.Has("json")) {
    nlohmann::json j = ResultToJson(*result, options->preset, map_offset, sub->offset);
    j["voxel_size"] = options->features.voxel_size;  // the working voxel [m]
    std::cout << j.dump() << "\n";
  } else {
    PrintText(*result, options->preset, map_offset, sub->offset);
    std::printf(
        "working voxel %.3f m%s\n", options->features.voxel_size,
        a.Has("voxel-size") || a.Has("map-index") ? "" : " (chosen from the map's spacing)");
  }
  if (auto png = a.Get("png")) {
    // The map as indexed (cleaned, voxelised) and the sub-map at every hypothesis, in the
    // index's frame.
    if (result->hypotheses.empty()) {
      std::fprintf(stderr, "--png: no hypothesis to draw, %s not written\n", png->c_str());
    } else {
      std::vector<Eigen::Isometry3d> poses;
      for (const auto& h : result->hypotheses) poses.push_back(h.T_map_submap);
      auto image = RenderPlacements(*index->features().cloud, *sub->cloud, poses);
      if (!image.ok()) return Fail(image.status());
      auto bytes = EncodePng(*image);
      if (!bytes.ok()) return Fail(bytes.status());
      if (absl::Status s = WriteFileAtomically(*png, *bytes); !s.ok()) return Fail(s);
      if (!a.Has("json")) {
        std::printf(
            "picture: %s (%d x %d pixels; the map in grey, the sub-map at #1 red, #2 cyan, "
            "#3 yellow, #4 green, #5 magenta)\n",
            png->c_str(), image->width, image->height);
      }
    }
  }
  return kExitOk;
}

int Index(const Args& a) {
  if (!a.Has("map") || !a.Has("out")) {
    return Fail(absl::InvalidArgumentError("--map and --out are required"));
  }
  auto load = LoadOptionsFrom(a);
  if (!load.ok()) return Fail(load.status());
  auto map = LoadCloud(*a.Get("map"), *load);
  if (!map.ok()) return Fail(map.status());
  auto voxel = VoxelFor(a, *map->cloud);
  if (!voxel.ok()) return Fail(voxel.status());
  auto options = OptionsFrom(a, "default", *voxel, 0.0);
  if (!options.ok()) return Fail(options.status());
  // On a terminal: which stage the build has passed, and the time so far.
  tools::Progress progress("indexing " + *a.Get("map"), 0.0, "", !a.Has("quiet"));
  int stages = 0;
  progress.Update(0, "reading done");
  auto index = MapIndex::Build(*map->cloud, *options, [&]() -> absl::Status {
    ++stages;
    progress.Update(stages, absl::StrCat("stage ", stages, " done"));
    return absl::OkStatus();
  });
  progress.Finish();
  if (!index.ok()) return Fail(index.status());
  if (absl::Status s = index->Save(*a.Get("out")); !s.ok()) return Fail(s);
  const auto& i = index->info();
  std::printf(
      "indexed %zu points (%zu after voxel %.3f m%s): %zu key-points, %zu %s descriptors in %.0f "
      "ms; vertical share %.3f%s\n",
      i.input_points, i.voxel_points, i.voxel_size,
      a.Has("voxel-size") ? "" : ", chosen from the map's spacing", i.keypoints, i.descriptors,
      std::string(DescriptorKindName(options->features.descriptor)).c_str(), i.build_timings.total,
      i.vertical_share,
      IsTopDownMap(*index, options->crossview)
          ? " (seen from above: the grid alone for wide sub-maps)"
          : "");
  if (map->offset.norm() > 0) {
    std::printf(
        "note: the map was recentred by (%.3f, %.3f, %.3f) m; poses from this index are in the "
        "recentred frame\n",
        map->offset.x(), map->offset.y(), map->offset.z());
  }
  return kExitOk;
}

int Demo(const Args& a) {
  auto seed = a.GetInt("seed", 7);
  if (!seed.ok()) return Fail(seed.status());
  CrossModalPairParams pair_params;
  pair_params.extent = 60.0;
  pair_params.objects = 60;
  pair_params.map_noise = 0.03;
  pair_params.submap_spacing = 0.15;
  pair_params.crop_centre = Eigen::Vector2d(6.0, -4.0);
  pair_params.crop_radius = 15.0;
  pair_params.seed = static_cast<std::uint64_t>(*seed);
  auto pair = MakeCrossModalPair(pair_params);
  if (!pair.ok()) return Fail(pair.status());
  const CloudPtr map = pair->map;
  const CloudPtr sub = pair->submap;
  const Eigen::Isometry3d T_map_sub_true = pair->T_map_submap;
  auto options = OptionsFrom(a, "default", 0.0, 0.0);
  if (!options.ok()) return Fail(options.status());
  AlignRequest request;
  if (a.Has("with-gravity")) {
    request.submap_gravity = T_map_sub_true.linear().transpose() * -Eigen::Vector3d::UnitZ();
  }
  auto index = MapIndex::Build(*map, *options);
  if (!index.ok()) return Fail(index.status());
  auto result = Align(*index, *sub, *options, request);
  if (!result.ok()) return Fail(result.status());
  if (a.Has("json")) {
    nlohmann::json j = ResultToJson(*result, options->preset);
    j["ground_truth"] = MatrixToJson(T_map_sub_true);
    j["map_index_ms"] = index->info().build_timings.total;
    std::cout << j.dump() << "\n";
    return kExitOk;
  }
  std::printf(
      "demo site: %zu-point aerial-like map, %zu-point ground sub-map under a random SE(3)\n",
      map->size(), sub->size());
  std::printf("map side computed once in %.0f ms (%zu descriptors)\n",
              index->info().build_timings.total, index->info().descriptors);
  PrintText(*result, options->preset, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero());
  if (!result->hypotheses.empty()) {
    const PoseError e = ComputePoseError(result->hypotheses[0].T_map_submap, T_map_sub_true);
    std::printf("best hypothesis vs ground truth: e_t %.3f m, e_r %.3f deg -> %s\n", e.translation,
                e.rotation * 180.0 / M_PI,
                IsSuccess(e, 3.0, 5.0 * M_PI / 180.0) ? "SUCCESS (3 m / 5 deg)" : "FAILURE");
  }
  return kExitOk;
}

int Main(int argc, char** argv) {
  // PCL prints warnings of its own; the tool reports errors itself, once.
  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
  auto line = ParseCommandLine(MapalignSpec(), mapalign::VersionLine("mapalign"), argc, argv);
  if (!line.ok()) return Fail(line.status());
  if (!line->output.empty()) {
    std::cout << line->output;
    return kExitOk;
  }
  const std::string& cmd = line->command;
  const Args& a = line->args;
  if (cmd == "register") return Register(a);
  if (cmd == "index") return Index(a);
  if (cmd == "demo") return Demo(a);
  if (cmd == "simulate") return SimulateCommand(a);
  if (cmd == "eval") return EvalCommand(a);
  if (cmd == "submap") return SubmapCommand(a);
  for (const auto& n : PresetNames()) std::cout << n << "\n";  // presets
  return kExitOk;
}

}  // namespace
}  // namespace mapalign::tools

int main(int argc, char** argv) {
  try {
    return mapalign::tools::Main(argc, argv);
  } catch (const std::exception& e) {
    std::cerr << "mapalign: internal error: " << e.what() << "\n";
    return 1;
  }
}
