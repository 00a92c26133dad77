// Traversability of a fused map for a ground robot: a 2.5D grid over the xy plane with, per cell,
// the ground height, slope, step height and roughness, classed traversable / not traversable /
// unknown against the robot's limits (the geometric criteria of Wermelinger et al., "Navigation
// planning for legged robots in challenging terrain", IROS 2016; Gawel et al. Fig. 3 shows the
// classes as green / red).
//
// Ground height: per voxel column, the top of the lowest run of occupied voxels, where a gap of at
// least `robot_height` ends a run (the robot fits under what lies above: tree crowns, roofs,
// bridges); a cell's height is the highest of its columns (conservative: the robot must climb the
// highest part of a cell). Slope and roughness come from a least-squares plane z = a x + b y + c
// over the (2 slope_window + 1)^2 cells around a cell (roughness: RMS residual): heights are
// quantised to the voxel size, so a plane needs a window of a few voxel steps to be accurate (at
// 0.2 m voxels and the default 2 m window, a few degrees). The step is the largest height
// difference to a known 8-neighbour. On a plane of slope s the step between diagonal neighbours is
// cell_size * sqrt(2) * tan(s) plus one voxel of quantisation: keep max_step above that at
// max_slope (the defaults: 0.4 m cells, 25 deg -> 0.26 m, limit 0.3 m, so quantisation can flag
// slopes close to the limit).
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <vector>

#include "absl/status/statusor.h"

namespace octomap {
class OcTree;
}

namespace mapalign {

/// Robot limits and grid parameters.
struct TraversabilityParams {
  double cell_size = 0.4;             ///< grid cell edge [m] (>= the fused map's resolution)
  double max_slope_deg = 25.0;        ///< steepest slope the robot climbs [deg]
  double max_step = 0.3;              ///< highest step between neighbouring cells it climbs [m]
  double max_roughness = 0.15;        ///< RMS deviation from the local plane it tolerates [m]
  double robot_height = 1.0;          ///< clearance the robot needs under an overhang [m]
  int slope_window = 2;               ///< plane fit over cells within this many cells (5 x 5)
  int min_neighbours = 6;             ///< known cells (itself included) of that window for a plane
  std::size_t max_cells = 1'000'000;  ///< larger grids are refused (ask for a box or larger cells)
};

/// Class of one cell.
enum class CellClass : std::uint8_t { kUnknown = 0, kTraversable = 1, kNotTraversable = 2 };

/// One cell; NaN where not known.
struct TraversabilityCell {
  float ground_height = std::numeric_limits<float>::quiet_NaN();  ///< [m], map frame
  float slope_deg = std::numeric_limits<float>::quiet_NaN();      ///< [deg]
  float step = std::numeric_limits<float>::quiet_NaN();           ///< [m]
  float roughness = std::numeric_limits<float>::quiet_NaN();      ///< [m]
  CellClass cls = CellClass::kUnknown;
};

/// The grid: cell (ix, iy) covers [origin + (ix, iy) * cell_size, + cell_size) in x and y.
struct TraversabilityGrid {
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();  ///< xy of the first cell's corner [m]
  double cell_size = 0.0;                            ///< [m]
  int width = 0;                                     ///< cells along x
  int height = 0;                                    ///< cells along y
  std::vector<TraversabilityCell> cells;             ///< index ix + width * iy
  std::uint64_t version = 0;                         ///< of the fused map it was computed from
  TraversabilityParams params;                       ///< what it was computed with

  /// The cell at (ix, iy); both in range.
  const TraversabilityCell& at(int ix, int iy) const {
    return cells[static_cast<std::size_t>(ix) + static_cast<std::size_t>(width) * iy];
  }
  /// The cell holding (x, y) [m], or nullptr outside the grid.
  const TraversabilityCell* Find(double x, double y) const;
  /// Centre of cell (ix, iy) [m].
  Eigen::Vector2d Centre(int ix, int iy) const {
    return origin + cell_size * Eigen::Vector2d(ix + 0.5, iy + 0.5);
  }
  /// Cells of class `c`.
  std::size_t Count(CellClass c) const;
};

/// Checks the parameters. Errors: INVALID_ARGUMENT for non-finite or out-of-range values.
absl::Status ValidateTraversabilityParams(const TraversabilityParams& p);

/// The grid over `box` (xy extent and the z range of voxels considered; unset: the tree's
/// bounds) from the occupied voxels of `tree`. Errors: INVALID_ARGUMENT for bad parameters, an
/// empty or non-finite box, a cell smaller than a voxel or more than max_cells cells.
absl::StatusOr<TraversabilityGrid> ComputeTraversability(
    const octomap::OcTree& tree, const TraversabilityParams& params = {},
    const std::optional<Eigen::AlignedBox3d>& box = {});

}  // namespace mapalign
