// The traversability grid a ground robot plans on, as plain data: robot limits, per-cell ground
// height, slope, step, roughness and class (core/fusion/traversability.h computes it from a fused
// map; see there for the criteria). No point-cloud or OctoMap types, so that the robot-side client
// library can hand it out.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "absl/status/status.h"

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

}  // namespace mapalign
