// PNG pictures of the fused map for the ground station: a top-down view coloured by source (UAV
// vs robot) and the traversability grid in green / red / grey (Gawel et al., Fig. 3).
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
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

}  // namespace mapalign
