// Search-and-rescue scenarios after Gawel et al. (Sec. V): an outdoor accident site (as
// Montelibretti), an indoor machine hall (as Dortmund) and a real aerial tile; a
// photogrammetry-like UAV map ray-cast from aerial camera poses (coloured, as photogrammetry) and a
// UGV run of rotating-LiDAR scans (xyz only) with odometry.
#pragma once

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/sim/raycast.h"

namespace mapalign {

/// A coloured cloud: PCL's packed 8-bit rgb (sRGB) beside xyz.
using ColourPointT = pcl::PointXYZRGB;
using ColourCloud = pcl::PointCloud<ColourPointT>;
using ColourCloudPtr = ColourCloud::Ptr;

/// A site: what is there, where the UGV drives and where the UAV flies.
struct SiteModel {
  std::string name;
  SceneGeometry geometry;
  std::vector<Eigen::Vector2d> path;  ///< UGV trajectory waypoints (xy, map frame) [m]
  /// Volumes no aerial camera sees by construction (the tunnel's interior, away from the portals
  /// by the camera cone's reach): the visibility contract of the UAV map.
  std::vector<SceneBox> hidden_from_uav;
  std::vector<Eigen::Vector3d> camera_positions;     ///< UAV camera centres, looking down [m]
  double camera_half_angle = 0.6;                    ///< half angle of the cone of view [rad]
  Eigen::Vector2d min_xy = Eigen::Vector2d::Zero();  ///< site extent [m]
  Eigen::Vector2d max_xy = Eigen::Vector2d::Zero();
  /// For sites made from a real cloud: that cloud is the UAV map (SimulateUavMap is not used).
  CloudPtr aerial_cloud;
  /// Optional, one per sample of geometry.ground (same index): 1 where the source tile has no
  /// data (water, outside its outline), so the ground there is only a fill; a photogrammetry-like
  /// map leaves it empty. Empty: data everywhere.
  std::vector<std::uint8_t> ground_void;
};

/// The outdoor accident site (~80 x 80 m): rolling ground, a 20 m tunnel the UGV passes through,
/// crashed cars at random tilts and yaws, rubble piles, trees, buildings, a shelter roof.
struct OutdoorSiteParams {
  std::uint64_t seed = 1;  ///< layout of cars, rubble, trees and the ground's bumps
  int cars = 10;
  int rubble_piles = 4;
  int rubble_per_pile = 35;
  int barrels = 25;
  int trees = 8;
  double camera_altitude = 30.0;    ///< above the site's mean ground [m]
  double camera_spacing = 8.0;      ///< grid of camera poses [m]
  double camera_half_angle = 0.61;  ///< [rad] (35 deg)
};
absl::StatusOr<SiteModel> MakeOutdoorSite(const OutdoorSiteParams& params = {});

/// The indoor machine hall (~100 x 20 x 10 m): walls, roof, two rows of pillars, machinery and
/// tanks beside a central aisle, a mezzanine and a crane beam (overhangs).
struct IndoorSiteParams {
  std::uint64_t seed = 1;
  int machines = 30;
  int tanks = 8;
  double camera_height = 7.5;       ///< under the 10 m roof [m]
  double camera_spacing = 5.0;      ///< [m]
  double camera_half_angle = 0.79;  ///< [rad] (45 deg)
};
absl::StatusOr<SiteModel> MakeIndoorSite(const IndoorSiteParams& params = {});

/// A site from a real aerial cloud (metres, recentred): the cloud is the UAV map; the UGV sees a
/// height grid made of it (highest point per cell, holes filled) and drives a seeded random walk
/// through cells whose height is within `max_step` of the local terrain minimum.
struct AerialTileSiteParams {
  std::uint64_t seed = 1;
  double cell = 1.5;           ///< height-grid cell [m]
  double path_length = 120.0;  ///< [m]
  double border = 25.0;        ///< keep the walk this far from the tile's edge [m]
  double max_step = 0.4;       ///< height above the local terrain that still counts as free [m]
};
absl::StatusOr<SiteModel> MakeAerialTileSite(const CloudPtr& cloud,
                                             const AerialTileSiteParams& params = {});

/// Photogrammetry-like sampling: rays from each camera pose, uniform over the ground disc of its
/// cone.
struct UavMapParams {
  std::uint64_t seed = 1;
  double ray_spacing = 0.35;   ///< per camera, ray spacing on the ground plane [m]
  double noise_base = 0.01;    ///< depth noise sigma at zero range [m]
  double noise_per_m2 = 3e-5;  ///< ... growing with range^2 (stereo depth error) [1/m]
  double scale_error = 0.0;    ///< relative scale error about the site centre (0.01: 1 %)
  double voxel = 0.1;          ///< the dense cloud is thinned to this voxel [m]; 0: not thinned
  double max_range = 80.0;     ///< [m]
  /// Colour: Lambertian shading of each surface's albedo under a fixed sun. Towards the sun (any
  /// length).
  Eigen::Vector3d sun_direction = Eigen::Vector3d(0.35, 0.25, 0.9);
  double ambient = 0.35;       ///< fraction of the light that does not depend on the normal, [0, 1]
  double colour_noise = 0.03;  ///< per-point, per-channel sigma on the shaded linear colour, [0, 1]
};
/// The map's points (xyz). Errors: INVALID_ARGUMENT for bad parameters or a site without cameras.
absl::StatusOr<CloudPtr> SimulateUavMap(const SiteModel& site, const UavMapParams& params = {});
/// The same map with colour: xyz bit-identical to SimulateUavMap's, rgb the shaded albedo (sRGB),
/// averaged per voxel. Errors as SimulateUavMap.
absl::StatusOr<ColourCloudPtr> SimulateColouredUavMap(const SiteModel& site,
                                                      const UavMapParams& params = {});
/// An airborne LiDAR survey of a site, as the tiles a drone or aircraft brings back: parallel
/// flight lines, each point the first return of a ray from the line above it, so that the map is
/// dense on roofs, crowns and open ground, sparse on walls (seen at most at the scan angle) and
/// empty under the canopy.
struct AirborneLidarParams {
  std::uint64_t seed = 1;
  double altitude = 80.0;       ///< flight height above the site's ground at its centre [m]
  double line_spacing = 40.0;   ///< between flight lines (along x) [m]
  double point_spacing = 0.75;  ///< mean spacing of the returns on the ground [m]
  double noise = 0.05;          ///< range noise sigma [m]
  double max_range = 300.0;     ///< [m]
};
/// The survey's points (xyz, map frame). Errors: INVALID_ARGUMENT for bad parameters or when no
/// ray hits the scene.
absl::StatusOr<CloudPtr> SimulateAirborneLidarMap(const SiteModel& site,
                                                  const AirborneLidarParams& params = {});
/// A surface sample and its shaded colour (linear RGB in [0, 1]).
struct ColourSample {
  Eigen::Vector3f p;    ///< [m]
  Eigen::Vector3f rgb;  ///< linear RGB in [0, 1]
};
/// Voxel centroids of `points` with their mean colour (8-bit sRGB); xyz bit-identical to
/// VoxelDownsample's on the same points. Errors: INVALID_ARGUMENT for a leaf too small.
absl::StatusOr<ColourCloudPtr> ColourVoxelDownsample(const std::vector<ColourSample>& points,
                                                     double leaf);
/// The point at `p` with linear colour `rgb` encoded as 8-bit sRGB (gamma 2.2).
ColourPointT MakeColourPoint(const Eigen::Vector3f& p, const Eigen::Vector3d& rgb);
/// Writes `cloud` as a binary PCD with fields x y z rgb (PCL's packed rgb float, as
/// pcl::PointXYZRGB). Errors: INTERNAL when the file cannot be written.
absl::Status SaveColourPcd(const std::string& path, const ColourCloud& cloud);

/// A rotating multi-beam LiDAR (defaults: a VLP-16-like sensor).
struct LidarParams {
  int channels = 16;
  double min_elevation = -15.0 * M_PI / 180.0;  ///< [rad]
  double max_elevation = 15.0 * M_PI / 180.0;   ///< [rad]
  double azimuth_step = 0.4 * M_PI / 180.0;     ///< [rad]
  double max_range = 45.0;                      ///< [m]
  double min_range = 0.5;                       ///< [m]
  double range_noise = 0.02;                    ///< sigma along the beam [m]
  double sensor_height = 0.7;                   ///< above the ground [m]
};

/// Odometry drift as a random walk per metre driven.
struct DriftParams {
  double translation = 0.0;  ///< sigma of the xy error per metre, as a fraction (0.01: 1 %)
  double yaw = 0.0;          ///< sigma of the heading error per metre [rad/m]
};

struct UgvRunParams {
  std::uint64_t seed = 1;
  int scans = 60;
  double spacing = 0.8;       ///< distance driven between scans [m]
  double start_offset = 0.0;  ///< along the path, where the first scan is taken [m]
  LidarParams lidar;
  DriftParams drift;
};

/// One scan and its poses.
struct UgvScan {
  CloudPtr points;                                                ///< in the sensor frame
  Eigen::Isometry3d T_odom_scan = Eigen::Isometry3d::Identity();  ///< odometry (with drift)
  Eigen::Isometry3d T_map_scan = Eigen::Isometry3d::Identity();   ///< ground truth
};

/// A UGV run. The odometry frame is the first scan's sensor frame, so T_map_odom = its true pose.
struct UgvRun {
  std::vector<UgvScan> scans;
  Eigen::Isometry3d T_map_odom = Eigen::Isometry3d::Identity();
};

/// Errors: INVALID_ARGUMENT for bad parameters or a path shorter than the run.
absl::StatusOr<UgvRun> SimulateUgvRun(const SiteModel& site, const UgvRunParams& params = {});

/// One sweep of `lidar` from T_map_sensor against `caster`, points in the sensor frame; `noise_key`
/// seeds the range noise (same key: same noise).
CloudPtr SimulateLidarScan(const RayCaster& caster, const Eigen::Isometry3d& T_map_sensor,
                           const LidarParams& lidar, std::uint64_t noise_key);

/// True when `p` lies inside `box`.
bool InsideBox(const SceneBox& box, const Eigen::Vector3d& p);

}  // namespace mapalign
