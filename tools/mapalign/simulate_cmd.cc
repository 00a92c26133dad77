// mapalign simulate: a search-and-rescue run (UAV map, UGV scans, manifest) from core/sim. A
// simulated UAV map (also the photogrammetry-like map of a tile) is written with colour (x y z
// rgb), a real tile and the LiDAR scans as xyz.
//
//   --scene outdoor|indoor|autzen|tile  autzen: the real tile as a height grid (as before); tile: a
//                                       tile (--tile PATH, --tile-units feet|metres) as
//                                       --tile-scene 3d (default) or height-grid
//   --lidar vlp16|hdl32|os64            the ground sensor (default vlp16)
//   --uav-map lidar|photogrammetry      tile scenes: the tile itself (default) or a
//                                       photogrammetry-like map of the scene (--uav-altitude M,
//                                       --uav-ray-spacing M, --map-voxel M, --uav-outliers F,
//                                       --no-obliques); outdoor/indoor: photogrammetry replaces
//                                       their ray-cast map; outdoor: lidar is an airborne LiDAR
//                                       survey (--uav-altitude M, --uav-ray-spacing M: the
//                                       returns' spacing on the ground)
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/cloud/io.h"
#include "core/fusion/render.h"
#include "core/sim/photogrammetry.h"
#include "core/sim/scenario.h"
#include "core/sim/tile_scene.h"
#include "tools/common/args.h"
#include "tools/common/progress.h"
#include "tools/common/run_manifest.h"
#include "tools/mapalign/commands.h"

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

// A top-down picture of a coloured map: per `cell` [m] column the colour of its highest point,
// +y up, empty columns black. Errors: INVALID_ARGUMENT for an empty map or one too large to draw.
absl::StatusOr<RgbImage> RenderTopDown(const ColourCloud& map, double cell) {
  if (map.empty() || !(cell > 0)) return absl::InvalidArgumentError("top-down: empty map");
  Eigen::Vector2f lo = Eigen::Vector2f::Constant(std::numeric_limits<float>::infinity());
  Eigen::Vector2f hi = -lo;
  for (const auto& q : map) {
    lo = lo.cwiseMin(Eigen::Vector2f(q.x, q.y));
    hi = hi.cwiseMax(Eigen::Vector2f(q.x, q.y));
  }
  const double w = std::floor((hi.x() - lo.x()) / cell) + 1,
               h = std::floor((hi.y() - lo.y()) / cell) + 1;
  if (!(w * h <= 16e6)) return absl::InvalidArgumentError("top-down: map too large to draw");
  RgbImage image;
  image.width = static_cast<int>(w);
  image.height = static_cast<int>(h);
  image.rgb.assign(3 * static_cast<std::size_t>(image.width) * image.height, 0);
  std::vector<float> top(static_cast<std::size_t>(image.width) * image.height,
                         -std::numeric_limits<float>::infinity());
  for (const auto& q : map) {
    const int ix = std::min(image.width - 1, static_cast<int>((q.x - lo.x()) / cell));
    const int row =
        image.height - 1 - std::min(image.height - 1, static_cast<int>((q.y - lo.y()) / cell));
    const std::size_t i = static_cast<std::size_t>(row) * image.width + ix;
    if (q.z <= top[i]) continue;
    top[i] = q.z;
    image.rgb[3 * i] = q.r;
    image.rgb[3 * i + 1] = q.g;
    image.rgb[3 * i + 2] = q.b;
  }
  return image;
}

absl::Status WritePng(const std::string& path, const RgbImage& image) {
  auto png = EncodePng(image);
  if (!png.ok()) return png.status();
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(png->data(), static_cast<std::streamsize>(png->size()));
  out.close();
  if (!out) return absl::InternalError(absl::StrCat("cannot write ", path));
  return absl::OkStatus();
}

}  // namespace

CommandSpec SimulateSpec() {
  return {
      "simulate",
      "simulates a search-and-rescue run: a UAV map and a UGV's LiDAR scans",
      "Writes DIR/map.pcd (the UAV map), DIR/scans/scan_XXXX.pcd (sensor frame) and\n"
      "DIR/manifest.json (odometry poses, ground truth T_map_odom). Scenes: outdoor (a\n"
      "synthetic site; its map ray-cast from UAV cameras, or --uav-map lidar: an airborne LiDAR\n"
      "survey), indoor (a hall), tile (ground runs over a real airborne tile: --tile-scene 3d\n"
      "builds terrain, building prisms and trees from it; the map is the tile itself (lidar) or\n"
      "a multi-view-stereo-like map from nadir and oblique images (photogrammetry)), autzen (the\n"
      "tile as a height grid). On a terminal its progress goes to stderr (--quiet: not).",
      "mapalign simulate --scene outdoor --seed 1 --scans 40 --out runs/site-1",
      {{"scene", "NAME", "outdoor, indoor, tile or autzen (required)"},
       {"out", "DIR", "where the run is written (required)"},
       {"seed", "N", "seed of the site and the run (default 1)"},
       {"scans", "N", "scans taken, 1..10000 (default 60)"},
       {"spacing", "M", "distance driven between scans [m] (default 0.8)"},
       {"start", "M", "where along the path the first scan is taken [m] (default 0)"},
       {"drift", "T[,YAW]", "odometry error per metre driven (fraction, yaw deg)"},
       {"lidar", "NAME", "the robot's LiDAR: vlp16 (default), hdl32 or os64"},
       {"uav-map", "KIND",
        "lidar or photogrammetry; default: simulated cameras (outdoor, indoor),\n"
        "the tile itself (tile, autzen)"},
       {"uav-ray-spacing", "M",
        "spacing of the UAV map's rays or returns [m] (default: 0.35, indoor\n0.2; airborne "
        "LiDAR 0.75)"},
       {"uav-altitude", "M", "flight altitude of the UAV [m] (airborne LiDAR: 80)"},
       {"uav-outliers", "F", "fraction of outliers in a photogrammetry map"},
       {"no-obliques", "", "photogrammetry from nadir images only"},
       {"map-voxel", "M", "voxel of the simulated UAV map [m] (default 0.1)"},
       {"scale-error", "S", "scale error of the camera map (fraction, default 0)"},
       {"tile", "LAS", "the airborne tile (tile, autzen; default: the shared Autzen tile)"},
       {"tile-scene", "KIND", "3d (default) or height-grid"},
       {"tile-units", "UNIT", "unit of the tile: feet (default) or metres"},
       {"quiet", "", "no progress on stderr"}}};
}

int SimulateCommand(const Args& a) {
  if (!a.Has("scene") || !a.Has("out")) {
    return ReportFailure(absl::InvalidArgumentError("--scene and --out are required"));
  }
  const std::string scene = *a.Get("scene");
  auto seed = a.GetInt("seed", 1);
  auto scans = a.GetInt("scans", 60);
  auto spacing = a.GetDouble("spacing", 0.8);
  auto scale = a.GetDouble("scale-error", 0.0);
  auto ray_spacing = a.GetDouble("uav-ray-spacing", scene == "indoor" ? 0.2 : 0.35);
  auto map_voxel = a.GetDouble("map-voxel", 0.1);
  auto start = a.GetDouble("start", 0.0);
  const std::string uav_map =
      a.Get("uav-map").value_or(scene == "outdoor" || scene == "indoor" ? "simulated" : "lidar");
  const bool photo = uav_map == "photogrammetry";
  if (uav_map == "lidar" && scene == "indoor") {
    return ReportFailure(absl::InvalidArgumentError(
        "--uav-map lidar: an airborne survey sees only the hall's roof; use outdoor or a tile"));
  }
  const bool airborne = uav_map == "lidar" && scene == "outdoor";
  if (uav_map != "lidar" && uav_map != "photogrammetry" && uav_map != "simulated") {
    return ReportFailure(absl::InvalidArgumentError(
        absl::StrCat("--uav-map: expected lidar or photogrammetry, got '", uav_map, "'")));
  }
  PhotogrammetryParams photo_params;
  auto photo_spacing = a.GetDouble("uav-ray-spacing", photo_params.ray_spacing);
  auto photo_voxel = a.GetDouble("map-voxel", photo_params.voxel);
  auto photo_altitude = a.GetDouble("uav-altitude", photo_params.altitude);
  auto photo_outliers = a.GetDouble("uav-outliers", photo_params.outlier_fraction);
  for (const absl::Status& s :
       {seed.status(), scans.status(), spacing.status(), scale.status(), ray_spacing.status(),
        map_voxel.status(), start.status(), photo_spacing.status(), photo_voxel.status(),
        photo_altitude.status(), photo_outliers.status()}) {
    if (!s.ok()) return ReportFailure(s);
  }
  const std::string lidar_name = a.Get("lidar").value_or("vlp16");
  auto lidar = LidarPreset(lidar_name);
  if (!lidar.ok()) return ReportFailure(lidar.status());
  if (*seed < 0) return ReportFailure(absl::InvalidArgumentError("--seed must be >= 0"));
  if (*scans < 1 || *scans > 10000) {
    return ReportFailure(absl::InvalidArgumentError("--scans must be 1..10000"));
  }
  UgvRunParams run_params;
  run_params.seed = static_cast<std::uint64_t>(*seed);
  run_params.scans = static_cast<int>(*scans);
  run_params.spacing = *spacing;
  run_params.start_offset = *start;
  run_params.lidar = *lidar;
  if (auto d = a.Get("drift")) {
    if (absl::Status s = ParseDrift(*d, &run_params.drift); !s.ok()) return ReportFailure(s);
  }
  UavMapParams uav;
  uav.seed = run_params.seed;
  uav.scale_error = *scale;
  uav.ray_spacing = *ray_spacing;
  uav.voxel = *map_voxel;
  photo_params.seed = run_params.seed;
  photo_params.ray_spacing = *photo_spacing;
  photo_params.voxel = *photo_voxel;
  photo_params.altitude = *photo_altitude;
  photo_params.outlier_fraction = *photo_outliers;
  photo_params.obliques = !a.Has("no-obliques");
  AirborneLidarParams als;
  als.seed = run_params.seed;
  if (a.Has("uav-altitude")) als.altitude = *photo_altitude;
  if (a.Has("uav-ray-spacing")) als.point_spacing = *ray_spacing;

  const auto t0 = std::chrono::steady_clock::now();
  // On a terminal: the stage (site, UAV map, robot run, then each scan written).
  tools::Progress progress("simulating " + scene, 3.0 + run_params.scans, "", !a.Has("quiet"));
  progress.Update(0, "building the site");
  absl::StatusOr<SiteModel> site = absl::UnknownError("unset");
  Eigen::Vector3d map_offset = Eigen::Vector3d::Zero();
  std::string tile_path, tile_scene, tile_units;
  TileSceneStats tile_stats;
  if (scene == "outdoor") {
    OutdoorSiteParams p;
    p.seed = run_params.seed;
    site = MakeOutdoorSite(p);
  } else if (scene == "indoor") {
    IndoorSiteParams p;
    p.seed = run_params.seed;
    site = MakeIndoorSite(p);
  } else if (scene == "autzen") {
    tile_path = a.Get("tile").value_or(MAPALIGN_DEFAULT_TILE);
    LoadOptions lo;
    lo.las_units = LengthUnit::kFeet;
    auto tile = LoadCloud(tile_path, lo);
    if (!tile.ok()) return ReportFailure(tile.status());
    map_offset = tile->offset;
    AerialTileSiteParams p;
    p.seed = run_params.seed;
    p.path_length = run_params.start_offset + run_params.scans * run_params.spacing + 10.0;
    site = MakeAerialTileSite(tile->cloud, p);
    tile_scene = "height-grid";
    tile_units = "feet";
  } else if (scene == "tile") {
    tile_path = a.Get("tile").value_or(MAPALIGN_DEFAULT_TILE);
    tile_scene = a.Get("tile-scene").value_or("3d");
    tile_units = a.Get("tile-units").value_or("feet");
    if (tile_units != "feet" && tile_units != "metres") {
      return ReportFailure(absl::InvalidArgumentError("--tile-units: expected feet or metres"));
    }
    const double path_length =
        run_params.start_offset + run_params.scans * run_params.spacing + 10.0;
    auto tile =
        LoadAerialTile(tile_path, tile_units == "feet" ? LengthUnit::kFeet : LengthUnit::kMetres);
    if (!tile.ok()) return ReportFailure(tile.status());
    map_offset = tile->offset;
    if (tile_scene == "3d") {
      TileSceneParams p;
      p.seed = run_params.seed;
      p.path_length = path_length;
      site = MakeTileScene3d(tile->cloud, tile->classification, p, &tile_stats);
    } else if (tile_scene == "height-grid") {
      AerialTileSiteParams p;
      p.seed = run_params.seed;
      p.path_length = path_length;
      site = MakeAerialTileSite(tile->cloud, p);
    } else {
      return ReportFailure(absl::InvalidArgumentError(
          absl::StrCat("--tile-scene: expected 3d or height-grid, got '", tile_scene, "'")));
    }
  } else {
    return ReportFailure(absl::InvalidArgumentError(
        absl::StrCat("--scene: expected outdoor, indoor, autzen or tile, got '", scene, "'")));
  }
  if (!site.ok()) return ReportFailure(site.status());
  progress.Update(1, "the UAV map");
  site->name = scene;

  CloudPtr map;               // a real aerial tile is the UAV map as it is (xyz)
  ColourCloudPtr colour_map;  // a simulated one has colour, as photogrammetry
  PhotogrammetryStats photo_stats;
  double map_seconds = 0;
  const auto tm = std::chrono::steady_clock::now();
  if (airborne) {
    auto m = SimulateAirborneLidarMap(*site, als);
    if (!m.ok()) return ReportFailure(m.status());
    map = *m;
  } else if (photo) {
    auto m = SimulateColouredPhotogrammetryMap(*site, photo_params, &photo_stats);
    if (!m.ok()) return ReportFailure(m.status());
    colour_map = *m;
  } else if (site->aerial_cloud != nullptr) {
    map = site->aerial_cloud;
  } else {
    auto m = SimulateColouredUavMap(*site, uav);
    if (!m.ok()) return ReportFailure(m.status());
    colour_map = *m;
  }
  map_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - tm).count();
  const std::size_t map_points = map != nullptr ? map->size() : colour_map->size();
  progress.Update(2, "the robot's run");
  auto run = SimulateUgvRun(*site, run_params);
  if (!run.ok()) return ReportFailure(run.status());

  namespace fs = std::filesystem;
  const fs::path out = *a.Get("out");
  std::error_code ec;
  fs::create_directories(out / "scans", ec);
  if (ec) return ReportFailure(absl::InternalError(absl::StrCat("cannot create ", out.string())));
  const std::string map_file = (out / "map.pcd").string();
  if (absl::Status s =
          map != nullptr ? SavePcd(map_file, *map) : SaveColourPcd(map_file, *colour_map);
      !s.ok()) {
    return ReportFailure(s);
  }
  if (colour_map != nullptr) {
    // A look at the coloured map (0.2 m per pixel); informative, no reader needs it.
    auto image = RenderTopDown(*colour_map, 0.2);
    if (!image.ok()) return ReportFailure(image.status());
    if (absl::Status s = WritePng((out / "map_topdown.png").string(), *image); !s.ok()) {
      return ReportFailure(s);
    }
  }
  RunManifest manifest;
  manifest.scene = scene;
  manifest.seed = run_params.seed;
  manifest.map = "map.pcd";
  manifest.map_offset = map_offset;
  manifest.scan_spacing = run_params.spacing;
  manifest.T_map_odom = run->T_map_odom;
  std::size_t scan_points = 0;
  for (std::size_t i = 0; i < run->scans.size(); ++i) {
    progress.Update(3.0 + i, "writing the scans");
    const std::string file = absl::StrFormat("scans/scan_%04d.pcd", static_cast<int>(i));
    const auto& s = run->scans[i];
    if (s.points->empty()) {
      return ReportFailure(absl::InternalError(absl::StrCat("scan ", i, " saw nothing")));
    }
    if (absl::Status st = SavePcd((out / file).string(), *s.points); !st.ok())
      return ReportFailure(st);
    scan_points += s.points->size();
    manifest.scans.push_back({file, s.T_odom_scan, s.T_map_scan});
  }
  const LidarParams& l = run_params.lidar;
  manifest.extra["lidar"] = {{"preset", lidar_name},
                             {"channels", l.channels},
                             {"min_elevation_deg", l.min_elevation / kDeg},
                             {"max_elevation_deg", l.max_elevation / kDeg},
                             {"azimuth_step_deg", l.azimuth_step / kDeg},
                             {"max_range", l.max_range},
                             {"min_range", l.min_range},
                             {"range_noise", l.range_noise},
                             {"sensor_height", l.sensor_height}};
  manifest.extra["map_fields"] = map != nullptr ? nlohmann::json::array({"x", "y", "z"})
                                                : nlohmann::json::array({"x", "y", "z", "rgb"});
  manifest.extra["drift"] = {{"translation_per_m", run_params.drift.translation},
                             {"yaw_deg_per_m", run_params.drift.yaw / kDeg}};
  if (photo) {
    const PhotogrammetryParams& q = photo_params;
    manifest.extra["uav"] = {
        {"kind", "photogrammetry"},
        {"altitude", q.altitude},
        {"hfov_deg", q.hfov / kDeg},
        {"vfov_deg", q.vfov / kDeg},
        {"front_overlap", q.front_overlap},
        {"side_overlap", q.side_overlap},
        {"obliques", q.obliques},
        {"oblique_tilt_deg", q.oblique_tilt / kDeg},
        {"ray_spacing", q.ray_spacing},
        {"noise_base", q.noise_base},
        {"noise_per_m2", q.noise_per_m2},
        {"outlier_fraction", q.outlier_fraction},
        {"voxel", q.voxel},
        {"sun_direction", {q.sun_direction.x(), q.sun_direction.y(), q.sun_direction.z()}},
        {"ambient", q.ambient},
        {"colour_noise", q.colour_noise},
        {"stations", photo_stats.stations},
        {"images", photo_stats.images},
        {"rays", photo_stats.rays},
        {"accepted", photo_stats.accepted},
        {"inliers", photo_stats.inliers},
        {"outliers", photo_stats.outliers},
        {"seconds", map_seconds}};
  } else if (airborne) {
    manifest.extra["uav"] = {{"kind", "airborne_lidar"},
                             {"altitude", als.altitude},
                             {"line_spacing", als.line_spacing},
                             {"point_spacing", als.point_spacing},
                             {"noise", als.noise},
                             {"seconds", map_seconds}};
  } else if (site->aerial_cloud == nullptr) {
    manifest.extra["uav"] = {
        {"cameras", site->camera_positions.size()},
        {"camera_half_angle_deg", site->camera_half_angle / kDeg},
        {"ray_spacing", uav.ray_spacing},
        {"noise_base", uav.noise_base},
        {"noise_per_m2", uav.noise_per_m2},
        {"scale_error", uav.scale_error},
        {"voxel", uav.voxel},
        {"sun_direction", {uav.sun_direction.x(), uav.sun_direction.y(), uav.sun_direction.z()}},
        {"ambient", uav.ambient},
        {"colour_noise", uav.colour_noise}};
  } else {
    manifest.extra["uav"] = {{"tile", tile_path}, {"units", tile_units}};
  }
  if (!tile_scene.empty()) {
    nlohmann::json ts = {{"tile", tile_path}, {"units", tile_units}, {"kind", tile_scene}};
    if (tile_scene == "3d") {
      ts["classified_terrain"] = tile_stats.classified_terrain;
      ts["terrain_cells_filled"] = tile_stats.terrain_cells_filled;
      ts["building_cells"] = tile_stats.building_cells;
      ts["vegetation_cells"] = tile_stats.vegetation_cells;
      ts["buildings"] = tile_stats.buildings;
      ts["crowns"] = tile_stats.crowns;
      ts["trunks"] = tile_stats.trunks;
      ts["free_cells"] = tile_stats.free_cells;
      ts["void_cells"] = tile_stats.void_cells;
    }
    manifest.extra["tile_scene"] = ts;
  }
  if (absl::Status s = WriteManifest((out / "manifest.json").string(), manifest); !s.ok()) {
    return ReportFailure(s);
  }
  progress.Update(3.0 + run->scans.size(), "done");
  progress.Finish();
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf(
      "simulated %s (seed %llu): map %zu points (%.1f s), %zu scans (%zu points) in %.1f s -> %s\n",
      scene.c_str(), static_cast<unsigned long long>(run_params.seed), map_points, map_seconds,
      run->scans.size(), scan_points, secs, (out / "manifest.json").string().c_str());
  return 0;
}

}  // namespace mapalign::tools
