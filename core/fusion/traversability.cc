#include "core/fusion/traversability.h"

#include <octomap/OcTree.h>

#include <Eigen/Dense>
#include <algorithm>
#include <limits>
#include <optional>
#include <unordered_map>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"

namespace mapalign {
namespace {

constexpr std::uint32_t kKeyCentre = 32768;
constexpr int kTreeDepth = 16;

// Voxel-key range of a region: the voxels whose centre is inside, per axis.
struct KeyRange {
  std::uint32_t lo[3], hi[3];
};

// Occupied z-runs (first, last z key) per voxel column (x key << 16 | y key).
using ColumnRuns =
    std::unordered_map<std::uint32_t, std::vector<std::pair<std::uint32_t, std::uint32_t>>>;

// One known cell of a plane-fit window: offset from the centre cell [m] and ground height [m].
struct Sample {
  double x, y, z;
};

// What the plane fit of one cell needs from its window: the normal equations of z = a x + b y + c,
// the samples, the known cells, and the step to the known 8-neighbours.
struct WindowSums {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  int known = 0, near = 0;
  double step = 0.0;
  std::vector<Sample> samples;
};

// The region the grid covers: `box` (checked), else the tree's bounds; nullopt for an empty tree
// with no box.
absl::StatusOr<std::optional<Eigen::AlignedBox3d>> GridRegion(
    const octomap::OcTree& tree, const std::optional<Eigen::AlignedBox3d>& box) {
  if (box) {
    if (!box->min().allFinite() || !box->max().allFinite() ||
        (box->min().array() > box->max().array()).any()) {
      return absl::InvalidArgumentError("the bounding box is empty or not finite");
    }
    return box;
  }
  if (tree.getRoot() == nullptr) return std::nullopt;
  double x0, y0, z0, x1, y1, z1;
  tree.getMetricMin(x0, y0, z0);
  tree.getMetricMax(x1, y1, z1);
  return Eigen::AlignedBox3d(Eigen::Vector3d(x0, y0, z0), Eigen::Vector3d(x1, y1, z1));
}

// Sets the grid's origin and size over `region` and fills it with unknown cells; refuses more
// than max_cells cells.
absl::Status SizeGrid(const Eigen::AlignedBox3d& region, const TraversabilityParams& p,
                      TraversabilityGrid& grid) {
  grid.origin = region.min().head<2>();
  const Eigen::Vector2d extent = region.max().head<2>() - region.min().head<2>();
  const double wx = std::max(1.0, std::ceil(extent.x() / p.cell_size - 1e-9));
  const double wy = std::max(1.0, std::ceil(extent.y() / p.cell_size - 1e-9));
  if (wx * wy > static_cast<double>(p.max_cells)) {
    return absl::InvalidArgumentError(absl::StrCat("the grid would have ", wx * wy,
                                                   " cells, more than ", p.max_cells,
                                                   ": ask for a bounding box or larger cells"));
  }
  grid.width = static_cast<int>(wx);
  grid.height = static_cast<int>(wy);
  grid.cells.assign(static_cast<std::size_t>(grid.width) * grid.height, TraversabilityCell{});
  return absl::OkStatus();
}

// The voxel keys whose centre lies in `region`, or nullopt when there is none.
std::optional<KeyRange> RegionKeys(const Eigen::AlignedBox3d& region, double res) {
  KeyRange keys;
  for (int a = 0; a < 3; ++a) {
    const double kmin = std::max(0.0, std::ceil(region.min()[a] / res - 0.5) + kKeyCentre);
    const double kmax = std::min(65535.0, std::floor(region.max()[a] / res - 0.5) + kKeyCentre);
    if (kmin > kmax) return std::nullopt;
    keys.lo[a] = static_cast<std::uint32_t>(kmin);
    keys.hi[a] = static_cast<std::uint32_t>(kmax);
  }
  return keys;
}

// The occupied leaves of `tree` within `keys`, cut to the range, as z-runs per voxel column.
ColumnRuns OccupiedColumnRuns(const octomap::OcTree& tree, const KeyRange& keys) {
  const auto& lo = keys.lo;
  const auto& hi = keys.hi;
  ColumnRuns columns;
  const octomap::OcTreeKey klo(lo[0], lo[1], lo[2]), khi(hi[0], hi[1], hi[2]);
  for (auto it = tree.begin_leafs_bbx(klo, khi), end = tree.end_leafs_bbx(); it != end; ++it) {
    if (!tree.isNodeOccupied(*it)) continue;
    const std::uint32_t n = 1u << (kTreeDepth - it.getDepth());
    const octomap::OcTreeKey k = it.getKey();
    std::uint32_t first[3], last[3];
    bool empty = false;
    for (int a = 0; a < 3; ++a) {
      const std::uint32_t f = n > 1 ? k[a] - n / 2 : k[a];
      first[a] = std::max(f, lo[a]);
      last[a] = std::min(f + n - 1, hi[a]);
      if (first[a] > last[a]) empty = true;
    }
    if (empty) continue;
    for (std::uint32_t x = first[0]; x <= last[0]; ++x) {
      for (std::uint32_t y = first[1]; y <= last[1]; ++y) {
        columns[(x << 16) | y].emplace_back(first[2], last[2]);
      }
    }
  }
  return columns;
}

// The top z key of a column's lowest run (sorts `runs`): a gap the robot fits in ends the run.
std::uint32_t GroundTopKey(std::vector<std::pair<std::uint32_t, std::uint32_t>>& runs, double res,
                           double robot_height) {
  std::sort(runs.begin(), runs.end());
  std::uint32_t top = runs[0].second;
  for (std::size_t i = 1; i < runs.size(); ++i) {
    if (runs[i].first > top + 1 &&
        static_cast<double>(runs[i].first - top - 1) * res >= robot_height) {
      break;  // the robot fits under the rest
    }
    top = std::max(top, runs[i].second);
  }
  return top;
}

// Sets each cell's ground height to the highest ground of its columns (cells with none stay NaN).
void SetGroundHeights(ColumnRuns& columns, double res, const TraversabilityParams& p,
                      TraversabilityGrid& grid) {
  std::vector<double> top_z(grid.cells.size(), -std::numeric_limits<double>::infinity());
  for (auto& [xy, runs] : columns) {
    const std::uint32_t top = GroundTopKey(runs, res, p.robot_height);
    const double cx = (static_cast<double>(xy >> 16) - kKeyCentre + 0.5) * res;
    const double cy = (static_cast<double>(xy & 0xffffu) - kKeyCentre + 0.5) * res;
    const double fx = std::floor((cx - grid.origin.x()) / p.cell_size);
    const double fy = std::floor((cy - grid.origin.y()) / p.cell_size);
    if (fx < 0 || fy < 0 || fx >= grid.width || fy >= grid.height) continue;
    const std::size_t idx = static_cast<std::size_t>(fx) +
                            static_cast<std::size_t>(grid.width) * static_cast<std::size_t>(fy);
    // The voxel's top face: the surface lies somewhere in the voxel.
    top_z[idx] = std::max(top_z[idx], (static_cast<double>(top) - kKeyCentre + 1.0) * res);
  }
  for (std::size_t i = 0; i < grid.cells.size(); ++i) {
    if (std::isfinite(top_z[i])) grid.cells[i].ground_height = static_cast<float>(top_z[i]);
  }
}

// The plane-fit sums over the known cells within slope_window of cell (ix, iy), whose ground
// height is `centre`.
WindowSums SumWindow(const TraversabilityGrid& grid, const TraversabilityParams& p, int ix, int iy,
                     float centre) {
  const int window = (2 * p.slope_window + 1) * (2 * p.slope_window + 1);
  WindowSums s;
  s.samples.reserve(static_cast<std::size_t>(window));
  const int w = p.slope_window;
  for (int dy = -w; dy <= w; ++dy) {
    for (int dx = -w; dx <= w; ++dx) {
      const int nx = ix + dx, ny = iy + dy;
      if (nx < 0 || ny < 0 || nx >= grid.width || ny >= grid.height) continue;
      const float h = grid.at(nx, ny).ground_height;
      if (std::isnan(h)) continue;
      const Eigen::Vector3d r(dx * p.cell_size, dy * p.cell_size, 1.0);
      s.A += r * r.transpose();
      s.b += r * h;
      s.samples.push_back({r.x(), r.y(), h});
      ++s.known;
      if ((dx != 0 || dy != 0) && std::abs(dx) <= 1 && std::abs(dy) <= 1) {
        s.step = std::max(s.step, std::abs(double(h) - centre));
        ++s.near;
      }
    }
  }
  return s;
}

// Step, slope, roughness and class of cell `c` from its window sums.
void ClassifyCell(const WindowSums& s, const TraversabilityParams& p, TraversabilityCell& c) {
  if (s.near == 0) return;  // no 8-neighbour: no step, no class
  c.step = static_cast<float>(s.step);
  // A plane needs the window's xy spread in two directions.
  const Eigen::Matrix3d& A = s.A;
  const double det_xy = A(0, 0) * A(1, 1) - A(0, 1) * A(1, 0);
  if (s.known < p.min_neighbours || det_xy < 1e-6 * std::pow(p.cell_size, 4)) return;
  const Eigen::Vector3d plane = A.ldlt().solve(s.b);  // z = a x + b y + c
  c.slope_deg = static_cast<float>(std::atan(std::hypot(plane.x(), plane.y())) * 180.0 / M_PI);
  double sq = 0.0;
  for (const Sample& smp : s.samples) {
    const double e = smp.z - (plane.x() * smp.x + plane.y() * smp.y + plane.z());
    sq += e * e;
  }
  c.roughness = static_cast<float>(std::sqrt(sq / s.known));
  const bool ok =
      c.slope_deg <= p.max_slope_deg && c.step <= p.max_step && c.roughness <= p.max_roughness;
  c.cls = ok ? CellClass::kTraversable : CellClass::kNotTraversable;
}

// Plane fit, step and class of every cell with a ground height.
void ClassifyCells(const TraversabilityParams& p, TraversabilityGrid& grid) {
  for (int iy = 0; iy < grid.height; ++iy) {
    for (int ix = 0; ix < grid.width; ++ix) {
      TraversabilityCell& c =
          grid.cells[static_cast<std::size_t>(ix) + static_cast<std::size_t>(grid.width) * iy];
      if (std::isnan(c.ground_height)) continue;
      ClassifyCell(SumWindow(grid, p, ix, iy, c.ground_height), p, c);
    }
  }
}

}  // namespace

absl::StatusOr<TraversabilityGrid> ComputeTraversability(
    const octomap::OcTree& tree, const TraversabilityParams& p,
    const std::optional<Eigen::AlignedBox3d>& box) {
  if (absl::Status s = ValidateTraversabilityParams(p); !s.ok()) return s;
  const double res = tree.getResolution();
  if (p.cell_size < res * (1.0 - 1e-9)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "cell_size ", p.cell_size, " m is smaller than the map's voxels (", res, " m)"));
  }
  TraversabilityGrid grid;
  grid.cell_size = p.cell_size;
  grid.params = p;
  absl::StatusOr<std::optional<Eigen::AlignedBox3d>> region = GridRegion(tree, box);
  if (!region.ok()) return region.status();
  if (!region->has_value()) return grid;  // nothing mapped: an empty grid
  if (absl::Status s = SizeGrid(**region, p, grid); !s.ok()) return s;
  const std::optional<KeyRange> keys = RegionKeys(**region, res);
  if (!keys) return grid;  // no voxel centre in the box: all unknown
  if (tree.getRoot() == nullptr) return grid;
  ColumnRuns columns = OccupiedColumnRuns(tree, *keys);
  SetGroundHeights(columns, res, p, grid);
  ClassifyCells(p, grid);
  return grid;
}

}  // namespace mapalign
