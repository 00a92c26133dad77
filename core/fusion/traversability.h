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
#include "core/types/traversability.h"

namespace octomap {
class OcTree;
}

namespace mapalign {

/// The grid over `box` (xy extent and the z range of voxels considered; unset: the tree's
/// bounds) from the occupied voxels of `tree`. Errors: INVALID_ARGUMENT for bad parameters, an
/// empty or non-finite box, a cell smaller than a voxel or more than max_cells cells.
absl::StatusOr<TraversabilityGrid> ComputeTraversability(
    const octomap::OcTree& tree, const TraversabilityParams& params = {},
    const std::optional<Eigen::AlignedBox3d>& box = {});

}  // namespace mapalign
