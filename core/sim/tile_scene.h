// A 3-D scene from a real airborne LiDAR tile: a terrain height grid (DTM) plus building prisms and
// trees (trunk cylinder and crown boxes) derived from the points above it, so a simulated ground
// LiDAR sees trunks and the underside of crowns and drives under them. Also the ground LiDAR
// presets and a whole-tile random walk.
//
// The rule (parameters in TileSceneParams):
//  1. Terrain. Ground points: class 2 when the tile has any; otherwise the points within
//     `ground_tolerance` of a first guess made of the lowest point per `terrain_cell`, without the
//     cells more than `terrain_threshold + terrain_slope * terrain_window / 2` above a
//     morphological opening (minimum then maximum filter over `terrain_window`). Per cell holding
//     a ground point, the height at its centre of the least-squares plane through the ground
//     points of its 3 x 3 neighbourhood. Empty cells are filled (ring by ring, then relaxed to a
//     harmonic surface, so a filled hole continues the slopes around it). Noise classes (7, 18)
//     are ignored everywhere.
//  2. Objects. Points (not class 2) higher than `min_object_height` above the terrain are binned
//     per `object_cell`. A cell with >= `min_points` such points is a building cell when a
//     least-squares plane through them leaves an RMS residual <= `roof_max_rms` and at most
//     `roof_max_ground_share` of all its points lie within `ground_tolerance` of the terrain (laser
//     pulses do not reach the ground through a roof, they do through a crown); otherwise, or with
//     fewer points (at least 2), it is vegetation. Building components smaller than
//     `min_building_area` become vegetation (a flat-topped crown); then flat or sparse (<
//     min_points) cells next to a building join it, whatever their ground share, when their mean
//     height is within 2 * `roof_merge` of that building cell's (a roof's edge cell holds the
//     ground beside the wall, or only a few roof points).
//  3. Geometry. Building cells: one SceneBox per run of adjacent cells along x with roofs within
//     `roof_merge` of each other, from below the terrain to the mean roof height. Vegetation cells:
//     a crown box per cell from the crown base to the cell's highest point, the base being
//     min(lowest point, `crown_base_fraction` * top) clamped to [`crown_base_min`, top -
//     `crown_min_depth`]; a cell lower than `crown_base_min + crown_min_depth` is a bush (a box
//     from the terrain up). One trunk (SceneCylinder, terrain to half a metre into the crown) per
//     local maximum of crown height within `trunk_spacing`, at the centroid of the connected crown
//     cells within that distance of the maximum; radius `trunk_radius_per_m` * height, clamped to
//     [`trunk_radius_min`, `trunk_radius_max`].
//  4. Coverage. An object cell whose 3 x 3 neighbourhood holds fewer than `min_density` points
//     per m^2 has no data (water returns nothing, or the tile's outline ends): its terrain is only
//     a fill, marked in SiteModel::ground_void.
//  5. Path. A seeded walk from a random free cell towards random goals across the tile; a cell is
//     free when inside `border`, covered by data, its terrain slope <= `max_slope`, no building,
//     bush or trunk within `robot_clearance`, any crown above it starts higher than
//     `robot_height`, and it belongs to the largest connected area of such cells.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/cloud/io.h"
#include "core/sim/scenario.h"

namespace mapalign {

/// A LAS tile in metres, recentred as LoadCloud does, with its per-point ASPRS classes.
struct AerialTile {
  CloudPtr cloud;                                    ///< finite points [m], p_file = p + offset
  std::vector<std::uint8_t> classification;          ///< one per point of `cloud` (ground = 2)
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  ///< [m]
};

/// Reads an uncompressed LAS file with its classes, recentred as LoadCloud does with default
/// LoadOptions (same offset, same points). Errors: as ReadLas; INVALID_ARGUMENT when no point is
/// finite.
absl::StatusOr<AerialTile> LoadAerialTile(const std::string& path, LengthUnit unit);

/// Parameters of the tile-to-scene rule above (lengths in metres).
struct TileSceneParams {
  std::uint64_t seed = 1;              ///< the walk's start, goals and turns
  double terrain_cell = 2.0;           ///< terrain grid spacing [m]
  double terrain_window = 24.0;        ///< unclassified tiles: opening window (> largest roof) [m]
  double terrain_threshold = 0.8;      ///< unclassified tiles: height over the opening that is not
                                       ///< ground, at zero distance [m]
  double terrain_slope = 0.15;         ///< ... plus this much per metre of the half window [m/m]
  double object_cell = 2.0;            ///< above-ground analysis cell [m]
  double min_object_height = 2.0;      ///< lower points count as terrain or low vegetation [m]
  double ground_tolerance = 0.5;       ///< a point this close to the terrain is a ground return [m]
  int min_points = 3;                  ///< above-ground points a cell needs for the roof test
  double roof_max_rms = 0.25;          ///< plane-fit RMS residual of a roof cell [m]
  double roof_max_ground_share = 0.2;  ///< share of ground returns a roof cell may have, [0, 1]
  double min_building_area = 24.0;     ///< smaller flat components are crowns [m^2]
  double roof_merge = 0.5;             ///< roofs merged into one box when this close in height [m]
  double crown_base_min = 2.5;         ///< lowest crown base above the terrain [m]
  double crown_base_fraction = 0.45;   ///< default crown base as a fraction of the tree height
  double crown_min_depth = 1.5;        ///< thinnest crown [m]
  double trunk_spacing = 7.0;          ///< one trunk per crown maximum within this radius [m]
  double trunk_radius_per_m = 0.015;   ///< trunk radius per metre of tree height
  double trunk_radius_min = 0.12;      ///< [m]
  double trunk_radius_max = 0.45;      ///< [m]
  double min_density = 0.3;            ///< points per m^2 below which a cell has no data [1/m^2]
  // The robot's walk.
  double path_length = 400.0;       ///< [m]
  double border = 8.0;              ///< keep the walk this far from the tile's edge [m]
  double max_slope = 0.3;           ///< steepest drivable terrain (rise over run)
  double robot_clearance = 0.8;     ///< distance kept from buildings, bushes and trunks [m]
  double robot_height = 1.6;        ///< crowns lower than this above the terrain block [m]
  double min_goal_distance = 60.0;  ///< the walk's goals are at least this far apart [m]
};

/// What the rule made of a tile.
struct TileSceneStats {
  bool classified_terrain = false;  ///< terrain from class-2 points (else lowest points)
  int terrain_cells_filled = 0;     ///< terrain cells without a ground sample, filled
  int building_cells = 0;
  int vegetation_cells = 0;
  int buildings = 0;  ///< building boxes (after merging runs)
  int crowns = 0;     ///< crown and bush boxes
  int trunks = 0;
  int free_cells = 0;  ///< drivable object cells (the largest connected area)
  int void_cells = 0;  ///< object cells without data
};

/// A site from a tile following the rule above: geometry = terrain + boxes + trunks, `path` the
/// walk, `aerial_cloud` the tile itself. `classification` is empty or one class per point.
/// Errors: INVALID_ARGUMENT for an empty cloud, bad parameters, mismatched classes or a tile
/// smaller than its border; FAILED_PRECONDITION when no cell is drivable.
absl::StatusOr<SiteModel> MakeTileScene3d(const CloudPtr& cloud,
                                          const std::vector<std::uint8_t>& classification,
                                          const TileSceneParams& params = {},
                                          TileSceneStats* stats = nullptr);

/// A VLP-16-like sensor (LidarParams' defaults): 16 beams, -15..+15 deg, 45 m.
LidarParams Vlp16Lidar();
/// An HDL-32E-like sensor: 32 beams, -30.67..+10.67 deg, 0.16 deg azimuth, 70 m, 0.9 m high.
LidarParams Hdl32Lidar();
/// An OS1-64-like sensor: 64 beams, -22.5..+22.5 deg, 1024 columns, 100 m, 0.8 m high.
LidarParams Os64Lidar();
/// The preset called `name` (vlp16, hdl32, os64). Errors: INVALID_ARGUMENT for another name.
absl::StatusOr<LidarParams> LidarPreset(const std::string& name);

}  // namespace mapalign
