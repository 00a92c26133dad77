#include "core/crossview/bev.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <unsupported/Eigen/FFT>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_cat.h"
#include "core/crossview/ncc_window.h"

namespace mapalign {
namespace {

using Complex = std::complex<float>;
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Smallest n >= want that is a multiple of 4 (kissfft's fast real transform) with no prime factor
// above 5.
int GoodFftSize(int want) {
  for (int n = std::max(4, want);; ++n) {
    if (n % 4 != 0) continue;
    int m = n;
    for (int f : {2, 3, 5}) {
      while (m % f == 0) m /= f;
    }
    if (m == 1) return n;
  }
}

// A real 2-D FFT over a nx x ny row-major array (x fastest), half spectrum along x:
// (nx / 2 + 1) x ny complex values. Unscaled both ways. Not thread-safe (Eigen's plans).
class RealFft2d {
 public:
  RealFft2d(int nx, int ny) : nx_(nx), ny_(ny), hx_(nx / 2 + 1), col_(ny), col_out_(ny) {
    fft_.SetFlag(Eigen::FFT<float>::HalfSpectrum);
    fft_.SetFlag(Eigen::FFT<float>::Unscaled);
  }
  int half_width() const { return hx_; }

  void Forward(const float* in, Complex* out) {
    for (int y = 0; y < ny_; ++y)
      fft_.fwd(out + static_cast<std::size_t>(hx_) * y, in + static_cast<std::size_t>(nx_) * y,
               nx_);
    Columns(out, /*forward=*/true);
  }

  // Overwrites `spec`.
  void Inverse(Complex* spec, float* out) {
    Columns(spec, /*forward=*/false);
    for (int y = 0; y < ny_; ++y)
      fft_.inv(out + static_cast<std::size_t>(nx_) * y, spec + static_cast<std::size_t>(hx_) * y,
               nx_);
  }

 private:
  void Columns(Complex* a, bool forward) {
    for (int kx = 0; kx < hx_; ++kx) {
      for (int y = 0; y < ny_; ++y) col_[y] = a[kx + static_cast<std::size_t>(hx_) * y];
      if (forward) {
        fft_.fwd(col_out_.data(), col_.data(), ny_);
      } else {
        fft_.inv(col_out_.data(), col_.data(), ny_);
      }
      for (int y = 0; y < ny_; ++y) a[kx + static_cast<std::size_t>(hx_) * y] = col_out_[y];
    }
  }

  int nx_, ny_, hx_;
  Eigen::FFT<float> fft_;
  std::vector<Complex> col_, col_out_;
};

// Minimum over a (2r+1)^2 window, ignoring NaN (separable).
std::vector<float> WindowMin(const std::vector<float>& a, int nx, int ny, int r) {
  std::vector<float> tmp(a.size(), kNaN);
  std::vector<float> out(a.size(), kNaN);
  const auto fmin_nan = [](float acc, float v) {
    return std::isnan(acc) ? v : (std::isnan(v) ? acc : std::min(acc, v));
  };
  for (int y = 0; y < ny; ++y) {
    for (int x = 0; x < nx; ++x) {
      float m = kNaN;
      for (int d = std::max(0, x - r); d <= std::min(nx - 1, x + r); ++d)
        m = fmin_nan(m, a[d + nx * y]);
      tmp[x + nx * y] = m;
    }
  }
  for (int y = 0; y < ny; ++y) {
    for (int x = 0; x < nx; ++x) {
      float m = kNaN;
      for (int d = std::max(0, y - r); d <= std::min(ny - 1, y + r); ++d)
        m = fmin_nan(m, tmp[x + nx * d]);
      out[x + nx * y] = m;
    }
  }
  return out;
}

// The terrain under every cell from the cells' lowest points: blocks of `block` x `block` cells
// each take a low percentile of their cells' lows (a few outlier cells below the ground do not
// count); a block more than `jump` above the lowest of the 3 x 3 blocks around takes that one's
// level (a building filling a block is not terrain); and a cell takes the bilinear blend of the
// blocks around it (the terrain follows slopes).
std::vector<float> RobustTerrain(const std::vector<float>& low, int nx, int ny, int block,
                                 float jump) {
  constexpr double kPercentile = 0.1;
  const int bx = (nx + block - 1) / block;
  const int by = (ny + block - 1) / block;
  std::vector<float> level(static_cast<std::size_t>(bx) * by, kNaN);
  std::vector<float> v;
  for (int j = 0; j < by; ++j) {
    for (int i = 0; i < bx; ++i) {
      v.clear();
      for (int y = j * block; y < std::min(ny, (j + 1) * block); ++y) {
        for (int x = i * block; x < std::min(nx, (i + 1) * block); ++x) {
          const float z = low[x + static_cast<std::size_t>(nx) * y];
          if (std::isfinite(z)) v.push_back(z);
        }
      }
      if (v.empty()) continue;
      const std::size_t k =
          static_cast<std::size_t>(kPercentile * static_cast<double>(v.size() - 1));
      std::nth_element(v.begin(), v.begin() + k, v.end());
      level[i + static_cast<std::size_t>(bx) * j] = v[k];
    }
  }
  // A block far above its lowest neighbour is filled by something standing on the terrain (a
  // building): it takes that neighbour's level. Others keep theirs, so that slopes are followed.
  std::vector<float> opened = WindowMin(level, bx, by, 1);
  for (std::size_t i = 0; i < opened.size(); ++i) {
    if (std::isfinite(level[i]) && level[i] - opened[i] <= jump) opened[i] = level[i];
  }
  std::vector<float> out(low.size(), kNaN);
  for (int y = 0; y < ny; ++y) {
    // Block centres sit at (i + 0.5) * block cells.
    const double fy = std::clamp((y + 0.5) / block - 0.5, 0.0, static_cast<double>(by - 1));
    const int j0 = static_cast<int>(fy);
    const int j1 = std::min(by - 1, j0 + 1);
    const double wy = fy - j0;
    for (int x = 0; x < nx; ++x) {
      const double fx = std::clamp((x + 0.5) / block - 0.5, 0.0, static_cast<double>(bx - 1));
      const int i0 = static_cast<int>(fx);
      const int i1 = std::min(bx - 1, i0 + 1);
      const double wx = fx - i0;
      double sum = 0, wsum = 0;
      const auto add = [&](int i, int j, double w) {
        const float z = opened[i + static_cast<std::size_t>(bx) * j];
        if (std::isfinite(z) && w > 0) {
          sum += w * z;
          wsum += w;
        }
      };
      add(i0, j0, (1 - wx) * (1 - wy));
      add(i1, j0, wx * (1 - wy));
      add(i0, j1, (1 - wx) * wy);
      add(i1, j1, wx * wy);
      if (wsum > 0) out[x + static_cast<std::size_t>(nx) * y] = static_cast<float>(sum / wsum);
    }
  }
  return out;
}

// The sub-map rasterised at one yaw: S x S cells centred on the sub-map's centre. Only the
// observed cells' values are read.
struct Raster {
  int size = 0;                // S: the raster is S x S cells
  std::vector<float> height;   // max clamped height above terrain, -inf unobserved
  std::vector<float> terrain;  // min terrain under the cell's points, +inf unobserved
  std::vector<int> cells;      // the observed cells' indices, in order of their first point
  std::size_t observed() const { return cells.size(); }
};

// A raster's observed cells alone (what the fine level's scoring reads): far smaller than the
// raster, so that the refinement can keep one per yaw.
struct SparseRaster {
  int size = 0;       // S, as the raster's
  RasterCells cells;  // the observed cells, in the raster's order
};

SparseRaster Sparse(const Raster& r) {
  SparseRaster s;
  s.size = r.size;
  s.cells.x.reserve(r.cells.size());
  s.cells.y.reserve(r.cells.size());
  s.cells.a.reserve(r.cells.size());
  for (int k : r.cells) {
    s.cells.x.push_back(k % r.size);
    s.cells.y.push_back(k / r.size);
    s.cells.a.push_back(r.height[k]);
  }
  return s;
}

// One resolution of the map side: its grid and the grid's spectrum, padded so that a sub-map
// raster of (2 half + 1)^2 cells correlates without wrapping around.
struct Level {
  BevGrid grid;
  int half = 0;
  int fft_nx = 0;
  int fft_ny = 0;
  std::vector<Complex> spectrum;  // of the map's centred heights, zero where unobserved
};

// `spectrum`: whether the level is searched by FFT (the coarse one); the fine level is only
// scored cell by cell.
absl::StatusOr<Level> MakeLevel(BevGrid grid, double radius, bool spectrum) {
  Level l;
  l.half = static_cast<int>(std::ceil(radius / grid.cell));
  const int S = 2 * l.half + 1;
  l.fft_nx = GoodFftSize(grid.nx + S);
  l.fft_ny = GoodFftSize(grid.ny + S);
  double sum = 0;
  std::size_t n = 0;
  for (float v : grid.height) {
    if (std::isfinite(v)) {
      sum += v;
      ++n;
    }
  }
  if (n == 0) return absl::InvalidArgumentError("BEV map: no observed cell");
  if (!spectrum) {
    l.grid = std::move(grid);
    return l;
  }
  const float mean = static_cast<float>(sum / n);
  std::vector<float> padded(static_cast<std::size_t>(l.fft_nx) * l.fft_ny, 0.0f);
  for (int y = 0; y < grid.ny; ++y) {
    for (int x = 0; x < grid.nx; ++x) {
      const float v = grid.height[x + static_cast<std::size_t>(grid.nx) * y];
      if (std::isfinite(v)) padded[x + static_cast<std::size_t>(l.fft_nx) * y] = v - mean;
    }
  }
  RealFft2d fft(l.fft_nx, l.fft_ny);
  l.spectrum.resize(static_cast<std::size_t>(fft.half_width()) * l.fft_ny);
  fft.Forward(padded.data(), l.spectrum.data());
  l.grid = std::move(grid);
  return l;
}

// The grid at twice the cell: the highest height and the lowest terrain of each 2 x 2 block.
BevGrid Coarsen(const BevGrid& g) {
  BevGrid c;
  c.cell = 2 * g.cell;
  c.origin = g.origin;
  c.nx = (g.nx + 1) / 2;
  c.ny = (g.ny + 1) / 2;
  c.height.assign(static_cast<std::size_t>(c.nx) * c.ny, kNaN);
  c.terrain.assign(c.height.size(), kNaN);
  c.top.assign(c.height.size(), kNaN);
  for (int y = 0; y < g.ny; ++y) {
    for (int x = 0; x < g.nx; ++x) {
      const std::size_t i = x + static_cast<std::size_t>(g.nx) * y;
      const std::size_t k = x / 2 + static_cast<std::size_t>(c.nx) * (y / 2);
      if (std::isfinite(g.height[i])) {
        c.height[k] = std::isnan(c.height[k]) ? g.height[i] : std::max(c.height[k], g.height[i]);
      }
      if (std::isfinite(g.terrain[i])) {
        c.terrain[k] =
            std::isnan(c.terrain[k]) ? g.terrain[i] : std::min(c.terrain[k], g.terrain[i]);
      }
      if (std::isfinite(g.top[i])) {
        c.top[k] = std::isnan(c.top[k]) ? g.top[i] : std::max(c.top[k], g.top[i]);
      }
    }
  }
  return c;
}

// The sub-map's points (relative to its centre, xy) at yaw `yaw` on a level's raster. Without a
// branch on whether a cell is new (about one point in four opens one): every point takes the
// max / min into its cell (from -inf / +inf, so a cell's first point sets it, as the values are
// finite), and is appended to the observed cells, which only move on for a new one.
Raster Rasterise(const Level& l, const std::vector<Eigen::Vector3f>& pts,
                 const std::vector<float>& hag, const std::vector<float>& terrain, double yaw) {
  constexpr float kInf = std::numeric_limits<float>::infinity();
  Raster r;
  r.size = 2 * l.half + 1;
  const int S = r.size;
  r.height.assign(static_cast<std::size_t>(S) * S, -kInf);
  r.terrain.assign(r.height.size(), kInf);
  r.cells.resize(r.height.size() + 1);
  std::size_t observed = 0;
  const float c = static_cast<float>(std::cos(yaw));
  const float s = static_cast<float>(std::sin(yaw));
  const float inv = static_cast<float>(1.0 / l.grid.cell);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const float qx = c * pts[i].x() - s * pts[i].y();
    const float qy = s * pts[i].x() + c * pts[i].y();
    const int ix = static_cast<int>(std::floor(qx * inv)) + l.half;
    const int iy = static_cast<int>(std::floor(qy * inv)) + l.half;
    if (ix < 0 || iy < 0 || ix >= S || iy >= S) continue;
    const int k = ix + S * iy;
    r.cells[observed] = k;
    observed += r.height[k] == -kInf;
    r.height[k] = std::max(r.height[k], hag[i]);
    r.terrain[k] = std::min(r.terrain[k], terrain[i]);
  }
  r.cells.resize(observed);
  return r;
}

// The sums of a normalised correlation: over the cells both the raster and the map observe.
struct NccSums {
  double n = 0, sa = 0, sb = 0, saa = 0, sbb = 0, sab = 0;
  void Add(double a, double b) {
    n += 1;
    sa += a;
    sb += b;
    saa += a * a;
    sbb += b * b;
    sab += a * b;
  }
  // The correlation times the share of the raster's `cells` observed cells that the map
  // observes (`overlap`).
  double Score(std::size_t cells, double* overlap) const {
    *overlap = cells == 0 ? 0.0 : n / static_cast<double>(cells);
    if (n < 3) return 0.0;
    const double va = saa - sa * sa / n;
    const double vb = sbb - sb * sb / n;
    if (va <= 1e-9 || vb <= 1e-9) return 0.0;
    return (sab - sa * sb / n) / std::sqrt(va * vb) * *overlap;
  }
};

// Normalised correlation of the raster with the level's grid when raster cell 0 lies on map cell
// (ux, uy), over the cells both observe, times the share of the raster's cells that the map
// observes there (`overlap`).
double Ncc(const Level& l, const Raster& r, int ux, int uy, double* overlap) {
  NccSums sums;
  const BevGrid& g = l.grid;
  for (int k : r.cells) {
    const int mx = k % r.size + ux;
    const int my = k / r.size + uy;
    if (mx < 0 || my < 0 || mx >= g.nx || my >= g.ny) continue;
    const double b = g.height[mx + static_cast<std::size_t>(g.nx) * my];
    if (std::isnan(b)) continue;
    sums.Add(r.height[k], b);
  }
  return sums.Score(r.cells.size(), overlap);
}

// Ncc at every shift (ux + dx, uy + dy), |dx|, |dy| <= reach <= kMaxShiftReach, one row offset
// dy at a time (SumShiftsOfRow; `vectorised` as there): score[(dx + reach) + (2 reach + 1)
// (dy + reach)] and the same for overlap. Each shift's sums are taken in the cells' order, so
// every score equals Ncc's.
void NccWindow(const Level& l, const SparseRaster& r, int ux, int uy, int reach, bool vectorised,
               std::vector<double>* score, std::vector<double>* overlap) {
  const int w = 2 * reach + 1;
  const ShiftGrid grid{l.grid.height.data(), l.grid.nx, l.grid.ny};
  score->resize(static_cast<std::size_t>(w) * w);
  overlap->resize(score->size());
  for (int dy = -reach; dy <= reach; ++dy) {
    ShiftSums row;
    SumShiftsOfRow(r.cells, grid, ux, uy, dy, reach, vectorised, &row);
    for (int dx = 0; dx < w; ++dx) {
      NccSums sums;
      sums.n = row.n[dx];
      sums.sa = row.sa[dx];
      sums.saa = row.saa[dx];
      sums.sb = row.sb[dx];
      sums.sbb = row.sbb[dx];
      sums.sab = row.sab[dx];
      const std::size_t at = dx + static_cast<std::size_t>(w) * (dy + reach);
      (*score)[at] = sums.Score(r.cells.a.size(), &(*overlap)[at]);
    }
  }
}

// Merges points into columns of `side` [m] (highest height, lowest terrain, at the column's
// centre): every raster the search makes is of the columns, and a sub-map has far fewer of them
// than points. Deterministic (columns in order of first appearance).
void Compact(double side, std::vector<Eigen::Vector3f>* pts, std::vector<float>* hag,
             std::vector<float>* terrain) {
  absl::flat_hash_map<std::uint64_t, std::size_t> column;
  std::vector<Eigen::Vector3f> p2;
  std::vector<float> h2, t2;
  const double inv = 1.0 / side;
  for (std::size_t i = 0; i < pts->size(); ++i) {
    const auto ix = static_cast<std::int64_t>(std::floor((*pts)[i].x() * inv));
    const auto iy = static_cast<std::int64_t>(std::floor((*pts)[i].y() * inv));
    const std::uint64_t key =
        (static_cast<std::uint64_t>(ix) << 32) ^ static_cast<std::uint32_t>(iy);
    auto [it, inserted] = column.try_emplace(key, p2.size());
    if (inserted) {
      p2.emplace_back(static_cast<float>((ix + 0.5) * side), static_cast<float>((iy + 0.5) * side),
                      0.0f);
      h2.push_back((*hag)[i]);
      t2.push_back((*terrain)[i]);
    } else {
      h2[it->second] = std::max(h2[it->second], (*hag)[i]);
      t2[it->second] = std::min(t2[it->second], (*terrain)[i]);
    }
  }
  *pts = std::move(p2);
  *hag = std::move(h2);
  *terrain = std::move(t2);
}

// Where the sub-map's centre lies in the map when raster cell 0 is on map cell u (+ sub-cell d).
Eigen::Vector2d CentreInMap(const Level& l, double ux, double uy) {
  return Eigen::Vector2d(l.grid.origin.x() + (ux + l.half) * l.grid.cell,
                         l.grid.origin.y() + (uy + l.half) * l.grid.cell);
}

// Whether all three coordinates of `p` are finite.
bool IsFinitePoint(const PointT& p) {
  return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z);
}

// BuildBevGrid's refusals of its inputs (bev.h).
absl::Status ValidateBevGrid(const Cloud& cloud, double cell, const BevGridParams& params) {
  if (cloud.empty()) return absl::InvalidArgumentError("BEV grid: empty cloud");
  if (!(cell > 0) || !std::isfinite(cell))
    return absl::InvalidArgumentError("BEV grid: cell must be > 0");
  if (!(params.terrain_window > 0) || !(params.height_clamp > 0) ||
      !(params.support_distance >= 0) || !std::isfinite(params.support_distance)) {
    return absl::InvalidArgumentError(
        "BEV grid: terrain_window and height_clamp must be > 0, support_distance >= 0");
  }
  return absl::OkStatus();
}

// A grid of `cell` over the xy extent of the cloud's finite points (origin at their lowest x and
// y), its cells not filled yet. Errors: INVALID_ARGUMENT for no finite point or over 2^26 cells.
absl::StatusOr<BevGrid> EmptyGridOver(const Cloud& cloud, double cell) {
  Eigen::Vector2d lo(std::numeric_limits<double>::max(), std::numeric_limits<double>::max());
  Eigen::Vector2d hi = -lo;
  std::size_t finite = 0;
  for (const PointT& p : cloud.points) {
    if (!IsFinitePoint(p)) continue;
    lo = lo.cwiseMin(Eigen::Vector2d(p.x, p.y));
    hi = hi.cwiseMax(Eigen::Vector2d(p.x, p.y));
    ++finite;
  }
  if (finite == 0) return absl::InvalidArgumentError("BEV grid: no finite point");
  BevGrid g;
  g.cell = cell;
  g.origin = lo;
  const double wx = std::floor((hi.x() - lo.x()) / cell) + 1;
  const double wy = std::floor((hi.y() - lo.y()) / cell) + 1;
  if (wx * wy > double(1 << 26)) return absl::InvalidArgumentError("BEV grid: over 2^26 cells");
  g.nx = static_cast<int>(wx);
  g.ny = static_cast<int>(wy);
  return g;
}

// Every cell's point heights, sorted (CSR: cell i's are z[start[i] .. start[i + 1])).
struct CellHeights {
  std::vector<std::uint32_t> start;
  std::vector<float> z;
};

// The heights of the cloud's finite points in the cells of `g` (points on the far edges go to the
// last row or column).
CellHeights SortedCellHeights(const Cloud& cloud, const BevGrid& g) {
  const Eigen::Vector2d& lo = g.origin;
  const double cell = g.cell;
  const std::size_t n = static_cast<std::size_t>(g.nx) * g.ny;
  CellHeights h;
  std::vector<std::uint32_t>& start = h.start;
  start.assign(n + 1, 0);
  std::vector<std::uint32_t> cell_of;
  cell_of.reserve(cloud.size());
  for (const PointT& p : cloud.points) {
    if (!IsFinitePoint(p)) continue;
    const int ix = std::min(g.nx - 1, static_cast<int>((p.x - lo.x()) / cell));
    const int iy = std::min(g.ny - 1, static_cast<int>((p.y - lo.y()) / cell));
    cell_of.push_back(static_cast<std::uint32_t>(ix + static_cast<std::size_t>(g.nx) * iy));
    ++start[cell_of.back() + 1];
  }
  for (std::size_t i = 0; i < n; ++i) start[i + 1] += start[i];
  std::vector<float>& z = h.z;
  z.resize(cell_of.size());
  {
    std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
    std::size_t k = 0;
    for (const PointT& p : cloud.points) {
      if (!IsFinitePoint(p)) continue;
      z[fill[cell_of[k++]]++] = p.z;
    }
  }
  for (std::size_t i = 0; i < n; ++i) std::sort(z.begin() + start[i], z.begin() + start[i + 1]);
  return h;
}

// Whether another point of cell (x, y) or its 8 neighbours lies within `support` of height
// h.z[self] (one of cell (x, y)'s).
bool Supported(const CellHeights& h, const BevGrid& g, float support, int x, int y,
               std::uint32_t self) {
  const std::vector<float>& z = h.z;
  const float v = z[self];
  for (int dy = -1; dy <= 1; ++dy) {
    for (int dx = -1; dx <= 1; ++dx) {
      const int nx = x + dx, ny = y + dy;
      if (nx < 0 || ny < 0 || nx >= g.nx || ny >= g.ny) continue;
      const std::size_t c = nx + static_cast<std::size_t>(g.nx) * ny;
      const auto b = z.begin() + h.start[c], e = z.begin() + h.start[c + 1];
      for (auto it = std::lower_bound(b, e, v - support); it != e && *it <= v + support; ++it) {
        if (static_cast<std::uint32_t>(it - z.begin()) != self) return true;
      }
    }
  }
  return false;
}

// Each cell's lowest and highest height into (*zmin)[i] and (*zmax)[i] (left NaN in an empty
// cell). A height counts when it is Supported (any height when support <= 0): an isolated outlier
// above or below the surface would otherwise set a cell's top, or the terrain of a whole window.
void SupportedExtremes(const CellHeights& h, const BevGrid& g, float support,
                       std::vector<float>* zmin, std::vector<float>* zmax) {
  const std::vector<std::uint32_t>& start = h.start;
  for (int y = 0; y < g.ny; ++y) {
    for (int x = 0; x < g.nx; ++x) {
      const std::size_t i = x + static_cast<std::size_t>(g.nx) * y;
      if (start[i] == start[i + 1]) continue;
      if (support <= 0) {
        (*zmin)[i] = h.z[start[i]];
        (*zmax)[i] = h.z[start[i + 1] - 1];
        continue;
      }
      for (std::uint32_t k = start[i]; k < start[i + 1]; ++k) {
        if (Supported(h, g, support, x, y, k)) {
          (*zmin)[i] = h.z[k];
          break;
        }
      }
      for (std::uint32_t k = start[i + 1]; k-- > start[i];) {
        if (Supported(h, g, support, x, y, k)) {
          (*zmax)[i] = h.z[k];
          break;
        }
      }
    }
  }
}

// Fills g's terrain (robust, from the cells' lowest heights), height above it (clamped) and top
// surface (the highest heights) from each cell's extremes; unobserved cells stay NaN.
void FillSurfaces(const std::vector<float>& zmin, std::vector<float> zmax,
                  const BevGridParams& params, BevGrid* g) {
  const std::size_t n = zmax.size();
  g->terrain = RobustTerrain(
      zmin, g->nx, g->ny,
      std::max(1, static_cast<int>(std::lround(params.terrain_window / (2 * g->cell)))),
      static_cast<float>(params.height_clamp));
  g->height.assign(n, kNaN);
  const float clamp = static_cast<float>(params.height_clamp);
  for (std::size_t i = 0; i < n; ++i) {
    if (std::isfinite(zmax[i])) g->height[i] = std::clamp(zmax[i] - g->terrain[i], 0.0f, clamp);
  }
  // Only observed cells keep a terrain value.
  for (std::size_t i = 0; i < n; ++i) {
    if (std::isnan(zmax[i])) g->terrain[i] = kNaN;
  }
  g->top = std::move(zmax);
}

}  // namespace

std::size_t BevGrid::observed() const {
  return static_cast<std::size_t>(
      std::count_if(height.begin(), height.end(), [](float v) { return std::isfinite(v); }));
}

absl::StatusOr<BevGrid> BuildBevGrid(const Cloud& cloud, double cell, const BevGridParams& params) {
  if (absl::Status s = ValidateBevGrid(cloud, cell, params); !s.ok()) return s;
  auto g = EmptyGridOver(cloud, cell);
  if (!g.ok()) return g.status();
  const CellHeights heights = SortedCellHeights(cloud, *g);
  const std::size_t n = static_cast<std::size_t>(g->nx) * g->ny;
  std::vector<float> zmin(n, kNaN), zmax(n, kNaN);
  SupportedExtremes(heights, *g, static_cast<float>(params.support_distance), &zmin, &zmax);
  FillSurfaces(zmin, std::move(zmax), params, &*g);
  return g;
}

absl::StatusOr<double> ChooseBevCell(const Cloud& cloud) {
  if (cloud.empty()) return absl::InvalidArgumentError("BEV cell: empty cloud");
  // Density seen from above: points per occupied square metre.
  auto g = BuildBevGrid(cloud, 1.0);
  if (!g.ok()) return g.status();
  const std::size_t occupied = g->observed();
  if (occupied == 0) return absl::InvalidArgumentError("BEV cell: no finite point");
  const double density = static_cast<double>(cloud.size()) / static_cast<double>(occupied);
  const double spacing = 1.0 / std::sqrt(density);
  return std::clamp(2.5 * spacing, 1.0, 3.0);
}

struct BevMap::State {
  BevGridParams params;
  double max_submap_radius = 0.0;
  Level fine;    // the grid as built
  Level coarse;  // at twice its cell: the exhaustive search
};

absl::StatusOr<BevMap> BevMap::Build(BevGrid grid, const BevGridParams& params,
                                     double max_submap_radius) {
  if (grid.nx <= 0 || grid.ny <= 0 ||
      grid.height.size() != static_cast<std::size_t>(grid.nx) * grid.ny ||
      grid.terrain.size() != grid.height.size() || grid.top.size() != grid.height.size() ||
      !(grid.cell > 0) || !std::isfinite(grid.cell)) {
    return absl::InvalidArgumentError("BEV map: malformed grid");
  }
  if (!(max_submap_radius > 0) || !std::isfinite(max_submap_radius)) {
    return absl::InvalidArgumentError("BEV map: max_submap_radius must be > 0");
  }
  auto s = std::make_shared<State>();
  auto coarse = MakeLevel(Coarsen(grid), max_submap_radius, /*spectrum=*/true);
  if (!coarse.ok()) return coarse.status();
  auto fine = MakeLevel(std::move(grid), max_submap_radius, /*spectrum=*/false);
  if (!fine.ok()) return fine.status();
  s->coarse = std::move(*coarse);
  s->fine = std::move(*fine);
  s->params = params;
  s->max_submap_radius = max_submap_radius;
  BevMap m;
  m.state_ = std::move(s);
  return m;
}

const BevGrid& BevMap::grid() const { return state_->fine.grid; }
const BevGridParams& BevMap::params() const { return state_->params; }
double BevMap::max_submap_radius() const { return state_->max_submap_radius; }

// The search's access to the map side (a friend of BevMap).
struct BevSearch {
  static const BevMap::State& StateOf(const BevMap& map) { return *map.state_; }
};

namespace {

struct Peak {
  double yaw = 0.0;
  int ux = 0;  // map cell of raster cell 0 (may be negative)
  int uy = 0;
  double dx = 0.0;  // sub-cell offset [cells]
  double dy = 0.0;
  double score = 0.0;
  double overlap = 0.0;
};

// The coarse level's best peaks of one yaw: FFT correlation of the centred raster with the
// centred map (which favours varied regions), then the normalised score of the best raw peaks.
std::vector<Peak> CoarsePeaks(const Level& l, const Raster& r, double yaw, RealFft2d& fft,
                              std::vector<float>& buf, std::vector<Complex>& spec,
                              std::vector<float>& corr, const BevSearchParams& params) {
  std::vector<Peak> out;
  if (r.observed() < 3) return out;
  const int S = r.size;
  const int nx = l.fft_nx;
  const int ny = l.fft_ny;
  double mean = 0;
  for (int k : r.cells) mean += r.height[k];
  mean /= static_cast<double>(r.observed());
  std::fill(buf.begin(), buf.end(), 0.0f);
  for (int k : r.cells) {
    buf[k % S + static_cast<std::size_t>(nx) * (k / S)] = r.height[k] - static_cast<float>(mean);
  }
  fft.Forward(buf.data(), spec.data());
  for (std::size_t k = 0; k < spec.size(); ++k) spec[k] = std::conj(spec[k]) * l.spectrum[k];
  fft.Inverse(spec.data(), corr.data());
  // Shift u (raster cell 0 on map cell u), u in (-S, n) per axis, is stored at u mod the FFT size.
  const BevGrid& g = l.grid;
  // Wrapped offsets of every shift and its neighbours, u in [-S, n].
  std::vector<std::size_t> col(g.nx + S + 1), row(g.ny + S + 1);
  for (int u = -S; u <= g.nx; ++u) col[u + S] = static_cast<std::size_t>(((u % nx) + nx) % nx);
  for (int u = -S; u <= g.ny; ++u) row[u + S] = static_cast<std::size_t>(((u % ny) + ny) % ny) * nx;
  const auto at = [&](int ux, int uy) { return corr[col[ux + S] + row[uy + S]]; };
  std::vector<std::pair<float, std::pair<int, int>>> raw;
  for (int uy = -S + 1; uy < g.ny; ++uy) {
    for (int ux = -S + 1; ux < g.nx; ++ux) {
      const float v = at(ux, uy);
      if (v <= 0 || v < at(ux - 1, uy) || v < at(ux + 1, uy) || v < at(ux, uy - 1) ||
          v < at(ux, uy + 1)) {
        continue;
      }
      raw.push_back({v, {ux, uy}});
    }
  }
  const std::size_t look = static_cast<std::size_t>(params.peaks_per_yaw) * 4;
  if (raw.size() > look * 8) {
    std::partial_sort(raw.begin(), raw.begin() + look * 8, raw.end(),
                      [](const auto& a, const auto& b) { return a.first > b.first; });
    raw.resize(look * 8);
  } else {
    std::sort(raw.begin(), raw.end(),
              [](const auto& a, const auto& b) { return a.first > b.first; });
  }
  const int merge = std::max(1, static_cast<int>(params.merge_translation / g.cell));
  std::vector<Peak> kept;
  for (const auto& c : raw) {
    if (kept.size() >= look) break;
    bool near = false;
    for (const Peak& k : kept) {
      near = near || (std::abs(k.ux - c.second.first) <= merge &&
                      std::abs(k.uy - c.second.second) <= merge);
    }
    if (near) continue;
    Peak p;
    p.yaw = yaw;
    p.ux = c.second.first;
    p.uy = c.second.second;
    p.score = Ncc(l, r, p.ux, p.uy, &p.overlap);
    kept.push_back(p);
  }
  for (const Peak& p : kept) {
    if (p.overlap >= params.min_overlap && p.score > 0) out.push_back(p);
  }
  std::sort(out.begin(), out.end(), [](const Peak& a, const Peak& b) { return a.score > b.score; });
  if (out.size() > static_cast<std::size_t>(params.peaks_per_yaw)) out.resize(params.peaks_per_yaw);
  return out;
}

// Greedy: best first, dropping peaks near a kept one (centre within merge_translation and yaw
// within merge_yaw).
std::vector<Peak> Distinct(std::vector<Peak> peaks, const Level& l, const BevSearchParams& params,
                           std::size_t limit) {
  std::stable_sort(peaks.begin(), peaks.end(),
                   [](const Peak& a, const Peak& b) { return a.score > b.score; });
  std::vector<Peak> out;
  for (const Peak& p : peaks) {
    if (out.size() >= limit) break;
    bool dup = false;
    for (const Peak& d : out) {
      const double dyaw = std::abs(std::remainder(p.yaw - d.yaw, 2 * M_PI));
      dup = dup ||
            ((CentreInMap(l, p.ux + p.dx, p.uy + p.dy) - CentreInMap(l, d.ux + d.dx, d.uy + d.dy))
                     .norm() < params.merge_translation &&
             dyaw < params.merge_yaw);
    }
    if (!dup) out.push_back(p);
  }
  return out;
}

// Fine yaw steps on either side of a coarse peak's yaw.
int FineSteps(const BevSearchParams& params) {
  return std::max(1, static_cast<int>(std::ceil(params.yaw_step / params.fine_yaw_step)));
}

// The j-th fine yaw about a coarse peak's [rad] (one expression, so that equal yaws are equal
// doubles: FineRasters finds a raster by its yaw).
double FineYaw(const Peak& c, int j, const BevSearchParams& params) {
  return c.yaw + j * params.fine_yaw_step;
}

// The fine level's rasters of every yaw the refinement of some peaks reads, each made once (the
// peaks of one coarse yaw bin read the same yaws).
class FineRasters {
 public:
  FineRasters(const Level& fine, const BevSubmap& sub, const std::vector<Peak>& peaks,
              const BevSearchParams& params, int threads) {
    const int steps = FineSteps(params);
    for (const Peak& c : peaks) {
      for (int j = -steps; j <= steps; ++j) yaws_.push_back(FineYaw(c, j, params));
    }
    std::sort(yaws_.begin(), yaws_.end());
    yaws_.erase(std::unique(yaws_.begin(), yaws_.end()), yaws_.end());
    rasters_.resize(yaws_.size());
#pragma omp parallel for schedule(dynamic) num_threads(threads)
    for (int i = 0; i < static_cast<int>(yaws_.size()); ++i) {
      rasters_[i] = Sparse(Rasterise(fine, sub.points, sub.height, sub.terrain, yaws_[i]));
    }
  }

  // The raster at `yaw`, one of the FineYaw values of the peaks it was made for.
  const SparseRaster& At(double yaw) const {
    return rasters_[std::lower_bound(yaws_.begin(), yaws_.end(), yaw) - yaws_.begin()];
  }

 private:
  std::vector<double> yaws_;  // sorted, distinct
  std::vector<SparseRaster> rasters_;
};

// The fine level's best pose near a coarse peak: yaw within one coarse step, shift within
// `reach` fine cells of the coarse position; sub-cell offsets from a parabola through the
// neighbouring scores.
Peak RefinePeak(const Level& fine, const Level& coarse, const Peak& c, const FineRasters& rasters,
                const BevSearchParams& params) {
  const Eigen::Vector2d centre = CentreInMap(coarse, c.ux, c.uy);
  // Raster cell 0 of the fine level on map cell u puts the centre at CentreInMap(fine, u).
  const int cx =
      static_cast<int>(std::lround((centre.x() - fine.grid.origin.x()) / fine.grid.cell)) -
      fine.half;
  const int cy =
      static_cast<int>(std::lround((centre.y() - fine.grid.origin.y()) / fine.grid.cell)) -
      fine.half;
  const int reach = kMaxShiftReach;
  const int steps = FineSteps(params);
  Peak best = c;
  best.score = -1.0;
  std::vector<double> window, overlaps;
  for (int j = -steps; j <= steps; ++j) {
    const double yaw = FineYaw(c, j, params);
    NccWindow(fine, rasters.At(yaw), cx, cy, reach, params.vectorised, &window, &overlaps);
    for (int dy = -reach; dy <= reach; ++dy) {
      for (int dx = -reach; dx <= reach; ++dx) {
        const std::size_t at = (dx + reach) + (2 * reach + 1) * (dy + reach);
        const double s = window[at];
        if (s > best.score) {
          best.score = s;
          best.overlap = overlaps[at];
          best.yaw = yaw;
          best.ux = cx + dx;
          best.uy = cy + dy;
        }
      }
    }
    if (best.yaw == yaw) {
      const int bx = best.ux - cx + reach;
      const int by = best.uy - cy + reach;
      const int w = 2 * reach + 1;
      const auto sub = [](double m, double c0, double p) {
        const double den = m - 2 * c0 + p;
        return den < 0 ? std::clamp(0.5 * (m - p) / den, -0.5, 0.5) : 0.0;
      };
      best.dx = (bx > 0 && bx < w - 1)
                    ? sub(window[bx - 1 + w * by], window[bx + w * by], window[bx + 1 + w * by])
                    : 0.0;
      best.dy = (by > 0 && by < w - 1)
                    ? sub(window[bx + w * (by - 1)], window[bx + w * by], window[bx + w * (by + 1)])
                    : 0.0;
    }
  }
  return best;
}

// SearchBev's input checks: the search parameters and the sub-map's shape.
absl::Status ValidateBevSearch(const BevSubmap& sub, const BevSearchParams& params) {
  if (!(params.yaw_step > 0) || params.yaw_step > M_PI || !(params.fine_yaw_step > 0) ||
      params.fine_yaw_step > params.yaw_step || params.peaks_per_yaw < 1 || params.candidates < 1 ||
      params.coarse_candidates < 1 || !(params.min_overlap >= 0 && params.min_overlap <= 1)) {
    return absl::InvalidArgumentError("BEV search: bad parameters");
  }
  if (sub.points.empty() || sub.height.size() != sub.points.size() ||
      sub.terrain.size() != sub.points.size()) {
    return absl::InvalidArgumentError("BEV search: empty or malformed sub-map");
  }
  return absl::OkStatus();
}

// The coarse level's peaks of each of `bins` yaws (b * step), in parallel, one FFT per thread;
// *cells0_out gets the observed cells of the yaw-0 raster.
std::vector<std::vector<Peak>> CoarseSearch(const Level& coarse, const BevSubmap& sub, int bins,
                                            double step, const BevSearchParams& p, int threads,
                                            std::size_t* cells0_out) {
  const std::vector<Eigen::Vector3f>& pts = sub.points;
  const std::vector<float>& hag = sub.height;
  const std::vector<float>& terrain = sub.terrain;
  std::size_t& cells0 = *cells0_out;
  std::vector<std::vector<Peak>> per_bin(bins);
#pragma omp parallel num_threads(threads)
  {
    RealFft2d fft(coarse.fft_nx, coarse.fft_ny);
    std::vector<float> buf(static_cast<std::size_t>(coarse.fft_nx) * coarse.fft_ny);
    std::vector<Complex> spec(static_cast<std::size_t>(fft.half_width()) * coarse.fft_ny);
    std::vector<float> corr(buf.size());
#pragma omp for schedule(dynamic)
    for (int b = 0; b < bins; ++b) {
      const Raster r = Rasterise(coarse, pts, hag, terrain, b * step);
      if (b == 0) cells0 = r.observed();
      per_bin[b] = CoarsePeaks(coarse, r, b * step, fft, buf, spec, corr, p);
    }
  }
  return per_bin;
}

// The best distinct fine-level poses: each coarse peak of `top` refined (in parallel), those with
// a positive score and enough overlap kept.
std::vector<Peak> RefineTop(const Level& fine, const Level& coarse, const std::vector<Peak>& top,
                            const BevSubmap& sub, const BevSearchParams& p, int threads) {
  const FineRasters rasters(fine, sub, top, p, threads);
  std::vector<Peak> refined(top.size());
#pragma omp parallel for schedule(dynamic) num_threads(threads)
  for (int i = 0; i < static_cast<int>(top.size()); ++i) {
    refined[i] = RefinePeak(fine, coarse, top[i], rasters, p);
  }
  std::vector<Peak> good;
  for (const Peak& q : refined) {
    if (q.score > 0 && q.overlap >= p.min_overlap) good.push_back(q);
  }
  return Distinct(std::move(good), fine, p, p.candidates);
}

// The candidate pose of a fine-level peak (yaw and shift from the peak, z from the terrains).
BevCandidate CandidateOf(const Level& fine, const BevSubmap& sub, const Peak& q) {
  const std::vector<Eigen::Vector3f>& pts = sub.points;
  const std::vector<float>& hag = sub.height;
  const std::vector<float>& terrain = sub.terrain;
  const Eigen::Vector3d& centre = sub.centre;
  const Raster r = Rasterise(fine, pts, hag, terrain, q.yaw);
  // z: the median difference of the terrains over the overlap.
  std::vector<float> dz;
  for (int k : r.cells) {
    const int mx = k % r.size + q.ux;
    const int my = k / r.size + q.uy;
    if (mx < 0 || my < 0 || mx >= fine.grid.nx || my >= fine.grid.ny) continue;
    const float b = fine.grid.terrain[mx + static_cast<std::size_t>(fine.grid.nx) * my];
    if (std::isfinite(b)) dz.push_back(b - r.terrain[k]);
  }
  double tz = 0;
  if (!dz.empty()) {
    std::nth_element(dz.begin(), dz.begin() + dz.size() / 2, dz.end());
    tz = dz[dz.size() / 2];
  }
  BevCandidate c;
  c.yaw = std::remainder(q.yaw, 2 * M_PI);
  c.score = q.score;
  c.overlap = q.overlap;
  const Eigen::Matrix3d R = Eigen::AngleAxisd(q.yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Vector2d xy = CentreInMap(fine, q.ux + q.dx, q.uy + q.dy);
  c.T_map_aligned.linear() = R;
  // p_map = R (p - (centre.x, centre.y, 0)) + (xy, tz)
  c.T_map_aligned.translation() =
      Eigen::Vector3d(xy.x(), xy.y(), tz) - R * Eigen::Vector3d(centre.x(), centre.y(), 0.0);
  return c;
}

}  // namespace

absl::StatusOr<BevSubmap> PrepareBevSubmap(const BevMap& map, const Cloud& aligned,
                                           const Eigen::Vector3d& centre) {
  if (aligned.empty()) return absl::InvalidArgumentError("BEV search: empty sub-map");
  if (!centre.allFinite()) return absl::InvalidArgumentError("BEV search: non-finite centre");
  const auto& m = BevSearch::StateOf(map);
  const double cell = m.fine.grid.cell;
  // The sub-map's own terrain, at the map's cell, gives every point its height above terrain.
  auto sub = BuildBevGrid(aligned, cell, m.params);
  if (!sub.ok()) return sub.status();
  const double r2 = m.max_submap_radius * m.max_submap_radius;
  BevSubmap out;
  out.centre = centre;
  out.points.reserve(aligned.size());
  const float clamp = static_cast<float>(m.params.height_clamp);
  for (const PointT& p : aligned.points) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    const double dx = p.x - centre.x();
    const double dy = p.y - centre.y();
    if (dx * dx + dy * dy > r2) continue;
    const int ix = std::min(sub->nx - 1, static_cast<int>((p.x - sub->origin.x()) / cell));
    const int iy = std::min(sub->ny - 1, static_cast<int>((p.y - sub->origin.y()) / cell));
    const float t = sub->terrain[ix + static_cast<std::size_t>(sub->nx) * iy];
    if (!std::isfinite(t)) continue;
    out.points.emplace_back(static_cast<float>(dx), static_cast<float>(dy), p.z);
    out.height.push_back(std::clamp(p.z - t, 0.0f, clamp));
    out.terrain.push_back(t);
  }
  if (out.points.empty()) {
    return absl::InvalidArgumentError("BEV search: no sub-map point near the centre");
  }
  Compact(cell / 4, &out.points, &out.height, &out.terrain);
  return out;
}

double ScoreBevPose(const BevMap& map, const BevSubmap& sub, const Eigen::Isometry3d& T_map_aligned,
                    double* overlap) {
  const Level& fine = BevSearch::StateOf(map).fine;
  const Eigen::Matrix3d& R = T_map_aligned.linear();
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  const Eigen::Vector3d c = T_map_aligned * Eigen::Vector3d(sub.centre.x(), sub.centre.y(), 0.0);
  const int ux =
      static_cast<int>(std::lround((c.x() - fine.grid.origin.x()) / fine.grid.cell)) - fine.half;
  const int uy =
      static_cast<int>(std::lround((c.y() - fine.grid.origin.y()) / fine.grid.cell)) - fine.half;
  const Raster r = Rasterise(fine, sub.points, sub.height, sub.terrain, yaw);
  double ov = 0.0;
  const double s = Ncc(fine, r, ux, uy, &ov);
  if (overlap != nullptr) *overlap = ov;
  return s;
}

double AboveTopShare(const BevMap& map, const Cloud& cloud, const Eigen::Isometry3d& T_map_cloud,
                     double margin, std::size_t* on_map) {
  const BevGrid& g = BevSearch::StateOf(map).fine.grid;
  const Eigen::Matrix3f R = T_map_cloud.linear().cast<float>();
  const Eigen::Vector3f t = T_map_cloud.translation().cast<float>();
  std::size_t on = 0, above = 0;
  for (const PointT& p : cloud.points) {
    const Eigen::Vector3f q = R * p.getVector3fMap() + t;
    if (!q.allFinite()) continue;
    const double fx = (q.x() - g.origin.x()) / g.cell;
    const double fy = (q.y() - g.origin.y()) / g.cell;
    if (!(fx >= 0 && fy >= 0 && fx < g.nx && fy < g.ny)) continue;
    const int x = static_cast<int>(fx), y = static_cast<int>(fy);
    if (!std::isfinite(g.top[x + static_cast<std::size_t>(g.nx) * y])) continue;
    float highest = -std::numeric_limits<float>::infinity();
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int nx = x + dx, ny = y + dy;
        if (nx < 0 || ny < 0 || nx >= g.nx || ny >= g.ny) continue;
        const float v = g.top[nx + static_cast<std::size_t>(g.nx) * ny];
        if (std::isfinite(v)) highest = std::max(highest, v);
      }
    }
    ++on;
    if (q.z() > highest + margin) ++above;
  }
  if (on_map != nullptr) *on_map = on;
  return on > 0 ? static_cast<double>(above) / static_cast<double>(on) : 0.0;
}

absl::StatusOr<std::vector<BevCandidate>> SearchBev(const BevMap& map, const BevSubmap& sub,
                                                    const BevSearchParams& params,
                                                    BevSearchStats* stats) {
  if (absl::Status s = ValidateBevSearch(sub, params); !s.ok()) return s;
  const auto& m = BevSearch::StateOf(map);
  const Level& fine = m.fine;
  const Level& coarse = m.coarse;
  const int bins = std::max(1, static_cast<int>(std::lround(2 * M_PI / params.yaw_step)));
  const double step = 2 * M_PI / bins;
  BevSearchParams p = params;
  p.yaw_step = step;
  const int threads = params.threads > 0 ? params.threads : omp_get_max_threads();
  std::size_t cells0 = 0;
  std::vector<std::vector<Peak>> per_bin =
      CoarseSearch(coarse, sub, bins, step, p, threads, &cells0);
  std::vector<Peak> all;
  for (auto& v : per_bin) all.insert(all.end(), v.begin(), v.end());
  const std::vector<Peak> top = Distinct(std::move(all), coarse, p, p.coarse_candidates);

  const std::vector<Peak> best = RefineTop(fine, coarse, top, sub, p, threads);

  std::vector<BevCandidate> out;
  for (const Peak& q : best) out.push_back(CandidateOf(fine, sub, q));
  if (stats != nullptr) {
    stats->yaw_bins = bins;
    stats->fft_width = coarse.fft_nx;
    stats->fft_height = coarse.fft_ny;
    stats->submap_cells = cells0;
  }
  return out;
}

}  // namespace mapalign
