// mapalign simulate: a search-and-rescue run (UAV map, UGV scans, manifest) from core/sim.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/cloud/io.h"
#include "core/sim/scenario.h"
#include "tools/common/args.h"
#include "tools/mapalign/commands.h"
#include "tools/common/run_manifest.h"

#ifndef MAPALIGN_DEFAULT_TILE
#define MAPALIGN_DEFAULT_TILE "../shared/data/aerial/autzen_trim.las"
#endif

namespace mapalign::tools {
namespace {

constexpr double kDeg = M_PI / 180.0;

absl::Status ParseDrift(const std::string& text, DriftParams* drift) {
  std::vector<std::string> parts = absl::StrSplit(text, ',');
  if (parts.empty() || parts.size() > 2) {
    return absl::InvalidArgumentError("--drift: expected T[,YAW] (fraction per m, deg per m)");
  }
  double v[2] = {0, 0};
  for (std::size_t i = 0; i < parts.size(); ++i) {
    char* end = nullptr;
    v[i] = std::strtod(parts[i].c_str(), &end);
    if (end == parts[i].c_str() || *end != '\0' || !std::isfinite(v[i]) || v[i] < 0 || v[i] > 1) {
      return absl::InvalidArgumentError(absl::StrCat("--drift: bad number '", parts[i], "'"));
    }
  }
  drift->translation = v[0];
  drift->yaw = v[1] * kDeg;
  return absl::OkStatus();
}

}  // namespace

int SimulateCommand(int argc, char** argv) {
  auto a = Args::Parse(argc, argv, 2,
                       {"scene", "out", "seed", "scans", "drift", "spacing", "scale-error",
                        "uav-ray-spacing", "map-voxel", "tile", "start"},
                       {});
  if (!a.ok()) return ReportFailure(a.status());
  if (!a->Has("scene") || !a->Has("out")) {
    return ReportFailure(absl::InvalidArgumentError("--scene and --out are required"));
  }
  const std::string scene = *a->Get("scene");
  auto seed = a->GetInt("seed", 1);
  auto scans = a->GetInt("scans", 60);
  auto spacing = a->GetDouble("spacing", 0.8);
  auto scale = a->GetDouble("scale-error", 0.0);
  auto ray_spacing = a->GetDouble("uav-ray-spacing", scene == "indoor" ? 0.2 : 0.35);
  auto map_voxel = a->GetDouble("map-voxel", 0.1);
  auto start = a->GetDouble("start", 0.0);
  for (const absl::Status& s : {seed.status(), scans.status(), spacing.status(), scale.status(),
                                ray_spacing.status(), map_voxel.status(), start.status()}) {
    if (!s.ok()) return ReportFailure(s);
  }
  if (*seed < 0) return ReportFailure(absl::InvalidArgumentError("--seed must be >= 0"));
  if (*scans < 1 || *scans > 10000) {
    return ReportFailure(absl::InvalidArgumentError("--scans must be 1..10000"));
  }
  UgvRunParams run_params;
  run_params.seed = static_cast<std::uint64_t>(*seed);
  run_params.scans = static_cast<int>(*scans);
  run_params.spacing = *spacing;
  run_params.start_offset = *start;
  if (auto d = a->Get("drift")) {
    if (absl::Status s = ParseDrift(*d, &run_params.drift); !s.ok()) return ReportFailure(s);
  }
  UavMapParams uav;
  uav.seed = run_params.seed;
  uav.scale_error = *scale;
  uav.ray_spacing = *ray_spacing;
  uav.voxel = *map_voxel;

  const auto t0 = std::chrono::steady_clock::now();
  absl::StatusOr<SiteModel> site = absl::UnknownError("unset");
  Eigen::Vector3d map_offset = Eigen::Vector3d::Zero();
  std::string tile_path;
  if (scene == "outdoor") {
    OutdoorSiteParams p;
    p.seed = run_params.seed;
    site = MakeOutdoorSite(p);
  } else if (scene == "indoor") {
    IndoorSiteParams p;
    p.seed = run_params.seed;
    site = MakeIndoorSite(p);
  } else if (scene == "autzen") {
    tile_path = a->Get("tile").value_or(MAPALIGN_DEFAULT_TILE);
    LoadOptions lo;
    lo.las_units = LengthUnit::kFeet;
    auto tile = LoadCloud(tile_path, lo);
    if (!tile.ok()) return ReportFailure(tile.status());
    map_offset = tile->offset;
    AerialTileSiteParams p;
    p.seed = run_params.seed;
    p.path_length = run_params.start_offset + run_params.scans * run_params.spacing + 10.0;
    site = MakeAerialTileSite(tile->cloud, p);
  } else {
    return ReportFailure(absl::InvalidArgumentError(
        absl::StrCat("--scene: expected outdoor, indoor or autzen, got '", scene, "'")));
  }
  if (!site.ok()) return ReportFailure(site.status());
  site->name = scene;

  CloudPtr map;
  if (site->aerial_cloud != nullptr) {
    map = site->aerial_cloud;  // a real aerial tile is the UAV map as it is
  } else {
    auto m = SimulateUavMap(*site, uav);
    if (!m.ok()) return ReportFailure(m.status());
    map = *m;
  }
  auto run = SimulateUgvRun(*site, run_params);
  if (!run.ok()) return ReportFailure(run.status());

  namespace fs = std::filesystem;
  const fs::path out = *a->Get("out");
  std::error_code ec;
  fs::create_directories(out / "scans", ec);
  if (ec) return ReportFailure(absl::InternalError(absl::StrCat("cannot create ", out.string())));
  if (absl::Status s = SavePcd((out / "map.pcd").string(), *map); !s.ok()) return ReportFailure(s);
  RunManifest manifest;
  manifest.scene = scene;
  manifest.seed = run_params.seed;
  manifest.map = "map.pcd";
  manifest.map_offset = map_offset;
  manifest.scan_spacing = run_params.spacing;
  manifest.T_map_odom = run->T_map_odom;
  std::size_t scan_points = 0;
  for (std::size_t i = 0; i < run->scans.size(); ++i) {
    const std::string file = absl::StrFormat("scans/scan_%04d.pcd", static_cast<int>(i));
    const auto& s = run->scans[i];
    if (s.points->empty()) {
      return ReportFailure(absl::InternalError(absl::StrCat("scan ", i, " saw nothing")));
    }
    if (absl::Status st = SavePcd((out / file).string(), *s.points); !st.ok()) return ReportFailure(st);
    scan_points += s.points->size();
    manifest.scans.push_back({file, s.T_odom_scan, s.T_map_scan});
  }
  const LidarParams& l = run_params.lidar;
  manifest.extra["lidar"] = {{"channels", l.channels},
                             {"min_elevation_deg", l.min_elevation / kDeg},
                             {"max_elevation_deg", l.max_elevation / kDeg},
                             {"azimuth_step_deg", l.azimuth_step / kDeg},
                             {"max_range", l.max_range},
                             {"range_noise", l.range_noise},
                             {"sensor_height", l.sensor_height}};
  manifest.extra["drift"] = {{"translation_per_m", run_params.drift.translation},
                             {"yaw_deg_per_m", run_params.drift.yaw / kDeg}};
  if (site->aerial_cloud == nullptr) {
    manifest.extra["uav"] = {{"cameras", site->camera_positions.size()},
                             {"camera_half_angle_deg", site->camera_half_angle / kDeg},
                             {"ray_spacing", uav.ray_spacing},
                             {"noise_base", uav.noise_base},
                             {"noise_per_m2", uav.noise_per_m2},
                             {"scale_error", uav.scale_error},
                             {"voxel", uav.voxel}};
  } else {
    manifest.extra["uav"] = {{"tile", tile_path}, {"units", "feet"}};
  }
  if (absl::Status s = WriteManifest((out / "manifest.json").string(), manifest); !s.ok()) {
    return ReportFailure(s);
  }
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("simulated %s (seed %llu): map %zu points, %zu scans (%zu points) in %.1f s -> %s\n",
              scene.c_str(), static_cast<unsigned long long>(run_params.seed), map->size(),
              run->scans.size(), scan_points, secs, (out / "manifest.json").string().c_str());
  return 0;
}

}  // namespace mapalign::tools
