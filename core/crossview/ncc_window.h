// The inner sums of the BEV search's fine level (bev.cc): a sparse raster correlated with a grid
// at a small window of shifts, with an AVX2 kernel where the CPU has one. Both kernels add each
// shift's terms in the raster cells' order, so their sums are the same bit for bit.
#pragma once

#include <cstddef>
#include <vector>

namespace mapalign {

/// The widest window SumShiftsOfRow takes: shifts dx in [-kMaxShiftReach, kMaxShiftReach].
constexpr int kMaxShiftReach = 3;

/// The sums of a normalised correlation at the shifts dx = -reach..reach (lane dx + reach) of one
/// row offset: counts, sums of a, a^2, b, b^2 and a b over the pairs both sides observe.
struct ShiftSums {
  double n[8] = {}, sa[8] = {}, saa[8] = {}, sb[8] = {}, sbb[8] = {}, sab[8] = {};
};

/// A sparse raster: its observed cells' coordinates and values, in order.
struct RasterCells {
  std::vector<int> x, y;  ///< cell coordinates in the raster
  std::vector<float> a;   ///< cell values (finite)
};

/// The grid the raster is correlated with: nx x ny values, row-major (x fastest), NaN unobserved.
struct ShiftGrid {
  const float* values = nullptr;
  int nx = 0;
  int ny = 0;
};

/// Adds to *out, for every raster cell in order and every dx in [-reach, reach], the pair
/// (a, b) where b is the grid at (x + ux + dx, y + uy + dy) when that lies on the grid and is
/// finite. 0 <= reach <= kMaxShiftReach (larger values are clamped). `vectorised`: the AVX2
/// kernel when the CPU has AVX2 (otherwise, and when false, the scalar one); the sums are equal
/// bit for bit.
void SumShiftsOfRow(const RasterCells& cells, const ShiftGrid& grid, int ux, int uy, int dy,
                    int reach, bool vectorised, ShiftSums* out);

/// Whether SumShiftsOfRow's AVX2 kernel runs on this CPU.
bool HasVectorisedShiftSums();

}  // namespace mapalign
