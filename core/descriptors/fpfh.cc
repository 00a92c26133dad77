// FPFH (Rusu 2009) with PCL's definitions, restructured for speed.
//
// pcl::FPFHEstimationOMP searches every neighbourhood twice (once for the SPFH, once for the
// weighting), sorts each result, evaluates every pair of points twice (p -> q and q -> p) and reads
// its SPFH table column-wise. Measured on the 3DMatch sub-map (5,023 points at 5 cm, 116 neighbours
// each, 2 cores) that costs 99 ms, of which 15 ms is the second, sorted search and ~18 ms the
// second evaluation of each pair. Here each neighbourhood is searched once (unsorted) and kept,
// each unordered pair is evaluated once with PCL's pair features, and the SPFH table is row-major:
// 44 ms for the same descriptors (at most 1e-4 from PCL's on a histogram summing to 100, here and
// on the 43k-point simulated outdoor map; tests/features_test.cc checks it against PCL). The pair
// features are inline (PairFeatures: pcl::computePairFeatures' operations without its two acosf
// where they cannot matter) and the binning is floor-free, bit-identical to PCL's operations on the
// 3DMatch, HDL-400 and KITTI sub-maps and both simulated maps; and the pipeline's dense path passes
// the neighbourhoods it searched for the normals (SearchNeighbourhoods at the descriptor radius),
// so the search is done once for both. Memory while it runs: 10 bytes per neighbour of each
// described point (`mapalign index` of the 617k-point simulated outdoor map, 43k points at 0.5 m, 2
// m radius, peaks at 148 MB in all, of which the shared search holds each neighbour's squared
// distance until the normals are done).
//
// Why one evaluation serves both directions: the pair features pick as "source" the point whose
// normal makes the smaller angle with the connecting line, so (p, q) and (q, p) give the same
// (f1, f2, f3) unless the two angles tie exactly; a tie is evaluated in both directions.
#include <omp.h>
#include <pcl/common/point_tests.h>
#include <pcl/features/pfh_tools.h>
#include <pcl/kdtree/kdtree_flann.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/descriptors/descriptor_set.h"
#include "core/descriptors/keypoint_input.h"

namespace mapalign {
namespace {

constexpr int kBins = 11;  // per feature; FPFH = 3 x 11
constexpr std::uint8_t kNoPair = 255;

// PCL's binning of one feature value already scaled to [0, kBins): floor, clamped; NaN -> bin 0
// (where PCL's integer conversion of NaN ends after its clamp). The features are bounded, so
// `scaled` is NaN or finite; for finite scaled >= 0 truncation is floor (std::floor is a libm call
// in the portable build, three per pair).
inline std::uint8_t Bin(double scaled) {
  if (!(scaled >= 0)) return 0;
  if (scaled >= kBins - 1) return kBins - 1;
  return static_cast<std::uint8_t>(scaled);
}

// pcl::computePairFeatures (pcl/features/pfh_tools.h, PCL 1.13), the same operations in the same
// order, except that its choice of source point compares acos(|cos a|) with acos(|cos b|) through
// the cosines where they are more than 1e-5 apart (acos is decreasing with slope <= -1 on [0, 1],
// so such cosines give angles far more than acosf's 1-ulp error apart and the comparison cannot
// differ); nearer cosines, and NaN, go through acos as in PCL. Two acosf per pair were a tenth of
// the sub-map's FPFH time.
// `tie` (if given) is set when (p2, n2) -> (p1, n1) may give other features: the source test ties
// exactly or is undefined (a non-finite normal makes the pair one-sided).
inline bool PairFeatures(const Eigen::Vector4f& p1, const Eigen::Vector4f& n1,
                         const Eigen::Vector4f& p2, const Eigen::Vector4f& n2, float& f1, float& f2,
                         float& f3, bool* tie = nullptr) {
  Eigen::Vector4f dp2p1 = p2 - p1;
  dp2p1[3] = 0.0f;
  const float f4 = dp2p1.norm();
  if (f4 == 0.0f) return false;
  Eigen::Vector4f n1_copy = n1, n2_copy = n2;
  n1_copy[3] = n2_copy[3] = 0.0f;
  const float angle1 = n1_copy.dot(dp2p1) / f4;
  const float angle2 = n2_copy.dot(dp2p1) / f4;
  const float c1 = std::fabs(angle1);
  const float c2 = std::fabs(angle2);
  bool swap = false;
  if (std::fabs(c1 - c2) > 1e-5f) {
    swap = c1 < c2;
    if (tie != nullptr) *tie = false;
  } else {
    const float a1 = std::acos(c1);
    const float a2 = std::acos(c2);
    swap = a1 > a2;
    if (tie != nullptr) *tie = !(a1 < a2 || a1 > a2);
  }
  if (swap) {
    n1_copy = n2;
    n2_copy = n1;
    n1_copy[3] = n2_copy[3] = 0.0f;
    dp2p1 *= (-1);
    f3 = -angle2;
  } else {
    f3 = angle1;
  }
  Eigen::Vector4f v = dp2p1.cross3(n1_copy);
  const float v_norm = v.norm();
  if (v_norm == 0.0f) return false;
  v /= v_norm;
  Eigen::Vector4f w = n1_copy.cross3(v);
  v[3] = 0.0f;
  f2 = v.dot(n2_copy);
  w[3] = 0.0f;
  f1 = std::atan2(w.dot(n2_copy), n1_copy.dot(n2_copy));
  return true;
}

// The three bins of the pair (p1, n1) -> (p2, n2), or false where PCL skips the pair.
inline bool PairBins(const Eigen::Vector4f& p1, const Eigen::Vector4f& n1,
                     const Eigen::Vector4f& p2, const Eigen::Vector4f& n2, std::uint8_t* bins,
                     bool* tie = nullptr) {
  float f1 = 0, f2 = 0, f3 = 0;
  if (!PairFeatures(p1, n1, p2, n2, f1, f2, f3, tie)) return false;
  bins[0] = Bin(kBins * ((f1 + M_PI) * (1.0 / (2.0 * M_PI))));
  bins[1] = Bin(kBins * ((f2 + 1.0) * 0.5));
  bins[2] = Bin(kBins * ((f3 + 1.0) * 0.5));
  return true;
}

// ComputeFpfh's input checks: the key-point input, and `neighbourhoods` (if given) fit `surface`.
absl::Status CheckFpfhInput(const CloudConstPtr& surface, const NormalCloudConstPtr& normals,
                            const std::vector<int>& keypoints, const DescriptorParams& params,
                            const Neighbourhoods* neighbourhoods) {
  if (absl::Status s =
          internal::CheckKeypointInput("FPFH", surface, normals, keypoints, params.radius);
      !s.ok()) {
    return s;
  }
  if (neighbourhoods != nullptr && (neighbourhoods->radius != params.radius ||
                                    neighbourhoods->indices.size() != surface->size())) {
    return absl::InvalidArgumentError(
        "FPFH: the neighbourhoods given were not searched on this cloud at the descriptor radius");
  }
  return absl::OkStatus();
}

// Rows: every point whose SPFH is needed (the key-points, then their neighbours), each with its
// neighbourhood (nbrs[r]: into `searched`, or into the caller's Neighbourhoods).
struct SpfhRows {
  explicit SpfhRows(int n) : row_of(n, -1) {}

  std::vector<int> row_of;  // point -> row, -1 where the point needs no SPFH
  std::vector<int> rows;    // row -> point
  std::vector<pcl::Indices> searched;
  std::vector<const pcl::Indices*> nbrs;
};

// Sets the neighbourhoods of rows `from`.. of `sr`: taken from `neighbourhoods` if given, else
// searched in `tree` (then every row's pointer is renewed, as `searched` may have moved).
void SearchRows(const Cloud& cloud, const pcl::KdTreeFLANN<PointT>& tree,
                const Neighbourhoods* neighbourhoods, const DescriptorParams& params, int threads,
                std::size_t from, SpfhRows* sr) {
  const std::vector<int>& rows = sr->rows;
  std::vector<pcl::Indices>& searched = sr->searched;
  std::vector<const pcl::Indices*>& nbrs = sr->nbrs;
  nbrs.resize(rows.size());
  if (neighbourhoods != nullptr) {
    for (std::size_t r = from; r < rows.size(); ++r) nbrs[r] = &neighbourhoods->indices[rows[r]];
    return;
  }
  searched.resize(rows.size());
  for (std::size_t r = 0; r < rows.size(); ++r) nbrs[r] = &searched[r];
#pragma omp parallel num_threads(threads)
  {
    std::vector<float> d2;
#pragma omp for schedule(dynamic, 64)
    for (std::ptrdiff_t r = static_cast<std::ptrdiff_t>(from);
         r < static_cast<std::ptrdiff_t>(rows.size()); ++r) {
      const PointT& p = cloud[rows[r]];
      if (pcl::isFinite(p)) {
        tree.radiusSearch(p, params.radius, searched[r], d2);
      }
    }
  }
}

// Fills `sr`: a row per key-point, then one per neighbour of a key-point, each with its
// neighbourhood.
void GatherRows(const Cloud& cloud, const pcl::KdTreeFLANN<PointT>& tree,
                const std::vector<int>& keypoints, const Neighbourhoods* neighbourhoods,
                const DescriptorParams& params, int threads, SpfhRows* sr) {
  std::vector<int>& row_of = sr->row_of;
  std::vector<int>& rows = sr->rows;
  const std::vector<const pcl::Indices*>& nbrs = sr->nbrs;
  for (int k : keypoints) {
    if (row_of[k] < 0) {
      row_of[k] = static_cast<int>(rows.size());
      rows.push_back(k);
    }
  }
  const std::size_t keypoint_rows = rows.size();
  SearchRows(cloud, tree, neighbourhoods, params, threads, 0, sr);
  for (std::size_t r = 0; r < keypoint_rows; ++r) {
    for (int q : *nbrs[r]) {
      if (row_of[q] < 0) {
        row_of[q] = static_cast<int>(rows.size());
        rows.push_back(q);
      }
    }
  }
  SearchRows(cloud, tree, neighbourhoods, params, threads, keypoint_rows, sr);
}

// Six bins per (row r, neighbour j) from bins[(offset[r] + j) * 6]; kNoPair where not evaluated.
struct PairTable {
  std::vector<std::size_t> offset;
  std::vector<std::uint8_t> bins;
};

// Each unordered pair among rows once (from the lower point index), plus pairs to points that
// need no SPFH of their own. Forward bins in slot 0..2, the reverse direction's in 3..5.
PairTable EvaluatePairs(const Cloud& cloud, const NormalCloud& nrm, const SpfhRows& sr,
                        int threads) {
  const std::vector<int>& row_of = sr.row_of;
  const std::vector<int>& rows = sr.rows;
  const std::vector<const pcl::Indices*>& nbrs = sr.nbrs;
  std::vector<std::size_t> offset(rows.size() + 1, 0);
  for (std::size_t r = 0; r < rows.size(); ++r) offset[r + 1] = offset[r] + nbrs[r]->size();
  std::vector<std::uint8_t> bins(offset.back() * 6, kNoPair);
#pragma omp parallel for num_threads(threads) schedule(dynamic, 64)
  for (std::ptrdiff_t r = 0; r < static_cast<std::ptrdiff_t>(rows.size()); ++r) {
    const int p = rows[r];
    const Eigen::Vector4f pp = cloud[p].getVector4fMap();
    const Eigen::Vector4f np = nrm[p].getNormalVector4fMap();
    const pcl::Indices& nb = *nbrs[r];
    for (std::size_t j = 0; j < nb.size(); ++j) {
      const int q = nb[j];
      if (q == p || (row_of[q] >= 0 && q < p)) continue;
      std::uint8_t* b = &bins[(offset[r] + j) * 6];
      const Eigen::Vector4f pq = cloud[q].getVector4fMap();
      const Eigen::Vector4f nq = nrm[q].getNormalVector4fMap();
      bool tie = true;
      if (!PairBins(pp, np, pq, nq, b, &tie)) b[0] = kNoPair;
      if (row_of[q] < 0) continue;
      if (b[0] != kNoPair && !tie) {
        b[3] = b[0];
        b[4] = b[1];
        b[5] = b[2];
      } else if (!PairBins(pq, nq, pp, np, b + 3)) {
        b[3] = kNoPair;
      }
    }
  }
  return {std::move(offset), std::move(bins)};
}

// The SPFH bin counts of every row (3 * kBins each), each evaluated direction in its source's row.
std::vector<std::uint32_t> CountSpfhBins(const SpfhRows& sr, const PairTable& table) {
  const std::vector<int>& row_of = sr.row_of;
  const std::vector<int>& rows = sr.rows;
  const std::vector<const pcl::Indices*>& nbrs = sr.nbrs;
  const std::vector<std::size_t>& offset = table.offset;
  const std::vector<std::uint8_t>& bins = table.bins;
  std::vector<std::uint32_t> counts(rows.size() * 3 * kBins, 0);
  auto add = [&](int row, const std::uint8_t* b) {
    std::uint32_t* h = &counts[static_cast<std::size_t>(row) * 3 * kBins];
    ++h[b[0]];
    ++h[kBins + b[1]];
    ++h[2 * kBins + b[2]];
  };
  for (std::size_t r = 0; r < rows.size(); ++r) {
    for (std::size_t j = 0; j < nbrs[r]->size(); ++j) {
      const std::uint8_t* b = &bins[(offset[r] + j) * 6];
      if (b[0] != kNoPair) add(static_cast<int>(r), b);
      if (b[3] != kNoPair) add(row_of[(*nbrs[r])[j]], b + 3);
    }
  }
  return counts;
}

// SPFH of every row from its counts: each pair weighted 100 / (neighbours - 1) as in PCL.
std::vector<float> SpfhFromCounts(const SpfhRows& sr, const std::vector<std::uint32_t>& counts) {
  const std::vector<int>& rows = sr.rows;
  const std::vector<const pcl::Indices*>& nbrs = sr.nbrs;
  std::vector<float> spfh(counts.size(), 0.0f);
  for (std::size_t r = 0; r < rows.size(); ++r) {
    if (nbrs[r]->size() < 2) continue;
    const float incr = 100.0f / static_cast<float>(nbrs[r]->size() - 1);
    // PCL adds incr once per pair, in float; m equal addends give the same float in any order.
    for (int k = 0; k < 3 * kBins; ++k) {
      float v = 0.0f;
      for (std::uint32_t m = 0; m < counts[r * 3 * kBins + k]; ++m) v += incr;
      spfh[r * 3 * kBins + k] = v;
    }
  }
  return spfh;
}

// FPFH of each key-point (3 * kBins per key-point, NaN where it has no neighbours): its
// neighbours' SPFH weighted by 1 / squared distance, each of the three sub-histograms scaled to
// sum to 100 (PCL's weightPointSPFHSignature; the point itself is skipped).
std::vector<float> WeightSpfh(const Cloud& cloud, const std::vector<int>& keypoints,
                              const SpfhRows& sr, const std::vector<float>& spfh, int threads) {
  const std::vector<int>& row_of = sr.row_of;
  const std::vector<const pcl::Indices*>& nbrs = sr.nbrs;
  std::vector<float> out(keypoints.size() * 3 * kBins, std::numeric_limits<float>::quiet_NaN());
#pragma omp parallel for num_threads(threads) schedule(dynamic, 64)
  for (std::ptrdiff_t i = 0; i < static_cast<std::ptrdiff_t>(keypoints.size()); ++i) {
    const int p = keypoints[i];
    const pcl::Indices& nb = *nbrs[row_of[p]];
    if (nb.empty()) continue;
    // PCL's arithmetic: each term s * w rounded to float, the bins summed in float, the
    // sub-histogram totals in double (here per bin, so that the loop vectorises). It matters: with
    // the totals taken from the float bins, a sub-histogram with one occupied bin becomes exactly
    // 100 and many descriptors exact duplicates, which made FLANN's k-means tree of the simulated
    // outdoor map 30 % slower to search (and 4 fewer successes in 40 trials).
    float h[3 * kBins] = {};
    double hd[3 * kBins] = {};
    const Eigen::Vector3f pp = cloud[p].getVector3fMap();
    for (int q : nb) {
      const float d2 = (cloud[q].getVector3fMap() - pp).squaredNorm();
      if (d2 == 0) continue;
      const float w = 1.0f / d2;
      const float* s = &spfh[static_cast<std::size_t>(row_of[q]) * 3 * kBins];
      for (int k = 0; k < 3 * kBins; ++k) {
        const float v = s[k] * w;
        h[k] += v;
        hd[k] += v;
      }
    }
    double sum[3] = {0.0, 0.0, 0.0};
    for (int k = 0; k < 3 * kBins; ++k) sum[k / kBins] += hd[k];
    float* o = &out[static_cast<std::size_t>(i) * 3 * kBins];
    for (int f = 0; f < 3; ++f) {
      const double scale = sum[f] != 0 ? 100.0 / sum[f] : 1.0;
      for (int k = f * kBins; k < (f + 1) * kBins; ++k) o[k] = static_cast<float>(h[k] * scale);
    }
  }
  return out;
}

}  // namespace

absl::StatusOr<DescriptorSet> ComputeFpfh(const CloudConstPtr& surface,
                                          const NormalCloudConstPtr& normals,
                                          const std::vector<int>& keypoints,
                                          const DescriptorParams& params,
                                          const Neighbourhoods* neighbourhoods) {
  if (absl::Status s = CheckFpfhInput(surface, normals, keypoints, params, neighbourhoods);
      !s.ok()) {
    return s;
  }
  DescriptorSet set;
  set.kind = DescriptorKind::kFpfh;
  set.dim = 3 * kBins;
  if (keypoints.empty()) return set;
  const Cloud& cloud = *surface;
  const NormalCloud& nrm = *normals;
  const int threads = params.threads > 0 ? params.threads : omp_get_max_threads();
  const int n = static_cast<int>(cloud.size());
  static_assert(std::is_same_v<pcl::Indices, std::vector<int>>, "Neighbourhoods hold pcl::Indices");

  pcl::KdTreeFLANN<PointT> tree(/*sorted=*/false);
  if (neighbourhoods == nullptr) tree.setInputCloud(surface);

  SpfhRows sr(n);
  GatherRows(cloud, tree, keypoints, neighbourhoods, params, threads, &sr);
  PairTable table = EvaluatePairs(cloud, nrm, sr, threads);
  const std::vector<std::uint32_t> counts = CountSpfhBins(sr, table);
  table.bins = {};
  const std::vector<float> spfh = SpfhFromCounts(sr, counts);
  const std::vector<float> out = WeightSpfh(cloud, keypoints, sr, spfh, threads);
  for (std::size_t i = 0; i < keypoints.size(); ++i) {
    AppendIfFinite(set, &out[i * 3 * kBins], cloud[keypoints[i]].getVector3fMap(), keypoints[i]);
  }
  return set;
}

}  // namespace mapalign
