// PNG pictures of the fused map for the ground station: a top-down view coloured by source (UAV
// vs robot) and the traversability grid in green / red / grey (Gawel et al., Fig. 3).
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/fusion/fused_map.h"
#include "core/fusion/traversability.h"

namespace mapalign {

/// An 8-bit RGB image, row-major, top row first.
struct RgbImage {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgb;  ///< 3 * width * height bytes
};

/// PNG file bytes of `image` (libpng, default compression). Errors: INVALID_ARGUMENT for a size
/// that does not match the pixels or an empty image, INTERNAL when libpng fails.
absl::StatusOr<std::string> EncodePng(const RgbImage& image);

/// Colours of the source render.
struct SourceRenderParams {
  std::size_t max_pixels = 16'000'000;  ///< larger renders are refused (INVALID_ARGUMENT)
};

/// Top-down view of `map` over `box` (unset: the map's bounds), one pixel per voxel column, +y
/// up: the highest occupied voxel of each column in blue (UAV only) or orange (hit by a robot
/// scan), brighter when higher; columns with no occupied voxel dark grey. Errors: INVALID_ARGUMENT
/// for an empty or non-finite box or an image above max_pixels; FAILED_PRECONDITION for an empty
/// map with no box.
absl::StatusOr<RgbImage> RenderSources(const FusedMap& map,
                                       const std::optional<Eigen::AlignedBox3d>& box = {},
                                       const SourceRenderParams& params = {});

/// The grid as an image, `pixels_per_cell` square pixels per cell (1..64), +y up: traversable
/// green, not traversable red, unknown grey. Errors: INVALID_ARGUMENT for an empty grid, a bad
/// scale or more than 64 M pixels.
absl::StatusOr<RgbImage> RenderTraversability(const TraversabilityGrid& grid,
                                              int pixels_per_cell = 4);

/// How RenderPlacements draws.
struct PlacementRenderParams {
  /// Metres per pixel; 0: the longer side of the picture is at most max_side pixels.
  double cell = 0.0;
  int max_side = 1600;                  ///< [pixels], when cell is 0
  std::size_t max_pixels = 16'000'000;  ///< larger renders are refused (INVALID_ARGUMENT)
};

/// The colour RenderPlacements gives the sub-map at pose i (RGB; cycles after 6).
std::array<std::uint8_t, 3> PlacementColour(std::size_t i);

/// Top-down picture, +y up, of `map` (grey, brighter when higher) with `submap` drawn at each of
/// `poses` (T_map_submap) in PlacementColour(i), the first pose on top; the picture covers the
/// map and every placed sub-map. Errors: INVALID_ARGUMENT for an empty map or sub-map, no pose, a
/// non-finite pose, a bad cell or an image above max_pixels.
absl::StatusOr<RgbImage> RenderPlacements(const Cloud& map, const Cloud& submap,
                                          const std::vector<Eigen::Isometry3d>& poses,
                                          const PlacementRenderParams& params = {});

/// How OccupiedColumns reads a tree.
struct OccupiedColumnsParams {
  std::size_t max_points = 20'000'000;  ///< more columns are refused (RESOURCE_EXHAUSTED)
};

/// The occupied voxels of an OctoMap .bt file (`bt`, as GetOctoMap sends it) as points at their
/// centres, in the tree's frame [m]; a coarse (pruned) leaf gives one point per finest cell of its
/// top face, so a top-down picture has no holes. Errors: INVALID_ARGUMENT for an empty file,
/// DATA_LOSS when OctoMap cannot read it, RESOURCE_EXHAUSTED above max_points.
absl::StatusOr<Cloud> OccupiedVoxelCentres(const std::string& bt,
                                           const OccupiedColumnsParams& params = {});

}  // namespace mapalign
