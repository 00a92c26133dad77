#include "core/types/traversability.h"

#include <algorithm>

namespace mapalign {

const TraversabilityCell* TraversabilityGrid::Find(double x, double y) const {
  if (cell_size <= 0) return nullptr;
  const double fx = std::floor((x - origin.x()) / cell_size);
  const double fy = std::floor((y - origin.y()) / cell_size);
  if (fx < 0 || fy < 0 || fx >= width || fy >= height) return nullptr;
  return &at(static_cast<int>(fx), static_cast<int>(fy));
}

std::size_t TraversabilityGrid::Count(CellClass c) const {
  return static_cast<std::size_t>(
      std::count_if(cells.begin(), cells.end(), [c](const auto& x) { return x.cls == c; }));
}

absl::Status ValidateTraversabilityParams(const TraversabilityParams& p) {
  auto pos = [](double v) { return std::isfinite(v) && v > 0; };
  if (!pos(p.cell_size) || p.cell_size > 100.0) {
    return absl::InvalidArgumentError("cell_size must be in (0, 100] m");
  }
  if (!pos(p.max_slope_deg) || p.max_slope_deg >= 90.0) {
    return absl::InvalidArgumentError("max_slope_deg must be in (0, 90)");
  }
  if (!pos(p.max_step)) return absl::InvalidArgumentError("max_step must be > 0 m");
  if (!pos(p.max_roughness)) return absl::InvalidArgumentError("max_roughness must be > 0 m");
  if (!pos(p.robot_height)) return absl::InvalidArgumentError("robot_height must be > 0 m");
  if (p.slope_window < 1 || p.slope_window > 10) {
    return absl::InvalidArgumentError("slope_window must be 1..10 cells");
  }
  const int window = (2 * p.slope_window + 1) * (2 * p.slope_window + 1);
  if (p.min_neighbours < 3 || p.min_neighbours > window) {
    return absl::InvalidArgumentError("min_neighbours must be 3..(2 slope_window + 1)^2");
  }
  if (p.max_cells == 0) return absl::InvalidArgumentError("max_cells must be > 0");
  return absl::OkStatus();
}

}  // namespace mapalign
