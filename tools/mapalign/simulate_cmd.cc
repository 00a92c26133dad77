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
#include "core/util/file.h"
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
  return WriteFileAtomically(path, *png);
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

namespace {

// What the flags ask for, checked.
struct SimulateConfig {
  std::string scene, uav_map, lidar_name;
  bool photo = false;     // a photogrammetry-like map (of a tile or a synthetic site)
  bool airborne = false;  // the outdoor site surveyed by airborne LiDAR
  UgvRunParams run;
  UavMapParams uav;
  PhotogrammetryParams photo_params;
  AirborneLidarParams als;
};

// The site and where it came from (a real tile: its file, units and how the scene was made).
struct BuiltSite {
  SiteModel site;
  Eigen::Vector3d map_offset = Eigen::Vector3d::Zero();
  std::string tile_path, tile_scene, tile_units;
  TileSceneStats tile_stats;
};

// The UAV map: a real aerial tile or an airborne survey as xyz, a simulated camera map with colour.
struct SimulatedMap {
  CloudPtr xyz;
  ColourCloudPtr colour;
  PhotogrammetryStats photo_stats;
  double seconds = 0.0;
  std::size_t size() const { return xyz != nullptr ? xyz->size() : colour->size(); }
};

// The flags into a SimulateConfig. Errors: INVALID_ARGUMENT naming the flag.
absl::StatusOr<SimulateConfig> SimulateConfigFrom(const Args& a) {
  if (!a.Has("scene") || !a.Has("out")) {
    return absl::InvalidArgumentError("--scene and --out are required");
  }
  SimulateConfig c;
  c.scene = *a.Get("scene");
  auto seed = a.GetInt("seed", 1);
  auto scans = a.GetInt("scans", 60);
  auto spacing = a.GetDouble("spacing", 0.8);
  auto scale = a.GetDouble("scale-error", 0.0);
  auto ray_spacing = a.GetDouble("uav-ray-spacing", c.scene == "indoor" ? 0.2 : 0.35);
  auto map_voxel = a.GetDouble("map-voxel", 0.1);
  auto start = a.GetDouble("start", 0.0);
  c.uav_map = a.Get("uav-map").value_or(c.scene == "outdoor" || c.scene == "indoor" ? "simulated"
                                                                                    : "lidar");
  c.photo = c.uav_map == "photogrammetry";
  if (c.uav_map == "lidar" && c.scene == "indoor") {
    return absl::InvalidArgumentError(
        "--uav-map lidar: an airborne survey sees only the hall's roof; use outdoor or a tile");
  }
  c.airborne = c.uav_map == "lidar" && c.scene == "outdoor";
  if (c.uav_map != "lidar" && c.uav_map != "photogrammetry" && c.uav_map != "simulated") {
    return absl::InvalidArgumentError(
        absl::StrCat("--uav-map: expected lidar or photogrammetry, got '", c.uav_map, "'"));
  }
  auto photo_spacing = a.GetDouble("uav-ray-spacing", c.photo_params.ray_spacing);
  auto photo_voxel = a.GetDouble("map-voxel", c.photo_params.voxel);
  auto photo_altitude = a.GetDouble("uav-altitude", c.photo_params.altitude);
  auto photo_outliers = a.GetDouble("uav-outliers", c.photo_params.outlier_fraction);
  for (const absl::Status& s :
       {seed.status(), scans.status(), spacing.status(), scale.status(), ray_spacing.status(),
        map_voxel.status(), start.status(), photo_spacing.status(), photo_voxel.status(),
        photo_altitude.status(), photo_outliers.status()}) {
    if (!s.ok()) return s;
  }
  c.lidar_name = a.Get("lidar").value_or("vlp16");
  auto lidar = LidarPreset(c.lidar_name);
  if (!lidar.ok()) return lidar.status();
  if (*seed < 0) return absl::InvalidArgumentError("--seed must be >= 0");
  if (*scans < 1 || *scans > 10000) return absl::InvalidArgumentError("--scans must be 1..10000");
  c.run.seed = static_cast<std::uint64_t>(*seed);
  c.run.scans = static_cast<int>(*scans);
  c.run.spacing = *spacing;
  c.run.start_offset = *start;
  c.run.lidar = *lidar;
  if (auto d = a.Get("drift")) {
    if (absl::Status s = ParseDrift(*d, &c.run.drift); !s.ok()) return s;
  }
  c.uav.seed = c.run.seed;
  c.uav.scale_error = *scale;
  c.uav.ray_spacing = *ray_spacing;
  c.uav.voxel = *map_voxel;
  c.photo_params.seed = c.run.seed;
  c.photo_params.ray_spacing = *photo_spacing;
  c.photo_params.voxel = *photo_voxel;
  c.photo_params.altitude = *photo_altitude;
  c.photo_params.outlier_fraction = *photo_outliers;
  c.photo_params.obliques = !a.Has("no-obliques");
  c.als.seed = c.run.seed;
  if (a.Has("uav-altitude")) c.als.altitude = *photo_altitude;
  if (a.Has("uav-ray-spacing")) c.als.point_spacing = *ray_spacing;
  return c;
}

// A site from a real tile (--tile, --tile-units, --tile-scene) into `b`.
absl::Status BuildTileSite(const Args& a, const SimulateConfig& c, BuiltSite* b) {
  const double path_length = c.run.start_offset + c.run.scans * c.run.spacing + 10.0;
  b->tile_path = a.Get("tile").value_or(MAPALIGN_DEFAULT_TILE);
  absl::StatusOr<SiteModel> site;
  if (c.scene == "autzen") {  // the tile as a height grid, read in feet
    LoadOptions lo;
    lo.las_units = LengthUnit::kFeet;
    auto tile = LoadCloud(b->tile_path, lo);
    if (!tile.ok()) return tile.status();
    b->map_offset = tile->offset;
    AerialTileSiteParams p;
    p.seed = c.run.seed;
    p.path_length = path_length;
    site = MakeAerialTileSite(tile->cloud, p);
    b->tile_scene = "height-grid";
    b->tile_units = "feet";
  } else {
    b->tile_scene = a.Get("tile-scene").value_or("3d");
    b->tile_units = a.Get("tile-units").value_or("feet");
    if (b->tile_units != "feet" && b->tile_units != "metres") {
      return absl::InvalidArgumentError("--tile-units: expected feet or metres");
    }
    auto tile = LoadAerialTile(b->tile_path,
                               b->tile_units == "feet" ? LengthUnit::kFeet : LengthUnit::kMetres);
    if (!tile.ok()) return tile.status();
    b->map_offset = tile->offset;
    if (b->tile_scene == "3d") {
      TileSceneParams p;
      p.seed = c.run.seed;
      p.path_length = path_length;
      site = MakeTileScene3d(tile->cloud, tile->classification, p, &b->tile_stats);
    } else if (b->tile_scene == "height-grid") {
      AerialTileSiteParams p;
      p.seed = c.run.seed;
      p.path_length = path_length;
      site = MakeAerialTileSite(tile->cloud, p);
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat("--tile-scene: expected 3d or height-grid, got '", b->tile_scene, "'"));
    }
  }
  if (!site.ok()) return site.status();
  b->site = *std::move(site);
  return absl::OkStatus();
}

// The site of --scene. Errors: INVALID_ARGUMENT for an unknown scene or tile flag; a tile's
// loading errors.
absl::StatusOr<BuiltSite> BuildSite(const Args& a, const SimulateConfig& c) {
  BuiltSite b;
  if (c.scene == "outdoor") {
    OutdoorSiteParams p;
    p.seed = c.run.seed;
    auto site = MakeOutdoorSite(p);
    if (!site.ok()) return site.status();
    b.site = *std::move(site);
  } else if (c.scene == "indoor") {
    IndoorSiteParams p;
    p.seed = c.run.seed;
    auto site = MakeIndoorSite(p);
    if (!site.ok()) return site.status();
    b.site = *std::move(site);
  } else if (c.scene == "autzen" || c.scene == "tile") {
    if (absl::Status s = BuildTileSite(a, c, &b); !s.ok()) return s;
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("--scene: expected outdoor, indoor, autzen or tile, got '", c.scene, "'"));
  }
  b.site.name = c.scene;
  return b;
}

// The UAV map of `site` as the config asks, timed.
absl::StatusOr<SimulatedMap> SimulateMap(const SimulateConfig& c, const SiteModel& site) {
  SimulatedMap m;
  const auto t0 = std::chrono::steady_clock::now();
  if (c.airborne) {
    auto cloud = SimulateAirborneLidarMap(site, c.als);
    if (!cloud.ok()) return cloud.status();
    m.xyz = *cloud;
  } else if (c.photo) {
    auto cloud = SimulateColouredPhotogrammetryMap(site, c.photo_params, &m.photo_stats);
    if (!cloud.ok()) return cloud.status();
    m.colour = *cloud;
  } else if (site.aerial_cloud != nullptr) {
    m.xyz = site.aerial_cloud;  // a real aerial tile is the UAV map as it is
  } else {
    auto cloud = SimulateColouredUavMap(site, c.uav);
    if (!cloud.ok()) return cloud.status();
    m.colour = *cloud;
  }
  m.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return m;
}

// DIR/map.pcd, and for a coloured map DIR/map_topdown.png (0.2 m per pixel; informative, no
// reader needs it).
absl::Status WriteMap(const std::filesystem::path& out, const SimulatedMap& m) {
  const std::string file = (out / "map.pcd").string();
  if (absl::Status s = m.xyz != nullptr ? SavePcd(file, *m.xyz) : SaveColourPcd(file, *m.colour);
      !s.ok()) {
    return s;
  }
  if (m.colour == nullptr) return absl::OkStatus();
  auto image = RenderTopDown(*m.colour, 0.2);
  if (!image.ok()) return image.status();
  return WritePng((out / "map_topdown.png").string(), *image);
}

// DIR/scans/scan_XXXX.pcd, each listed in `manifest`: the points written. Errors: INTERNAL for a
// scan that saw nothing or a file that cannot be written.
absl::StatusOr<std::size_t> WriteScans(const std::filesystem::path& out, const UgvRun& run,
                                       Progress* progress, RunManifest* manifest) {
  std::size_t points = 0;
  for (std::size_t i = 0; i < run.scans.size(); ++i) {
    progress->Update(3.0 + i, "writing the scans");
    const std::string file = absl::StrFormat("scans/scan_%04d.pcd", static_cast<int>(i));
    const auto& s = run.scans[i];
    if (s.points->empty()) return absl::InternalError(absl::StrCat("scan ", i, " saw nothing"));
    if (absl::Status st = SavePcd((out / file).string(), *s.points); !st.ok()) return st;
    points += s.points->size();
    manifest->scans.push_back({file, s.T_odom_scan, s.T_map_scan});
  }
  return points;
}

// The manifest's record of the UAV map: how it was made, with its simulator's parameters.
nlohmann::json UavExtra(const SimulateConfig& c, const BuiltSite& b, const SimulatedMap& m) {
  if (c.photo) {
    const PhotogrammetryParams& q = c.photo_params;
    const PhotogrammetryStats& st = m.photo_stats;
    return {{"kind", "photogrammetry"},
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
            {"stations", st.stations},
            {"images", st.images},
            {"rays", st.rays},
            {"accepted", st.accepted},
            {"inliers", st.inliers},
            {"outliers", st.outliers},
            {"seconds", m.seconds}};
  }
  if (c.airborne) {
    return {{"kind", "airborne_lidar"},
            {"altitude", c.als.altitude},
            {"line_spacing", c.als.line_spacing},
            {"point_spacing", c.als.point_spacing},
            {"noise", c.als.noise},
            {"seconds", m.seconds}};
  }
  if (b.site.aerial_cloud != nullptr) return {{"tile", b.tile_path}, {"units", b.tile_units}};
  const UavMapParams& u = c.uav;
  return {{"cameras", b.site.camera_positions.size()},
          {"camera_half_angle_deg", b.site.camera_half_angle / kDeg},
          {"ray_spacing", u.ray_spacing},
          {"noise_base", u.noise_base},
          {"noise_per_m2", u.noise_per_m2},
          {"scale_error", u.scale_error},
          {"voxel", u.voxel},
          {"sun_direction", {u.sun_direction.x(), u.sun_direction.y(), u.sun_direction.z()}},
          {"ambient", u.ambient},
          {"colour_noise", u.colour_noise}};
}

// The manifest's extra records: the sensor, the map's fields, the drift, the UAV map, the tile.
void FillManifestExtra(const SimulateConfig& c, const BuiltSite& b, const SimulatedMap& m,
                       RunManifest* manifest) {
  const LidarParams& l = c.run.lidar;
  manifest->extra["lidar"] = {{"preset", c.lidar_name},
                              {"channels", l.channels},
                              {"min_elevation_deg", l.min_elevation / kDeg},
                              {"max_elevation_deg", l.max_elevation / kDeg},
                              {"azimuth_step_deg", l.azimuth_step / kDeg},
                              {"max_range", l.max_range},
                              {"min_range", l.min_range},
                              {"range_noise", l.range_noise},
                              {"sensor_height", l.sensor_height}};
  manifest->extra["map_fields"] = m.xyz != nullptr ? nlohmann::json::array({"x", "y", "z"})
                                                   : nlohmann::json::array({"x", "y", "z", "rgb"});
  manifest->extra["drift"] = {{"translation_per_m", c.run.drift.translation},
                              {"yaw_deg_per_m", c.run.drift.yaw / kDeg}};
  manifest->extra["uav"] = UavExtra(c, b, m);
  if (b.tile_scene.empty()) return;
  nlohmann::json ts = {{"tile", b.tile_path}, {"units", b.tile_units}, {"kind", b.tile_scene}};
  if (b.tile_scene == "3d") {
    const TileSceneStats& t = b.tile_stats;
    ts["classified_terrain"] = t.classified_terrain;
    ts["terrain_cells_filled"] = t.terrain_cells_filled;
    ts["building_cells"] = t.building_cells;
    ts["vegetation_cells"] = t.vegetation_cells;
    ts["buildings"] = t.buildings;
    ts["crowns"] = t.crowns;
    ts["trunks"] = t.trunks;
    ts["free_cells"] = t.free_cells;
    ts["void_cells"] = t.void_cells;
  }
  manifest->extra["tile_scene"] = ts;
}

// What the closing line reports.
struct SimulateSummary {
  std::size_t map_points = 0, scans = 0, scan_points = 0;
  double map_seconds = 0.0;
  std::string manifest;
};

// The whole run into --out, its progress on `progress`.
absl::StatusOr<SimulateSummary> Simulate(const Args& a, const SimulateConfig& c,
                                         Progress* progress) {
  progress->Update(0, "building the site");
  auto built = BuildSite(a, c);
  if (!built.ok()) return built.status();
  progress->Update(1, "the UAV map");
  auto map = SimulateMap(c, built->site);
  if (!map.ok()) return map.status();
  progress->Update(2, "the robot's run");
  auto run = SimulateUgvRun(built->site, c.run);
  if (!run.ok()) return run.status();

  namespace fs = std::filesystem;
  const fs::path out = *a.Get("out");
  std::error_code ec;
  fs::create_directories(out / "scans", ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot create ", out.string()));
  if (absl::Status s = WriteMap(out, *map); !s.ok()) return s;
  RunManifest manifest;
  manifest.scene = c.scene;
  manifest.seed = c.run.seed;
  manifest.map = "map.pcd";
  manifest.map_offset = built->map_offset;
  manifest.scan_spacing = c.run.spacing;
  manifest.T_map_odom = run->T_map_odom;
  auto scan_points = WriteScans(out, *run, progress, &manifest);
  if (!scan_points.ok()) return scan_points.status();
  FillManifestExtra(c, *built, *map, &manifest);
  if (absl::Status s = WriteManifest((out / "manifest.json").string(), manifest); !s.ok()) return s;
  progress->Update(3.0 + run->scans.size(), "done");
  return SimulateSummary{map->size(), run->scans.size(), *scan_points, map->seconds,
                         (out / "manifest.json").string()};
}

}  // namespace

int SimulateCommand(const Args& a) {
  auto config = SimulateConfigFrom(a);
  if (!config.ok()) return ReportFailure(config.status());
  const auto t0 = std::chrono::steady_clock::now();
  absl::StatusOr<SimulateSummary> summary;
  {
    // On a terminal: the stage (site, UAV map, robot run, then each scan written). The line ends
    // before any message.
    Progress progress("simulating " + config->scene, 3.0 + config->run.scans, "", !a.Has("quiet"));
    summary = Simulate(a, *config, &progress);
    progress.Finish();
  }
  if (!summary.ok()) return ReportFailure(summary.status());
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf(
      "simulated %s (seed %llu): map %zu points (%.1f s), %zu scans (%zu points) in %.1f s -> %s\n",
      config->scene.c_str(), static_cast<unsigned long long>(config->run.seed), summary->map_points,
      summary->map_seconds, summary->scans, summary->scan_points, secs, summary->manifest.c_str());
  return 0;
}

}  // namespace mapalign::tools
