// A photogrammetry-like UAV map of a site: multi-view-stereo sampling from a lawnmower flight with
// a nadir and four oblique cameras per station. A surface sample is kept only when at least one
// other image sees it too (ray-cast visibility), as dense matching needs two views: roofs and open
// ground come out dense, walls only where obliques (or the edges of nadir images) see them, nothing
// under a canopy or an overhang, nor where the site's source tile had no data
// (SiteModel::ground_void: water, outside the outline). Depth noise grows with range, a share of
// outliers is added, the cloud is voxel-thinned.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/sim/scenario.h"

namespace mapalign {

/// The flight, the cameras and the reconstruction's errors.
struct PhotogrammetryParams {
  std::uint64_t seed = 1;           ///< ray jitter, noise and outliers (same seed: same map)
  double altitude = 60.0;           ///< above the site's median terrain height [m]
  double hfov = 70.0 * M_PI / 180;  ///< full horizontal (across-track) field of view [rad]
  double vfov = 53.0 * M_PI / 180;  ///< full vertical (along-track) field of view [rad]
  double front_overlap = 0.8;       ///< of consecutive nadir images along a line, [0, 0.95]
  double side_overlap = 0.7;        ///< of nadir images of neighbouring lines, [0, 0.95]
  double margin = 10.0;             ///< the flight extends this far beyond the site [m]
  bool obliques = true;             ///< four oblique images per station (forward, back, sides)
  double oblique_tilt = 40.0 * M_PI / 180;  ///< their optical axis off the vertical [rad]
  /// Spacing of the sampled rays per image, on the ground at the nadir distance [m] (image pixels
  /// are finer; dense matching keeps about this many points per image).
  double ray_spacing = 1.5;
  double max_range = 160.0;            ///< matching fails farther than this [m]
  int max_checks = 8;                  ///< other images tried for the second view of a sample
  double visibility_tolerance = 0.15;  ///< a second view's hit this close to the sample counts [m]
  /// Drop samples with anything straight above them (under a crown or an overhang: in shadow,
  /// dense matching fails there; oblique views would otherwise glimpse trunks under small crowns).
  bool reject_under_cover = true;
  double noise_base = 0.02;        ///< depth noise sigma at zero range [m]
  double noise_per_m2 = 1.5e-5;    ///< ... growing with range^2 (stereo depth error) [1/m]
  double outlier_fraction = 0.01;  ///< share of outliers in the output, [0, 0.5)
  double voxel = 0.25;             ///< the inliers are thinned to this voxel [m]; 0: not thinned
  /// Colour: Lambertian shading of each surface's albedo under a fixed sun. Towards the sun.
  Eigen::Vector3d sun_direction = Eigen::Vector3d(0.35, 0.25, 0.9);
  double ambient = 0.35;       ///< light that does not depend on the normal, [0, 1]
  double colour_noise = 0.03;  ///< per-sample, per-channel sigma on the linear colour, [0, 1]
};

/// What a map run did.
struct PhotogrammetryStats {
  int stations = 0;
  int images = 0;
  std::size_t rays = 0;      ///< sampled rays, all images
  std::size_t hits = 0;      ///< rays that met a surface within max_range
  std::size_t accepted = 0;  ///< hits seen by a second image
  std::size_t inliers = 0;   ///< after thinning
  std::size_t outliers = 0;  ///< added after thinning (half uniform in the box, half on rays)
};

/// The photogrammetry-like map of `site` (its geometry and xy extent; the site's own camera poses
/// are not used). Deterministic for a seed, on any thread count. Errors: INVALID_ARGUMENT for bad
/// parameters, a site without extent, or when no sample survives.
absl::StatusOr<CloudPtr> SimulatePhotogrammetryMap(const SiteModel& site,
                                                   const PhotogrammetryParams& params = {},
                                                   PhotogrammetryStats* stats = nullptr);

/// The same map with colour: xyz bit-identical to SimulatePhotogrammetryMap's, rgb the shaded
/// albedo (8-bit sRGB) averaged per voxel, outliers in random colours. Errors as
/// SimulatePhotogrammetryMap.
absl::StatusOr<ColourCloudPtr> SimulateColouredPhotogrammetryMap(
    const SiteModel& site, const PhotogrammetryParams& params = {},
    PhotogrammetryStats* stats = nullptr);

}  // namespace mapalign
