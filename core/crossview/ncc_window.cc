#include "core/crossview/ncc_window.h"

#include <algorithm>
#include <cmath>
#include <limits>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define MAPALIGN_HAVE_AVX2_KERNEL 1
#endif

namespace mapalign {
namespace {

// The scalar kernel: lane by lane, cell by cell.
void SumScalar(const RasterCells& c, const ShiftGrid& g, int ux, int uy, int dy, int reach,
               ShiftSums* out) {
  for (std::size_t i = 0; i < c.a.size(); ++i) {
    const int my = c.y[i] + uy + dy;
    if (my < 0 || my >= g.ny) continue;
    const float* row = g.values + static_cast<std::size_t>(g.nx) * my;
    const int bx = c.x[i] + ux;
    const double a = c.a[i];
    for (int dx = -reach; dx <= reach; ++dx) {
      const int mx = bx + dx;
      if (mx < 0 || mx >= g.nx) continue;
      const double b = row[mx];
      if (std::isnan(b)) continue;
      const int l = dx + reach;
      out->n[l] += 1;
      out->sa[l] += a;
      out->saa[l] += a * a;
      out->sb[l] += b;
      out->sbb[l] += b * b;
      out->sab[l] += a * b;
    }
  }
}

#ifdef MAPALIGN_HAVE_AVX2_KERNEL
// The AVX2 kernel: the 8 lanes (shifts -reach..reach, the rest masked off) of one cell at once,
// two vectors of 4 doubles per sum. A pair that the scalar kernel skips (off the grid, NaN, a
// lane beyond the window) adds exact zeros here (a is finite), which leaves every sum as it was,
// and no FMA is allowed (target "avx2" alone), so each sum is the scalar kernel's bit for bit.
__attribute__((target("avx2"))) void SumAvx2(const RasterCells& c, const ShiftGrid& g, int ux,
                                             int uy, int dy, int reach, ShiftSums* out) {
  const int width = 2 * reach + 1;
  // The six sums, lanes 0-3 and 4-7 of each.
  double* const sums[6] = {out->n, out->sa, out->saa, out->sb, out->sbb, out->sab};
  __m256d acc[12];
  for (int s = 0; s < 6; ++s) {
    acc[2 * s] = _mm256_loadu_pd(sums[s]);
    acc[2 * s + 1] = _mm256_loadu_pd(sums[s] + 4);
  }
  // Lanes inside the window.
  alignas(32) float lane_on[8];
  for (int l = 0; l < 8; ++l) lane_on[l] = l < width ? 1.0f : 0.0f;
  const __m256 window = _mm256_cmp_ps(_mm256_load_ps(lane_on), _mm256_setzero_ps(), _CMP_NEQ_OQ);
  const __m256 one = _mm256_set1_ps(1.0f);
  alignas(32) float edge[8];
  for (std::size_t i = 0; i < c.a.size(); ++i) {
    const int my = c.y[i] + uy + dy;
    if (my < 0 || my >= g.ny) continue;
    const float* row = g.values + static_cast<std::size_t>(g.nx) * my;
    const int x0 = c.x[i] + ux - reach;
    __m256 b;
    if (x0 >= 0 && x0 + 8 <= g.nx) {
      b = _mm256_loadu_ps(row + x0);
    } else {  // near the grid's edge: lanes off the grid are unobserved
      for (int l = 0; l < 8; ++l) {
        const int mx = x0 + l;
        edge[l] = (mx >= 0 && mx < g.nx) ? row[mx] : std::numeric_limits<float>::quiet_NaN();
      }
      b = _mm256_load_ps(edge);
    }
    const __m256 on = _mm256_and_ps(_mm256_cmp_ps(b, b, _CMP_ORD_Q), window);
    const __m256 bf = _mm256_and_ps(b, on);  // NaN and masked lanes: +0
    const __m256 mf = _mm256_and_ps(one, on);
    const __m256d b0 = _mm256_cvtps_pd(_mm256_castps256_ps128(bf));
    const __m256d b1 = _mm256_cvtps_pd(_mm256_extractf128_ps(bf, 1));
    const __m256d m0 = _mm256_cvtps_pd(_mm256_castps256_ps128(mf));
    const __m256d m1 = _mm256_cvtps_pd(_mm256_extractf128_ps(mf, 1));
    const double ad = c.a[i];
    const __m256d a = _mm256_set1_pd(ad);
    const __m256d aa = _mm256_set1_pd(ad * ad);
    // The terms in the sums' order: 1, a, a^2, b, b^2, a b (masked: exact zeros).
    const __m256d term[12] = {m0,
                              m1,
                              _mm256_mul_pd(a, m0),
                              _mm256_mul_pd(a, m1),
                              _mm256_mul_pd(aa, m0),
                              _mm256_mul_pd(aa, m1),
                              b0,
                              b1,
                              _mm256_mul_pd(b0, b0),
                              _mm256_mul_pd(b1, b1),
                              _mm256_mul_pd(a, b0),
                              _mm256_mul_pd(a, b1)};
    for (int t = 0; t < 12; ++t) acc[t] = _mm256_add_pd(acc[t], term[t]);
  }
  for (int s = 0; s < 6; ++s) {
    _mm256_storeu_pd(sums[s], acc[2 * s]);
    _mm256_storeu_pd(sums[s] + 4, acc[2 * s + 1]);
  }
}
#endif

}  // namespace

bool HasVectorisedShiftSums() {
#ifdef MAPALIGN_HAVE_AVX2_KERNEL
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
#else
  return false;
#endif
}

void SumShiftsOfRow(const RasterCells& cells, const ShiftGrid& grid, int ux, int uy, int dy,
                    int reach, bool vectorised, ShiftSums* out) {
  reach = std::clamp(reach, 0, kMaxShiftReach);
#ifdef MAPALIGN_HAVE_AVX2_KERNEL
  if (vectorised && HasVectorisedShiftSums()) {
    SumAvx2(cells, grid, ux, uy, dy, reach, out);
    return;
  }
#endif
  SumScalar(cells, grid, ux, uy, dy, reach, out);
}

}  // namespace mapalign
