#include "core/sim/tile_scene.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/cloud/las_reader.h"
#include "core/sim/scene.h"

namespace mapalign {
namespace {

constexpr float kEmpty = -std::numeric_limits<float>::infinity();
constexpr std::uint8_t kGroundClass = 2;

bool IsNoise(std::uint8_t c) { return c == 7 || c == 18; }

// A regular xy grid of cells (cell centres at origin + i * cell).
struct CellGrid {
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();
  double cell = 1.0;
  int nx = 0, ny = 0;
  std::size_t size() const { return static_cast<std::size_t>(nx) * ny; }
  int Ix(double x) const {
    return std::clamp(static_cast<int>(std::lround((x - origin.x()) / cell)), 0, nx - 1);
  }
  int Iy(double y) const {
    return std::clamp(static_cast<int>(std::lround((y - origin.y()) / cell)), 0, ny - 1);
  }
  std::size_t At(int ix, int iy) const { return static_cast<std::size_t>(ix) + nx * iy; }
  Eigen::Vector2d Centre(int ix, int iy) const { return origin + cell * Eigen::Vector2d(ix, iy); }
};

CellGrid MakeGrid(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, double cell) {
  CellGrid g;
  g.origin = lo;
  g.cell = cell;
  g.nx = static_cast<int>(std::ceil((hi.x() - lo.x()) / cell)) + 1;
  g.ny = static_cast<int>(std::ceil((hi.y() - lo.y()) / cell)) + 1;
  return g;
}

int RingFill(const CellGrid& g, std::vector<float>* z);

// Fills kEmpty cells: first from the mean of their filled 8-neighbours, ring by ring, then
// relaxed to a harmonic surface (Laplace's equation, successive over-relaxation) with the sampled
// cells fixed, so a filled hole continues the slopes around it (a plane stays a plane). Returns how
// many cells were filled.
int FillHoles(const CellGrid& g, std::vector<float>* z) {
  const std::vector<char> known = [&] {
    std::vector<char> k(z->size());
    for (std::size_t i = 0; i < z->size(); ++i) k[i] = (*z)[i] != kEmpty;
    return k;
  }();
  const int filled = RingFill(g, z);
  if (filled == 0 || filled == static_cast<int>(z->size())) return filled;
  std::vector<double> v(z->begin(), z->end());
  constexpr double kOmega = 1.85;
  for (int iter = 0; iter < 400; ++iter) {
    double change = 0;
    for (int iy = 0; iy < g.ny; ++iy) {
      for (int ix = 0; ix < g.nx; ++ix) {
        const std::size_t k = g.At(ix, iy);
        if (known[k]) continue;
        // Neighbours beyond the grid's edge mirror this cell (zero slope across the edge).
        const double sum = (ix > 0 ? v[k - 1] : v[k]) + (ix + 1 < g.nx ? v[k + 1] : v[k]) +
                           (iy > 0 ? v[k - g.nx] : v[k]) + (iy + 1 < g.ny ? v[k + g.nx] : v[k]);
        const int n = 4;
        const double d = kOmega * (sum / n - v[k]);
        v[k] += d;
        change = std::max(change, std::abs(d));
      }
    }
    if (change < 1e-4) break;
  }
  for (std::size_t k = 0; k < v.size(); ++k) (*z)[k] = static_cast<float>(v[k]);
  return filled;
}

// The first fill: ring by ring from the mean of filled 8-neighbours; returns how many.
int RingFill(const CellGrid& g, std::vector<float>* z) {
  int filled = 0;
  for (bool changed = true; changed;) {
    changed = false;
    std::vector<float> next = *z;
    for (int iy = 0; iy < g.ny; ++iy) {
      for (int ix = 0; ix < g.nx; ++ix) {
        if ((*z)[g.At(ix, iy)] != kEmpty) continue;
        double sum = 0;
        int n = 0;
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            const int jx = ix + dx, jy = iy + dy;
            if (jx < 0 || jy < 0 || jx >= g.nx || jy >= g.ny) continue;
            const float v = (*z)[g.At(jx, jy)];
            if (v != kEmpty) {
              sum += v;
              ++n;
            }
          }
        }
        if (n > 0) {
          next[g.At(ix, iy)] = static_cast<float>(sum / n);
          changed = true;
          ++filled;
        }
      }
    }
    z->swap(next);
  }
  return filled;
}

// Separable min (or max) filter over a (2w+1)^2 window, ignoring kEmpty cells.
std::vector<float> WindowFilter(const CellGrid& g, const std::vector<float>& z, int w,
                                bool take_min) {
  const float none = take_min ? std::numeric_limits<float>::infinity() : kEmpty;
  const auto pick = [take_min](float a, float b) {
    return take_min ? std::min(a, b) : std::max(a, b);
  };
  std::vector<float> rows(z.size(), none), out(z.size(), none);
  for (int iy = 0; iy < g.ny; ++iy) {
    for (int ix = 0; ix < g.nx; ++ix) {
      float m = none;
      for (int jx = std::max(0, ix - w); jx <= std::min(g.nx - 1, ix + w); ++jx) {
        const float v = z[g.At(jx, iy)];
        if (v != kEmpty) m = pick(m, v);
      }
      rows[g.At(ix, iy)] = m;
    }
  }
  for (int iy = 0; iy < g.ny; ++iy) {
    for (int ix = 0; ix < g.nx; ++ix) {
      float m = none;
      for (int jy = std::max(0, iy - w); jy <= std::min(g.ny - 1, iy + w); ++jy) {
        const float v = rows[g.At(ix, jy)];
        if (std::isfinite(v)) m = pick(m, v);
      }
      out[g.At(ix, iy)] = m;
    }
  }
  return out;
}

// Terrain heights at the centres of `g` from the points where `ground` is set: per cell that holds
// one, the least-squares plane through the ground points of its 3 x 3 neighbourhood, evaluated at
// the centre (a cell's mean would be biased on slopes by where its points happen to lie); the mean
// when the neighbourhood is degenerate. Cells without a ground point stay kEmpty.
std::vector<float> FitGround(const Cloud& cloud, const std::vector<char>& ground,
                             const CellGrid& g) {
  std::vector<std::vector<std::uint32_t>> in_cell(g.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    if (ground[i])
      in_cell[g.At(g.Ix(cloud[i].x), g.Iy(cloud[i].y))].push_back(static_cast<std::uint32_t>(i));
  }
  std::vector<float> z(g.size(), kEmpty);
  for (int iy = 0; iy < g.ny; ++iy) {
    for (int ix = 0; ix < g.nx; ++ix) {
      if (in_cell[g.At(ix, iy)].empty()) continue;
      const Eigen::Vector2d c = g.Centre(ix, iy);
      Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
      Eigen::Vector3d b = Eigen::Vector3d::Zero();
      double sum = 0;
      int n = 0;
      for (int jy = std::max(0, iy - 1); jy <= std::min(g.ny - 1, iy + 1); ++jy) {
        for (int jx = std::max(0, ix - 1); jx <= std::min(g.nx - 1, ix + 1); ++jx) {
          for (const std::uint32_t i : in_cell[g.At(jx, jy)]) {
            const Eigen::Vector3d r(1.0, cloud[i].x - c.x(), cloud[i].y - c.y());
            A += r * r.transpose();
            b += r * cloud[i].z;
            sum += cloud[i].z;
            ++n;
          }
        }
      }
      const Eigen::LDLT<Eigen::Matrix3d> ldlt(A);
      const double det = A.determinant();
      const double v =
          n >= 6 && det > 1e-6 * std::pow(g.cell, 4) * n * n * n ? ldlt.solve(b)(0) : sum / n;
      z[g.At(ix, iy)] = static_cast<float>(v);
    }
  }
  return z;
}

// The terrain heights per cell of `g` (filled), from class-2 points or, without any, from the
// points near a first guess made of the lowest points that survive the opening test.
std::vector<float> MakeTerrain(const Cloud& cloud, const std::vector<std::uint8_t>& cls,
                               const CellGrid& g, const TileSceneParams& p, TileSceneStats* st) {
  bool classified = false;
  for (const std::uint8_t c : cls) classified = classified || c == kGroundClass;
  st->classified_terrain = classified;
  std::vector<char> ground(cloud.size(), 0);
  if (classified) {
    for (std::size_t i = 0; i < cloud.size(); ++i) ground[i] = cls[i] == kGroundClass;
  } else {
    std::vector<float> z(g.size(), kEmpty);
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      if (!cls.empty() && IsNoise(cls[i])) continue;
      float& v = z[g.At(g.Ix(cloud[i].x), g.Iy(cloud[i].y))];
      v = v == kEmpty ? cloud[i].z : std::min(v, cloud[i].z);
    }
    const int w = std::max(1, static_cast<int>(std::lround(0.5 * p.terrain_window / g.cell)));
    const std::vector<float> opened = WindowFilter(g, WindowFilter(g, z, w, true), w, false);
    const double limit = p.terrain_threshold + p.terrain_slope * 0.5 * p.terrain_window;
    for (std::size_t k = 0; k < z.size(); ++k) {
      if (z[k] != kEmpty && std::isfinite(opened[k]) && z[k] - opened[k] > limit) z[k] = kEmpty;
    }
    FillHoles(g, &z);
    HeightGrid guess;
    guess.origin = g.origin;
    guess.cell = g.cell;
    guess.nx = g.nx;
    guess.ny = g.ny;
    guess.z = std::move(z);
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      if (!cls.empty() && IsNoise(cls[i])) continue;
      ground[i] =
          std::abs(cloud[i].z - guess.HeightAt(cloud[i].x, cloud[i].y)) <= p.ground_tolerance;
    }
  }
  std::vector<float> z = FitGround(cloud, ground, g);
  st->terrain_cells_filled = FillHoles(g, &z);
  return z;
}

// Above-ground points of one object cell.
struct ObjectCell {
  std::vector<Eigen::Vector3d> pts;  // x, y, height above terrain
  int total = 0;                     // every point of the cell (ground returns included)
  int ground = 0;                    // within ground_tolerance of the terrain
  double top = 0, low = 0;           // highest / lowest above-ground height [m]
};

// RMS residual of the least-squares plane z = a x + b y + c through `pts` (heights).
double PlaneRms(const std::vector<Eigen::Vector3d>& pts) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& q : pts) mean += q;
  mean /= static_cast<double>(pts.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& q : pts) cov += (q - mean) * (q - mean).transpose();
  cov /= static_cast<double>(pts.size());
  // The smallest eigenvalue: the variance along the plane's normal.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
  return std::sqrt(std::max(0.0, es.eigenvalues()(0)));
}

enum class Kind : std::uint8_t { kNone, kBuilding, kVegetation };

// Labels 8-connected components of cells where `in` is true; returns the size of each label.
std::vector<int> Components(const CellGrid& g, const std::vector<char>& in,
                            std::vector<int>* label) {
  label->assign(g.size(), -1);
  std::vector<int> sizes;
  std::vector<std::size_t> stack;
  for (std::size_t s = 0; s < g.size(); ++s) {
    if (!in[s] || (*label)[s] >= 0) continue;
    const int id = static_cast<int>(sizes.size());
    sizes.push_back(0);
    stack.push_back(s);
    (*label)[s] = id;
    while (!stack.empty()) {
      const std::size_t k = stack.back();
      stack.pop_back();
      ++sizes[id];
      const int ix = static_cast<int>(k % g.nx), iy = static_cast<int>(k / g.nx);
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int jx = ix + dx, jy = iy + dy;
          if (jx < 0 || jy < 0 || jx >= g.nx || jy >= g.ny) continue;
          const std::size_t j = g.At(jx, jy);
          if (in[j] && (*label)[j] < 0) {
            (*label)[j] = id;
            stack.push_back(j);
          }
        }
      }
    }
  }
  return sizes;
}

// MakeTileScene3d's input checks: a cloud, one class per point (or none), sane parameters.
absl::Status CheckTileSceneInputs(const CloudPtr& cloud,
                                  const std::vector<std::uint8_t>& classification,
                                  const TileSceneParams& p) {
  if (cloud == nullptr || cloud->empty())
    return absl::InvalidArgumentError("tile scene: empty cloud");
  if (!classification.empty() && classification.size() != cloud->size()) {
    return absl::InvalidArgumentError("tile scene: one class per point expected");
  }
  if (!(p.terrain_cell > 0) || !(p.object_cell > 0) || !(p.terrain_window > 0) ||
      p.terrain_threshold < 0 || p.terrain_slope < 0 || !(p.min_object_height > 0) ||
      p.ground_tolerance < 0 || p.min_points < 3 || p.roof_max_rms < 0 ||
      !(p.roof_max_ground_share >= 0 && p.roof_max_ground_share <= 1) || p.min_building_area < 0 ||
      p.roof_merge < 0 || p.crown_base_min < 0 || !(p.crown_base_fraction > 0) ||
      !(p.crown_base_fraction < 1) || !(p.crown_min_depth > 0) || !(p.trunk_spacing > 0) ||
      !(p.trunk_radius_min > 0) || p.trunk_radius_max < p.trunk_radius_min ||
      p.trunk_radius_per_m < 0 || !(p.path_length > 0) || p.border < 0 || !(p.max_slope > 0) ||
      p.robot_clearance < 0 || p.robot_height < 0 || p.min_goal_distance < 0 || p.min_density < 0) {
    return absl::InvalidArgumentError("tile scene: bad parameters");
  }
  return absl::OkStatus();
}

// The terrain height grid over `tg`, filled, coloured as grass and soil.
HeightGrid TerrainGrid(const Cloud& cloud, const std::vector<std::uint8_t>& cls, const CellGrid& tg,
                       const TileSceneParams& p, TileSceneStats* st) {
  HeightGrid ground;
  ground.origin = tg.origin;
  ground.cell = tg.cell;
  ground.nx = tg.nx;
  ground.ny = tg.ny;
  ground.z = MakeTerrain(cloud, cls, tg, p, st);
  ground.albedo.assign(ground.z.size(), Eigen::Vector3f(0.30f, 0.33f, 0.20f));  // grass and soil
  return ground;
}

// The points (noise classes dropped) binned per object cell of `og`, with their height above the
// terrain; ground returns and low points are counted but not kept.
std::vector<ObjectCell> BinObjectCells(const Cloud& cloud, const std::vector<std::uint8_t>& cls,
                                       const HeightGrid& ground, const CellGrid& og,
                                       const TileSceneParams& p) {
  std::vector<ObjectCell> cells(og.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    if (!cls.empty() && IsNoise(cls[i])) continue;
    const auto& q = cloud[i];
    const double h = q.z - ground.HeightAt(q.x, q.y);
    ObjectCell& c = cells[og.At(og.Ix(q.x), og.Iy(q.y))];
    ++c.total;
    if (std::abs(h) <= p.ground_tolerance) ++c.ground;
    if ((!cls.empty() && cls[i] == kGroundClass) || h <= p.min_object_height) continue;
    if (c.pts.empty()) c.low = c.top = h;
    c.low = std::min(c.low, h);
    c.top = std::max(c.top, h);
    c.pts.emplace_back(q.x, q.y, h);
  }
  return cells;
}

// What the steps after binning read: the object grid and its cells, the terrain, the parameters.
struct TileObjects {
  const CellGrid& og;
  const std::vector<ObjectCell>& cells;
  const HeightGrid& ground;
  const TileSceneParams& p;
};

// Each object cell's kind, and whether a plane fits its points (flat).
struct CellKinds {
  std::vector<Kind> kind;
  std::vector<char> flat;
};

// The roof test per cell: flat with few ground returns is a building, any other cell with at least
// two above-ground points vegetation.
CellKinds RoofTest(const std::vector<ObjectCell>& cells, const TileSceneParams& p) {
  CellKinds r{std::vector<Kind>(cells.size(), Kind::kNone), std::vector<char>(cells.size(), 0)};
  for (std::size_t k = 0; k < cells.size(); ++k) {
    const ObjectCell& c = cells[k];
    if (c.pts.size() < 2) continue;
    r.flat[k] = static_cast<int>(c.pts.size()) >= p.min_points && PlaneRms(c.pts) <= p.roof_max_rms;
    const bool roof = r.flat[k] && c.ground <= p.roof_max_ground_share * c.total;
    r.kind[k] = roof ? Kind::kBuilding : Kind::kVegetation;
  }
  return r;
}

// Building components smaller than min_building_area become vegetation (a flat-topped crown).
void DemoteSmallBuildings(const CellGrid& og, const TileSceneParams& p, std::vector<Kind>* kind) {
  std::vector<char> in(og.size());
  for (std::size_t k = 0; k < og.size(); ++k) in[k] = (*kind)[k] == Kind::kBuilding;
  std::vector<int> label;
  const std::vector<int> sizes = Components(og, in, &label);
  const double cell_area = p.object_cell * p.object_cell;
  for (std::size_t k = 0; k < og.size(); ++k) {
    if (label[k] >= 0 && sizes[label[k]] * cell_area < p.min_building_area) {
      (*kind)[k] = Kind::kVegetation;
    }
  }
}

// Mean absolute height of a cell's points: the terrain under each plus its height above it.
double MeanHeight(const ObjectCell& c, const HeightGrid& ground) {
  double sum = 0;
  for (const auto& q : c.pts) sum += q.z() + ground.HeightAt(q.x(), q.y());
  return sum / static_cast<double>(c.pts.size());
}

// A roof's edge cells also hold the ground beside the wall, or only a few roof points: flat or
// sparse vegetation cells next to a building join it when their mean height is within twice
// roof_merge of its cell's (the neighbours' kinds as they were before this step).
void MergeRoofEdges(const TileObjects& t, const std::vector<char>& flat, std::vector<Kind>* kind) {
  const CellGrid& og = t.og;
  const std::vector<Kind> before = *kind;
  for (int iy = 0; iy < og.ny; ++iy) {
    for (int ix = 0; ix < og.nx; ++ix) {
      const std::size_t k = og.At(ix, iy);
      if (before[k] != Kind::kVegetation) continue;
      if (!flat[k] && static_cast<int>(t.cells[k].pts.size()) >= t.p.min_points) continue;
      const double zk = MeanHeight(t.cells[k], t.ground);
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int jx = ix + dx, jy = iy + dy;
          if (jx < 0 || jy < 0 || jx >= og.nx || jy >= og.ny) continue;
          const std::size_t j = og.At(jx, jy);
          if (before[j] == Kind::kBuilding &&
              std::abs(MeanHeight(t.cells[j], t.ground) - zk) <= 2 * t.p.roof_merge) {
            (*kind)[k] = Kind::kBuilding;
          }
        }
      }
    }
  }
}

// Terrain minimum under a cell's footprint, `half` either side of `c` (so prisms and bushes reach
// into the ground).
double FootprintMin(const HeightGrid& ground, const Eigen::Vector2d& c, double half) {
  double m = std::numeric_limits<double>::infinity();
  for (const double dx : {-half, 0.0, half}) {
    for (const double dy : {-half, 0.0, half}) {
      m = std::min(m, ground.HeightAt(c.x() + dx, c.y() + dy));
    }
  }
  return m;
}

// One box per run along x of building cells whose roofs stay within roof_merge of the run's mean,
// from half a metre below the footprint's terrain to the mean roof; the run's cells become blocked.
void AddBuildingBoxes(const TileObjects& t, const std::vector<Kind>& kind,
                      std::vector<SceneBox>* boxes, std::vector<char>* blocked,
                      TileSceneStats* st) {
  const CellGrid& og = t.og;
  const double half = 0.5 * t.p.object_cell;
  const Eigen::Vector3f roof_albedo(0.45f, 0.44f, 0.42f);
  for (int iy = 0; iy < og.ny; ++iy) {
    for (int ix = 0; ix < og.nx;) {
      const std::size_t k = og.At(ix, iy);
      if (kind[k] != Kind::kBuilding) {
        ++ix;
        continue;
      }
      // Mean absolute roof height: terrain under the cell plus the mean height of its points.
      double roof_sum = MeanHeight(t.cells[k], t.ground),
             base = FootprintMin(t.ground, og.Centre(ix, iy), half);
      int n = 1;
      int jx = ix + 1;
      for (; jx < og.nx; ++jx) {
        const std::size_t j = og.At(jx, iy);
        if (kind[j] != Kind::kBuilding) break;
        const double r = MeanHeight(t.cells[j], t.ground);
        if (std::abs(r - roof_sum / n) > t.p.roof_merge) break;
        roof_sum += r;
        ++n;
        base = std::min(base, FootprintMin(t.ground, og.Centre(jx, iy), half));
      }
      const double roof = roof_sum / n;
      base -= 0.5;
      const Eigen::Vector2d c0 = og.Centre(ix, iy), c1 = og.Centre(jx - 1, iy);
      SceneBox b;
      b.T_world_box.translation() =
          Eigen::Vector3d(0.5 * (c0.x() + c1.x()), c0.y(), 0.5 * (base + roof));
      b.half_extents = Eigen::Vector3d(0.5 * (c1.x() - c0.x()) + half, half, 0.5 * (roof - base));
      b.albedo = roof_albedo;
      boxes->push_back(b);
      ++st->buildings;
      for (int m = ix; m < jx; ++m) (*blocked)[og.At(m, iy)] = 1;
      st->building_cells += n;
      ix = jx;
    }
  }
}

// A crown box per vegetation cell, from its crown base to its top, or a bush from the terrain up
// when the cell is too low for a crown. Bushes and crowns lower than robot_height become blocked.
// Returns each cell's crown base above the terrain (0: no crown).
std::vector<double> AddCrownBoxes(const TileObjects& t, const std::vector<Kind>& kind,
                                  std::vector<SceneBox>* boxes, std::vector<char>* blocked,
                                  TileSceneStats* st) {
  const CellGrid& og = t.og;
  const TileSceneParams& p = t.p;
  const double half = 0.5 * p.object_cell;
  const Eigen::Vector3f leaf_albedo(0.14f, 0.30f, 0.10f);
  std::vector<double> crown_base(og.size(), 0.0);
  for (int iy = 0; iy < og.ny; ++iy) {
    for (int ix = 0; ix < og.nx; ++ix) {
      const std::size_t k = og.At(ix, iy);
      if (kind[k] != Kind::kVegetation) continue;
      ++st->vegetation_cells;
      const ObjectCell& c = t.cells[k];
      const Eigen::Vector2d xy = og.Centre(ix, iy);
      const double g0 = t.ground.HeightAt(xy.x(), xy.y());
      double base_h;
      if (c.top < p.crown_base_min + p.crown_min_depth) {
        base_h = FootprintMin(t.ground, xy, half) - g0 - 0.3;  // a bush: solid from the ground up
        (*blocked)[k] = 1;
      } else {
        base_h = std::min(c.low, p.crown_base_fraction * c.top);
        base_h = std::clamp(base_h, p.crown_base_min, c.top - p.crown_min_depth);
        crown_base[k] = base_h;
        if (base_h < p.robot_height) (*blocked)[k] = 1;
      }
      SceneBox b;
      b.T_world_box.translation() = Eigen::Vector3d(xy.x(), xy.y(), g0 + 0.5 * (base_h + c.top));
      b.half_extents = Eigen::Vector3d(half, half, 0.5 * (c.top - base_h));
      b.albedo = leaf_albedo;
      boxes->push_back(b);
      ++st->crowns;
    }
  }
  return crown_base;
}

// Trunks at crown maxima, suppressed within trunk_spacing; each placed at the centroid of its
// component's crown cells within that distance (a crown's highest cell is seldom its centre), from
// below the terrain to half a metre into the crown. Returns the trunks' xy.
std::vector<Eigen::Vector2d> AddTrunks(const TileObjects& t, const std::vector<double>& crown_base,
                                       std::vector<SceneCylinder>* cylinders, TileSceneStats* st) {
  const CellGrid& og = t.og;
  const TileSceneParams& p = t.p;
  const Eigen::Vector3f bark_albedo(0.28f, 0.19f, 0.11f);
  std::vector<int> crown_label;
  {
    std::vector<char> in(og.size());
    for (std::size_t k = 0; k < og.size(); ++k) in[k] = crown_base[k] > 0;
    Components(og, in, &crown_label);
  }
  const double rr = p.trunk_spacing / p.object_cell;
  const int r = static_cast<int>(std::ceil(rr));
  std::vector<Eigen::Vector2d> trunks;
  for (int iy = 0; iy < og.ny; ++iy) {
    for (int ix = 0; ix < og.nx; ++ix) {
      const std::size_t k = og.At(ix, iy);
      if (crown_base[k] <= 0) continue;
      const double top = t.cells[k].top;
      bool is_max = true;
      Eigen::Vector2d sum = Eigen::Vector2d::Zero();
      int n = 0;
      for (int dy = -r; dy <= r && is_max; ++dy) {
        for (int dx = -r; dx <= r && is_max; ++dx) {
          const int jx = ix + dx, jy = iy + dy;
          if (jx < 0 || jy < 0 || jx >= og.nx || jy >= og.ny) continue;
          if (dx * dx + dy * dy > rr * rr) continue;
          const std::size_t j = og.At(jx, jy);
          if (crown_base[j] <= 0) continue;
          // Ties go to the earlier cell in scan order, so each plateau gets one trunk.
          if (t.cells[j].top > top || (t.cells[j].top == top && j < k)) is_max = false;
          if (crown_label[j] == crown_label[k]) {
            sum += og.Centre(jx, jy);
            ++n;
          }
        }
      }
      if (!is_max) continue;
      const Eigen::Vector2d xy = sum / n;
      const std::size_t kc = og.At(og.Ix(xy.x()), og.Iy(xy.y()));
      const double base_h = crown_base[kc] > 0 ? crown_base[kc] : crown_base[k];
      const double g0 = t.ground.HeightAt(xy.x(), xy.y());
      SceneCylinder c;
      c.base = Eigen::Vector3d(xy.x(), xy.y(), FootprintMin(t.ground, xy, 0.5) - 0.3);
      c.radius = std::clamp(p.trunk_radius_per_m * top, p.trunk_radius_min, p.trunk_radius_max);
      c.height = g0 + base_h + 0.5 - c.base.z();
      c.albedo = bark_albedo;
      cylinders->push_back(c);
      trunks.push_back(xy);
      ++st->trunks;
    }
  }
  return trunks;
}

// The object cells with data, their 3 x 3 neighbourhood holding at least min_density points per
// m^2; counts the others as void.
std::vector<char> CoveredCells(const TileObjects& t, TileSceneStats* st) {
  const CellGrid& og = t.og;
  std::vector<char> covered(og.size(), 0);
  for (int iy = 0; iy < og.ny; ++iy) {
    for (int ix = 0; ix < og.nx; ++ix) {
      int n = 0;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int jx = std::clamp(ix + dx, 0, og.nx - 1), jy = std::clamp(iy + dy, 0, og.ny - 1);
          n += t.cells[og.At(jx, jy)].total;
        }
      }
      covered[og.At(ix, iy)] = n >= t.p.min_density * 9 * t.p.object_cell * t.p.object_cell;
      st->void_cells += !covered[og.At(ix, iy)];
    }
  }
  return covered;
}

// Per terrain cell of `tg`, whether the object cell at its centre has no data.
std::vector<std::uint8_t> GroundVoid(const CellGrid& tg, const CellGrid& og,
                                     const std::vector<char>& covered) {
  std::vector<std::uint8_t> ground_void(tg.size());
  for (int iy = 0; iy < tg.ny; ++iy) {
    for (int ix = 0; ix < tg.nx; ++ix) {
      const Eigen::Vector2d xy = tg.Centre(ix, iy);
      ground_void[tg.At(ix, iy)] = !covered[og.At(og.Ix(xy.x()), og.Iy(xy.y()))];
    }
  }
  return ground_void;
}

// The cells the robot may stand on: inside the border, covered, terrain slope at most max_slope,
// and no blocked cell within robot_clearance.
std::vector<char> ClearCells(const TileObjects& t, const XyBounds& bounds,
                             const std::vector<char>& covered, const std::vector<char>& blocked) {
  const CellGrid& og = t.og;
  const TileSceneParams& p = t.p;
  const Eigen::Vector2d lo = bounds.lo, hi = bounds.hi;
  const double half = 0.5 * p.object_cell;
  std::vector<char> free(og.size(), 0);
  const int cr = static_cast<int>(std::ceil((p.robot_clearance + half) / p.object_cell));
  for (int iy = 0; iy < og.ny; ++iy) {
    for (int ix = 0; ix < og.nx; ++ix) {
      const Eigen::Vector2d xy = og.Centre(ix, iy);
      if (xy.x() < lo.x() + p.border || xy.y() < lo.y() + p.border || xy.x() > hi.x() - p.border ||
          xy.y() > hi.y() - p.border || !covered[og.At(ix, iy)]) {
        continue;
      }
      const double e = p.object_cell;
      const double gx =
          (t.ground.HeightAt(xy.x() + e, xy.y()) - t.ground.HeightAt(xy.x() - e, xy.y())) / (2 * e);
      const double gy =
          (t.ground.HeightAt(xy.x(), xy.y() + e) - t.ground.HeightAt(xy.x(), xy.y() - e)) / (2 * e);
      if (std::hypot(gx, gy) > p.max_slope) continue;
      bool ok = true;
      for (int dy = -cr; dy <= cr && ok; ++dy) {
        for (int dx = -cr; dx <= cr && ok; ++dx) {
          const int jx = ix + dx, jy = iy + dy;
          if (jx < 0 || jy < 0 || jx >= og.nx || jy >= og.ny) continue;
          const Eigen::Vector2d d = og.Centre(jx, jy) - xy;
          // Distance from this cell's centre to the other cell's square.
          const double ddx = std::max(0.0, std::abs(d.x()) - half);
          const double ddy = std::max(0.0, std::abs(d.y()) - half);
          if (blocked[og.At(jx, jy)] && std::hypot(ddx, ddy) < p.robot_clearance) ok = false;
        }
      }
      free[og.At(ix, iy)] = ok;
    }
  }
  return free;
}

// No cell is free whose centre is within robot_clearance, the thickest trunk's radius and half a
// cell of a trunk.
void ClearTrunks(const TileObjects& t, const std::vector<Eigen::Vector2d>& trunks,
                 std::vector<char>* free) {
  const CellGrid& og = t.og;
  const TileSceneParams& p = t.p;
  const double half = 0.5 * p.object_cell;
  for (const Eigen::Vector2d& q : trunks) {
    const int c = static_cast<int>(std::ceil((p.robot_clearance + 0.5) / p.object_cell)) + 1;
    for (int dy = -c; dy <= c; ++dy) {
      for (int dx = -c; dx <= c; ++dx) {
        const int jx = og.Ix(q.x()) + dx, jy = og.Iy(q.y()) + dy;
        if (jx < 0 || jy < 0 || jx >= og.nx || jy >= og.ny) continue;
        if ((og.Centre(jx, jy) - q).norm() < p.robot_clearance + p.trunk_radius_max + half) {
          (*free)[og.At(jx, jy)] = 0;
        }
      }
    }
  }
}

// Only the largest connected free area stays free: the robot cannot reach islands (e.g. a patch of
// water returns) nor start on one.
void KeepLargestArea(const CellGrid& og, std::vector<char>* free) {
  std::vector<int> label;
  const std::vector<int> sizes = Components(og, *free, &label);
  const int biggest =
      static_cast<int>(std::max_element(sizes.begin(), sizes.end()) - sizes.begin());
  for (std::size_t k = 0; k < og.size(); ++k) (*free)[k] = (*free)[k] && label[k] == biggest;
}

// The drivable object cells: a mask over the grid and their indices in scan order.
struct FreeArea {
  std::vector<char> mask;
  std::vector<std::size_t> cells;
};

// The free area: the clear cells but those near a trunk, only the largest connected area of them.
FreeArea MakeFreeArea(const TileObjects& t, const XyBounds& bounds,
                      const std::vector<char>& covered, const std::vector<char>& blocked,
                      const std::vector<Eigen::Vector2d>& trunks) {
  FreeArea area;
  area.mask = ClearCells(t, bounds, covered, blocked);
  ClearTrunks(t, trunks, &area.mask);
  KeepLargestArea(t.og, &area.mask);
  for (std::size_t k = 0; k < t.og.size(); ++k) {
    if (area.mask[k]) area.cells.push_back(k);
  }
  return area;
}

// FanStep's free test for the walk: whether a point lies on a free cell (off the grid: no).
struct OnFreeCell {
  const CellGrid& og;
  const std::vector<char>& free;
  double half;  // half an object cell [m]

  bool operator()(const Eigen::Vector2d& q) const {
    if (q.x() < og.origin.x() - half || q.y() < og.origin.y() - half) return false;
    const int ix = static_cast<int>(std::lround((q.x() - og.origin.x()) / og.cell));
    const int iy = static_cast<int>(std::lround((q.y() - og.origin.y()) / og.cell));
    if (ix < 0 || iy < 0 || ix >= og.nx || iy >= og.ny) return false;
    return free[og.At(ix, iy)] != 0;
  }
};

// The centre of a free cell drawn uniformly from `cells` (one draw of `unit`).
Eigen::Vector2d RandomFreeCell(const CellGrid& og, const std::vector<std::size_t>& cells,
                               std::mt19937_64& rng, std::uniform_real_distribution<double>& unit) {
  const std::size_t k =
      cells[std::min(cells.size() - 1, static_cast<std::size_t>(unit(rng) * cells.size()))];
  return og.Centre(static_cast<int>(k % og.nx), static_cast<int>(k / og.nx));
}

// The walk's next goal: a random free cell, redrawn up to 50 times while nearer `from` than
// min_goal_distance.
Eigen::Vector2d NewGoal(const Eigen::Vector2d& from, const CellGrid& og,
                        const std::vector<std::size_t>& cells, double min_goal_distance,
                        std::mt19937_64& rng, std::uniform_real_distribution<double>& unit) {
  Eigen::Vector2d g = RandomFreeCell(og, cells, rng, unit);
  for (int i = 0; i < 50 && (g - from).norm() < min_goal_distance; ++i) {
    g = RandomFreeCell(og, cells, rng, unit);
  }
  return g;
}

// A seeded walk of path_length over the free area from a random free cell towards random goals,
// turning round at dead ends; appends the start and every step taken to `path`.
void WalkFreeArea(const CellGrid& og, const FreeArea& area, const TileSceneParams& p,
                  std::mt19937_64& rng, std::vector<Eigen::Vector2d>* path) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const OnFreeCell free_at{og, area.mask, 0.5 * p.object_cell};
  Eigen::Vector2d pos = RandomFreeCell(og, area.cells, rng, unit);
  Eigen::Vector2d goal = NewGoal(pos, og, area.cells, p.min_goal_distance, rng, unit);
  double heading = std::atan2(goal.y() - pos.y(), goal.x() - pos.x());
  const double step = 0.8;
  path->push_back(pos);
  int stuck = 0;
  double wander = 0;  // turn rate [rad per step]
  double driven = 0;
  for (int iter = 0;
       driven < p.path_length && iter < 20 * static_cast<int>(p.path_length / step) + 100; ++iter) {
    if ((goal - pos).norm() < 5.0 || stuck > 40) {
      goal = NewGoal(pos, og, area.cells, p.min_goal_distance, rng, unit);
      stuck = 0;
    }
    // Steer gently towards the goal plus a wandering turn rate (a damped random walk, so the
    // path curves as a driven one does); try headings fanning out from there.
    const double want = std::atan2(goal.y() - pos.y(), goal.x() - pos.x());
    const double turn = std::remainder(want - heading, 2 * M_PI);
    wander = 0.85 * wander + (unit(rng) - 0.5) * 0.12;
    heading += std::clamp(0.3 * turn, -0.12, 0.12) + wander;
    const double sign = unit(rng) < 0.5 ? 1.0 : -1.0;
    if (!FanStep(&pos, &heading, sign, step, 3.2, free_at)) {
      heading += M_PI;  // dead end: turn round
      ++stuck;
      continue;
    }
    driven += step;
    path->push_back(pos);
  }
}

}  // namespace

absl::StatusOr<AerialTile> LoadAerialTile(const std::string& path, LengthUnit unit) {
  auto las = ReadLas(path);
  if (!las.ok()) return las.status();
  const double scale = unit == LengthUnit::kFeet ? 0.3048 : 1.0;
  const LoadOptions defaults;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  for (Eigen::Vector3d& q : las->xyz) {
    q *= scale;
    if (q.allFinite()) {
      lo = lo.cwiseMin(q);
      hi = hi.cwiseMax(q);
    }
  }
  if (!lo.allFinite())
    return absl::InvalidArgumentError(absl::StrCat("no finite points in ", path));
  AerialTile tile;
  const Eigen::Vector3d centre = 0.5 * (lo + hi);
  if (centre.norm() > defaults.recentre_threshold) tile.offset = centre.array().round().matrix();
  tile.cloud = std::make_shared<Cloud>();
  tile.cloud->reserve(las->xyz.size());
  const bool has_classes = las->classification.size() == las->xyz.size();
  for (std::size_t i = 0; i < las->xyz.size(); ++i) {
    const Eigen::Vector3f q = (las->xyz[i] - tile.offset).cast<float>();
    if (!q.allFinite()) continue;
    tile.cloud->push_back(PointT(q.x(), q.y(), q.z()));
    tile.classification.push_back(has_classes ? las->classification[i] : 0);
  }
  tile.cloud->width = static_cast<std::uint32_t>(tile.cloud->size());
  tile.cloud->height = 1;
  return tile;
}

absl::StatusOr<SiteModel> MakeTileScene3d(const CloudPtr& cloud,
                                          const std::vector<std::uint8_t>& classification,
                                          const TileSceneParams& p, TileSceneStats* stats) {
  if (absl::Status s = CheckTileSceneInputs(cloud, classification, p); !s.ok()) return s;
  TileSceneStats local_stats;
  TileSceneStats& st = stats != nullptr ? *stats : local_stats;
  st = {};
  const XyBounds bounds = CloudXyBounds(*cloud);
  if ((bounds.hi - bounds.lo).minCoeff() < 2 * p.border + 10) {
    return absl::InvalidArgumentError("tile scene: tile too small for the border");
  }
  const std::vector<std::uint8_t>& cls = classification;

  // 1. Terrain.
  const CellGrid tg = MakeGrid(bounds.lo, bounds.hi, p.terrain_cell);
  SiteModel site;
  site.name = "aerial-tile-3d";
  site.min_xy = bounds.lo;
  site.max_xy = bounds.hi;
  site.aerial_cloud = cloud;
  site.geometry.ground = TerrainGrid(*cloud, cls, tg, p, &st);
  const HeightGrid& ground = site.geometry.ground;

  // 2. Object cells: binned points, the roof test, small buildings demoted, roof edges joined.
  const CellGrid og = MakeGrid(bounds.lo, bounds.hi, p.object_cell);
  const std::vector<ObjectCell> cells = BinObjectCells(*cloud, cls, ground, og, p);
  const TileObjects objects{og, cells, ground, p};
  CellKinds kinds = RoofTest(cells, p);
  DemoteSmallBuildings(og, p, &kinds.kind);
  MergeRoofEdges(objects, kinds.flat, &kinds.kind);

  // 3. Geometry: building prisms, crowns and bushes, trunks; what they block for the robot.
  std::vector<char> blocked(og.size(), 0);
  AddBuildingBoxes(objects, kinds.kind, &site.geometry.boxes, &blocked, &st);
  const std::vector<double> crown_base =
      AddCrownBoxes(objects, kinds.kind, &site.geometry.boxes, &blocked, &st);
  const std::vector<Eigen::Vector2d> trunks =
      AddTrunks(objects, crown_base, &site.geometry.cylinders, &st);

  // 4. Coverage.
  const std::vector<char> covered = CoveredCells(objects, &st);
  site.ground_void = GroundVoid(tg, og, covered);

  // 5. Free cells and the walk.
  const FreeArea area = MakeFreeArea(objects, bounds, covered, blocked, trunks);
  st.free_cells = static_cast<int>(area.cells.size());
  if (area.cells.empty()) return absl::FailedPreconditionError("tile scene: no drivable cell");
  std::mt19937_64 rng(SplitMix64(p.seed ^ 0x7113ULL));
  WalkFreeArea(og, area, p, rng, &site.path);
  return site;
}

LidarParams Vlp16Lidar() { return LidarParams{}; }

LidarParams Hdl32Lidar() {
  LidarParams l;
  l.channels = 32;
  l.min_elevation = -30.67 * M_PI / 180.0;
  l.max_elevation = 10.67 * M_PI / 180.0;
  l.azimuth_step = 0.16 * M_PI / 180.0;
  l.max_range = 70.0;
  l.min_range = 1.0;
  l.range_noise = 0.02;
  l.sensor_height = 0.9;
  return l;
}

LidarParams Os64Lidar() {
  LidarParams l;
  l.channels = 64;
  l.min_elevation = -22.5 * M_PI / 180.0;
  l.max_elevation = 22.5 * M_PI / 180.0;
  l.azimuth_step = 2 * M_PI / 1024;
  l.max_range = 100.0;
  l.min_range = 0.5;
  l.range_noise = 0.03;
  l.sensor_height = 0.8;
  return l;
}

absl::StatusOr<LidarParams> LidarPreset(const std::string& name) {
  if (name == "vlp16") return Vlp16Lidar();
  if (name == "hdl32") return Hdl32Lidar();
  if (name == "os64") return Os64Lidar();
  return absl::InvalidArgumentError(
      absl::StrCat("lidar preset: expected vlp16, hdl32 or os64, got '", name, "'"));
}

}  // namespace mapalign
