// Compatibility graph + maximum clique + GNC-TLS (see clique.h for the papers and the bounds).
//
// Vertex labels: after the core decomposition the vertices are relabelled by descending core number
// (ties: higher degree, then the original order), so that "the first set bit" of a candidate set
// is its most promising member. That makes the greedy clique of a seed cost O(clique x words), and
// every step is a pure function of the input: no randomness, no dependence on threads.
#include "core/estimation/clique.h"

#include <omp.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <numeric>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace mapalign {
namespace {

// Selected cliques solved per returned candidate: more than one per slot, because cliques of
// one basin merge after the solve and junk cliques (small, random) lose on inliers.
constexpr int kPoolFactor = 4;
// A clique sharing at least this share of its members with a better selected one is the same
// hypothesis seen from another seed: not solved again.
constexpr double kMaxSharedMembers = 0.5;
// Least-squares re-fits on all pairs (as RANSAC's): the clique's solve is biased by its noise.
constexpr int kRefitRounds = 3;

using Word = std::uint64_t;

// Dense symmetric adjacency bit matrix: row v has `words` 64-bit words.
class BitGraph {
 public:
  explicit BitGraph(int n)
      : n_(n), words_((n + 63) / 64), bits_(static_cast<std::size_t>(n) * words_, 0) {}
  int size() const { return n_; }
  int words() const { return words_; }
  Word* row(int v) { return bits_.data() + static_cast<std::size_t>(v) * words_; }
  const Word* row(int v) const { return bits_.data() + static_cast<std::size_t>(v) * words_; }
  bool Has(int v, int u) const { return (row(v)[u >> 6] >> (u & 63)) & 1ULL; }
  void Set(int v, int u) { row(v)[u >> 6] |= 1ULL << (u & 63); }

 private:
  int n_;
  int words_;
  std::vector<Word> bits_;
};

int FirstBit(const Word* set, int words) {
  for (int w = 0; w < words; ++w) {
    if (set[w] != 0) return (w << 6) + __builtin_ctzll(set[w]);
  }
  return -1;
}

bool Empty(const Word* set, int words) {
  for (int w = 0; w < words; ++w) {
    if (set[w] != 0) return false;
  }
  return true;
}

void Clear(Word* set, int v) { set[v >> 6] &= ~(1ULL << (v & 63)); }

double RotationAngle(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const double c = ((a.transpose() * b).trace() - 1.0) / 2.0;
  return std::acos(std::clamp(c, -1.0, 1.0));
}

absl::Status Validate(const PointPairs& pairs, const CliqueParams& p) {
  if (pairs.source.size() != pairs.target.size()) {
    return absl::InvalidArgumentError("EstimateClique: source and target sizes differ");
  }
  if (!pairs.weight.empty() && pairs.weight.size() != pairs.source.size()) {
    return absl::InvalidArgumentError("EstimateClique: weight size differs from the pair count");
  }
  if (pairs.size() > static_cast<std::size_t>(std::numeric_limits<int>::max())) {
    return absl::InvalidArgumentError("EstimateClique: too many pairs for int indices");
  }
  if (!(p.noise_bound > 0.0) || !std::isfinite(p.noise_bound)) {
    return absl::InvalidArgumentError("EstimateClique: noise_bound must be finite and > 0");
  }
  if (!(p.inlier_threshold >= 0.0) || !std::isfinite(p.inlier_threshold)) {
    return absl::InvalidArgumentError("EstimateClique: inlier_threshold must be finite and >= 0");
  }
  if (!(p.max_tilt >= 0.0) || !(p.max_tilt < M_PI / 2)) {
    return absl::InvalidArgumentError("EstimateClique: max_tilt must be in [0, pi/2)");
  }
  if (p.max_correspondences < 3 || p.max_search_nodes < 0 || p.max_search_words < 0 ||
      p.min_clique < 2 || p.max_candidates < 1 || p.gnc_max_iterations < 1 ||
      !(p.gnc_factor > 1.0) || !std::isfinite(p.gnc_factor) || !(p.distinct_translation >= 0.0) ||
      !(p.distinct_rotation >= 0.0) || p.threads < 0) {
    return absl::InvalidArgumentError(
        "EstimateClique: max_correspondences >= 3, max_search_nodes/words >= 0, min_clique >= 2, "
        "max_candidates >= 1, gnc_max_iterations >= 1, gnc_factor > 1, distinct_* and threads >= "
        "0");
  }
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if (!pairs.source[i].allFinite() || !pairs.target[i].allFinite()) {
      return absl::InvalidArgumentError("EstimateClique: non-finite point in the pairs");
    }
    if (!pairs.weight.empty() && !std::isfinite(pairs.weight[i])) {
      return absl::InvalidArgumentError("EstimateClique: non-finite weight");
    }
  }
  return absl::OkStatus();
}

// The capped vertex set, ascending pair indices.
std::vector<int> SelectVertices(const PointPairs& pairs, int cap) {
  const int n = static_cast<int>(pairs.size());
  std::vector<int> sel;
  if (n <= cap) {
    sel.resize(n);
    std::iota(sel.begin(), sel.end(), 0);
    return sel;
  }
  if (!pairs.weight.empty()) {
    std::vector<int> order(n);
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&](int a, int b) { return pairs.weight[a] > pairs.weight[b]; });
    sel.assign(order.begin(), order.begin() + cap);
    std::sort(sel.begin(), sel.end());
    return sel;
  }
  sel.reserve(cap);
  for (int k = 0; k < cap; ++k) {
    sel.push_back(static_cast<int>(static_cast<std::int64_t>(k) * n / cap));
  }
  return sel;
}

// Length consistency of two correspondences (clique.h).
// yaw_only: a tilt e between the frames moves the height difference of an edge of length D by up
// to D sin e and its horizontal length by up to |dz| sin e + D (1 - cos e); both are added to 2
// beta.
struct Consistency {
  double tol;       // 2 beta
  double sin_tilt;  // yaw_only
  double one_minus_cos_tilt;
  bool yaw_only;
  bool operator()(const Eigen::Vector3d& ds, const Eigen::Vector3d& dt) const {
    if (!yaw_only) return std::abs(ds.norm() - dt.norm()) <= tol;
    const double d = std::sqrt(std::max(ds.squaredNorm(), dt.squaredNorm()));
    if (std::abs(ds.z() - dt.z()) > tol + sin_tilt * d) return false;
    const double hs = ds.head<2>().norm();
    const double ht = dt.head<2>().norm();
    const double dz = std::max(std::abs(ds.z()), std::abs(dt.z()));
    return std::abs(hs - ht) <= tol + dz * sin_tilt + d * one_minus_cos_tilt;
  }
};

// Batagelj & Zaversnik, "An O(m) Algorithm for Cores Decomposition of Networks" (2003): core
// numbers and the degeneracy order (the order of removal).
void CoreDecomposition(const std::vector<std::vector<int>>& adj, std::vector<int>* core,
                       std::vector<int>* order) {
  const int n = static_cast<int>(adj.size());
  std::vector<int> deg(n);
  int max_deg = 0;
  for (int v = 0; v < n; ++v) {
    deg[v] = static_cast<int>(adj[v].size());
    max_deg = std::max(max_deg, deg[v]);
  }
  std::vector<int> bin(max_deg + 2, 0);
  for (int v = 0; v < n; ++v) ++bin[deg[v]];
  int start = 0;
  for (int d = 0; d <= max_deg; ++d) {
    const int num = bin[d];
    bin[d] = start;
    start += num;
  }
  std::vector<int> pos(n), vert(n);
  for (int v = 0; v < n; ++v) {
    pos[v] = bin[deg[v]];
    vert[pos[v]] = v;
    ++bin[deg[v]];
  }
  for (int d = max_deg; d >= 1; --d) bin[d] = bin[d - 1];
  bin[0] = 0;
  for (int i = 0; i < n; ++i) {
    const int v = vert[i];
    for (const int u : adj[v]) {
      if (deg[u] > deg[v]) {
        const int du = deg[u];
        const int pu = pos[u];
        const int pw = bin[du];
        const int w = vert[pw];
        if (u != w) {
          pos[u] = pw;
          vert[pu] = w;
          pos[w] = pu;
          vert[pw] = u;
        }
        ++bin[du];
        --deg[u];
      }
    }
  }
  *core = deg;
  *order = vert;
}

// Branch and bound for a maximum clique with the greedy-colouring bound (Tomita & Seki 2003,
// bitset form of San Segundo et al. 2011), under a node budget.
class MaxCliqueSearch {
 public:
  MaxCliqueSearch(const BitGraph& g, std::int64_t node_budget, std::int64_t word_budget)
      : g_(g), node_budget_(node_budget), word_budget_(word_budget) {}

  // Searches cliques containing `seed` within `candidates` (its neighbours later in the
  // degeneracy order); raises best() when a larger one is found.
  void Run(int seed, const std::vector<Word>& candidates) {
    clique_.assign(1, seed);
    if (Empty(candidates.data(), g_.words())) {
      Offer();
      return;
    }
    Expand(candidates, 0);
  }

  void SetBest(const std::vector<int>& clique) { best_ = clique; }
  const std::vector<int>& best() const { return best_; }
  std::int64_t nodes() const { return nodes_; }
  bool exhausted() const { return exhausted_ || nodes_ >= node_budget_; }

 private:
  void Offer() {
    if (clique_.size() > best_.size()) best_ = clique_;
  }

  void Expand(std::vector<Word> p, std::size_t depth) {
    const int words = g_.words();
    // A node's colouring costs about 2 |p| words: with large cliques (hundreds of inliers) few
    // nodes take long, so the work is bounded as well as the node count.
    std::int64_t size = 0;
    for (int w = 0; w < words; ++w) size += __builtin_popcountll(p[w]);
    words_done_ += 2 * (size + 1) * words;
    if (nodes_ >= node_budget_ || words_done_ > word_budget_) {
      exhausted_ = true;
      return;
    }
    ++nodes_;
    if (scratch_.size() <= depth) scratch_.resize(depth + 1);
    std::vector<int>& order = scratch_[depth].order;
    std::vector<int>& color = scratch_[depth].color;
    order.clear();
    color.clear();
    // Greedy colouring: colour classes are independent sets, so a clique takes at most one
    // vertex of each; |clique| + colour bounds what a branch can still reach.
    std::vector<Word> uncolored = p;
    std::vector<Word> q(words);
    int k = 0;
    while (!Empty(uncolored.data(), words)) {
      ++k;
      q = uncolored;
      for (int v = FirstBit(q.data(), words); v >= 0; v = FirstBit(q.data(), words)) {
        Clear(uncolored.data(), v);
        Clear(q.data(), v);
        const Word* nv = g_.row(v);
        for (int w = 0; w < words; ++w) q[w] &= ~nv[w];
        order.push_back(v);
        color.push_back(k);
      }
    }
    // Copies: deeper levels reuse scratch_[depth + 1...], never this level's vectors, but the
    // vectors may move when scratch_ grows.
    const std::vector<int> ord = order;
    const std::vector<int> col = color;
    std::vector<Word> np(words);
    for (int i = static_cast<int>(ord.size()) - 1; i >= 0; --i) {
      if (clique_.size() + static_cast<std::size_t>(col[i]) <= best_.size()) return;
      if (exhausted()) return;
      const int v = ord[i];
      const Word* nv = g_.row(v);
      for (int w = 0; w < words; ++w) np[w] = p[w] & nv[w];
      clique_.push_back(v);
      if (Empty(np.data(), words)) {
        Offer();
      } else {
        Expand(np, depth + 1);
      }
      clique_.pop_back();
      Clear(p.data(), v);
    }
  }

  struct Level {
    std::vector<int> order, color;
  };
  const BitGraph& g_;
  const std::int64_t node_budget_;
  const std::int64_t word_budget_;
  std::int64_t nodes_ = 0;
  std::int64_t words_done_ = 0;
  bool exhausted_ = false;
  std::vector<int> clique_;
  std::vector<int> best_;
  std::vector<Level> scratch_;
};

Eigen::Isometry3d SolveWeighted(const PointPairs& pairs, const std::vector<double>& w, bool yaw) {
  return yaw ? SolveYaw(pairs, {}, w) : SolveRigidWeighted(pairs, w);
}

Eigen::Isometry3d SolveIndices(const PointPairs& pairs, const std::vector<int>& idx, bool yaw) {
  return yaw ? SolveYaw(pairs, idx) : SolveRigid(pairs, idx);
}

// GNC-TLS (Yang et al. 2020, Sec. IV, TLS row of Table I): weights graduate from the convex
// surrogate (mu small) to the truncated least squares cost (mu large) with threshold beta.
Eigen::Isometry3d GncTls(const PointPairs& sub, double beta, const CliqueParams& p) {
  const std::size_t m = sub.size();
  const int min_pairs = p.yaw_only ? 2 : 3;
  std::vector<double> w(m, 1.0);
  Eigen::Isometry3d T = SolveWeighted(sub, w, p.yaw_only);
  const double cbar2 = beta * beta;
  std::vector<double> r2(m);
  const auto residuals = [&] {
    double max_r2 = 0.0;
    for (std::size_t i = 0; i < m; ++i) {
      r2[i] = (T * sub.source[i] - sub.target[i]).squaredNorm();
      max_r2 = std::max(max_r2, r2[i]);
    }
    return max_r2;
  };
  const double max_r2 = residuals();
  if (max_r2 <= cbar2) return T;  // every member within beta: least squares is the TLS optimum
  double mu = cbar2 / std::max(2.0 * max_r2 - cbar2, 1e-12);
  for (int it = 0; it < p.gnc_max_iterations; ++it) {
    const double upper = (mu + 1.0) / mu * cbar2;
    const double lower = mu / (mu + 1.0) * cbar2;
    int positive = 0;
    double non_binary = 0.0;
    for (std::size_t i = 0; i < m; ++i) {
      if (r2[i] >= upper) {
        w[i] = 0.0;
      } else if (r2[i] <= lower) {
        w[i] = 1.0;
      } else {
        w[i] = std::sqrt(cbar2 * mu * (mu + 1.0) / r2[i]) - mu;
      }
      positive += w[i] > 0.0 ? 1 : 0;
      non_binary += w[i] * (1.0 - w[i]);
    }
    if (positive < min_pairs) break;
    T = SolveWeighted(sub, w, p.yaw_only);
    residuals();
    if (non_binary < 1e-9) break;
    mu *= p.gnc_factor;
  }
  return T;
}

std::vector<int> InlierIndices(const PointPairs& pairs, const Eigen::Isometry3d& T, double thr2) {
  std::vector<int> idx;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if ((T * pairs.source[i] - pairs.target[i]).squaredNorm() < thr2)
      idx.push_back(static_cast<int>(i));
  }
  return idx;
}

Candidate Refit(const PointPairs& pairs, const Eigen::Isometry3d& start, double thr2, bool yaw) {
  Candidate best;
  best.T_target_source = start;
  best.inlier_indices = InlierIndices(pairs, start, thr2);
  for (int round = 0; round < kRefitRounds && best.inlier_indices.size() >= 3; ++round) {
    const Eigen::Isometry3d refit = SolveIndices(pairs, best.inlier_indices, yaw);
    std::vector<int> idx = InlierIndices(pairs, refit, thr2);
    if (idx.size() < best.inlier_indices.size()) break;
    const bool unchanged = idx == best.inlier_indices;
    best.T_target_source = refit;
    best.inlier_indices = std::move(idx);
    if (unchanged) break;
  }
  best.inliers = static_cast<int>(best.inlier_indices.size());
  double sum2 = 0.0;
  for (const int i : best.inlier_indices) {
    const auto k = static_cast<std::size_t>(i);
    sum2 += (best.T_target_source * pairs.source[k] - pairs.target[k]).squaredNorm();
  }
  best.inlier_rmse = best.inliers > 0 ? std::sqrt(sum2 / best.inliers) : 0.0;
  return best;
}

// The compatibility graph of the pairs `sel` selects, as adjacency lists in `sel`'s order: i and j
// are adjacent when `consistent` holds for their difference vectors. Rows in parallel.
std::vector<std::vector<int>> CompatibilityGraph(const PointPairs& pairs,
                                                 const std::vector<int>& sel,
                                                 const Consistency& consistent, int threads) {
  const int n = static_cast<int>(sel.size());
  BitGraph raw(n);
  // Coordinates in contiguous arrays (structure of arrays), so the 6-DoF test below vectorises.
  std::vector<double> xyz(6 * static_cast<std::size_t>(n));
  double* const sx = xyz.data();
  double* const sy = sx + n;
  double* const sz = sy + n;
  double* const tx = sz + n;
  double* const ty = tx + n;
  double* const tz = ty + n;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d& a = pairs.source[sel[i]];
    const Eigen::Vector3d& b = pairs.target[sel[i]];
    sx[i] = a.x(), sy[i] = a.y(), sz[i] = a.z(), tx[i] = b.x(), ty[i] = b.y(), tz[i] = b.z();
  }
  const double tol2 = consistent.tol * consistent.tol;
#pragma omp parallel num_threads(threads)
  {
    std::vector<unsigned char> ok(n);
#pragma omp for schedule(dynamic, 16)
    for (int i = 0; i < n; ++i) {
      // Upper triangle only; each thread writes only its own rows, the mirror is filled below.
      if (consistent.yaw_only) {
        const Eigen::Vector3d si(sx[i], sy[i], sz[i]), ti(tx[i], ty[i], tz[i]);
        for (int j = i + 1; j < n; ++j) {
          ok[j] = consistent(Eigen::Vector3d(sx[j], sy[j], sz[j]) - si,
                             Eigen::Vector3d(tx[j], ty[j], tz[j]) - ti);
        }
      } else {
        // | |ds| - |dt| | <= tol without square roots: with a = |ds|^2, b = |dt|^2,
        // (|ds| - |dt|)^2 <= tol^2  <=>  a + b - tol^2 <= 2 |ds| |dt|
        //                            <=>  c = a + b - tol^2 <= 0  or  c^2 <= 4 a b.
        for (int j = i + 1; j < n; ++j) {
          const double dsx = sx[j] - sx[i], dsy = sy[j] - sy[i], dsz = sz[j] - sz[i];
          const double dtx = tx[j] - tx[i], dty = ty[j] - ty[i], dtz = tz[j] - tz[i];
          const double a = dsx * dsx + dsy * dsy + dsz * dsz;
          const double b = dtx * dtx + dty * dty + dtz * dtz;
          const double c = a + b - tol2;
          ok[j] = (c <= 0.0) | (c * c <= 4.0 * a * b);
        }
      }
      // Pack 64 flags per word, branch-free (the bits at or below the diagonal stay zero).
      Word* row = raw.row(i);
      for (int w = (i + 1) >> 6; w < raw.words(); ++w) {
        const int lo = std::max(w << 6, i + 1);
        const int hi = std::min((w + 1) << 6, n);
        Word bits = 0;
        for (int j = lo; j < hi; ++j) bits |= static_cast<Word>(ok[j]) << (j & 63);
        row[w] = bits;
      }
    }
  }
  for (int i = 0; i < n; ++i) {
    const Word* r = raw.row(i);
    for (int w = (i + 1) >> 6; w < raw.words(); ++w) {
      for (Word bits = r[w]; bits != 0; bits &= bits - 1) {
        const int j = (w << 6) + __builtin_ctzll(bits);
        if (j > i) raw.Set(j, i);
      }
    }
  }
  std::vector<std::vector<int>> adj(n);
  for (int i = 0; i < n; ++i) {
    const Word* r = raw.row(i);
    for (int w = 0; w < raw.words(); ++w) {
      for (Word bits = r[w]; bits != 0; bits &= bits - 1) {
        adj[i].push_back((w << 6) + __builtin_ctzll(bits));
      }
    }
  }
  return adj;
}

// The graph relabelled most promising first (higher core number, then higher degree), with what
// the searches need by label.
struct LabelledGraph {
  explicit LabelledGraph(int n) : g(n) {}
  BitGraph g;
  std::vector<int> label_to_vertex;  ///< vertex (index into the selection) of each label
  std::vector<int> vertex_to_label;
  std::vector<int> removal;      ///< vertices in the order the core decomposition removed them
  std::vector<int> removal_pos;  ///< by label: position in `removal`
  std::vector<int> core_of;      ///< by label: core number
  int degeneracy = 0;
};

LabelledGraph Relabel(const std::vector<std::vector<int>>& adj) {
  const int n = static_cast<int>(adj.size());
  LabelledGraph out(n);
  std::vector<int> core;
  CoreDecomposition(adj, &core, &out.removal);
  for (const int c : core) out.degeneracy = std::max(out.degeneracy, c);
  out.label_to_vertex.resize(n);
  std::iota(out.label_to_vertex.begin(), out.label_to_vertex.end(), 0);
  std::stable_sort(out.label_to_vertex.begin(), out.label_to_vertex.end(), [&](int a, int b) {
    if (core[a] != core[b]) return core[a] > core[b];
    return adj[a].size() > adj[b].size();
  });
  out.vertex_to_label.resize(n);
  for (int l = 0; l < n; ++l) out.vertex_to_label[out.label_to_vertex[l]] = l;
  for (int v = 0; v < n; ++v) {
    for (const int u : adj[v]) out.g.Set(out.vertex_to_label[v], out.vertex_to_label[u]);
  }
  out.removal_pos.resize(n);
  for (int i = 0; i < n; ++i) out.removal_pos[out.vertex_to_label[out.removal[i]]] = i;
  out.core_of.resize(n);
  for (int v = 0; v < n; ++v) out.core_of[out.vertex_to_label[v]] = core[v];
  return out;
}

// Greedy cliques of a graph: from a seed, repeatedly the first (most promising) vertex adjacent to
// every member so far. Reuses one scratch set (not thread-safe).
class GreedyCliques {
 public:
  explicit GreedyCliques(const BitGraph& g) : g_(g), scratch_(g.words()) {}

  std::vector<int> From(int v) {
    const int words = g_.words();
    std::vector<int> c{v};
    std::copy(g_.row(v), g_.row(v) + words, scratch_.begin());
    // The bits below the chosen u are zero and stay zero (u is not its own neighbour): every scan
    // and intersection starts at u's word.
    int from = 0;
    for (int u = FirstBit(scratch_.data(), words); u >= 0;) {
      c.push_back(u);
      from = u >> 6;
      const Word* nu = g_.row(u);
      for (int w = from; w < words; ++w) scratch_[w] &= nu[w];
      const int rel = FirstBit(scratch_.data() + from, words - from);
      u = rel < 0 ? -1 : rel + (from << 6);
    }
    return c;
  }

 private:
  const BitGraph& g_;
  std::vector<Word> scratch_;
};

// Runs the exact search from every vertex that could still beat search->best(), latest-removed
// first (the dense cores, where the maximum clique lives), until its budget is spent.
void SearchMaximumClique(const LabelledGraph& lg, MaxCliqueSearch* search) {
  const int n = lg.g.size();
  const int words = lg.g.words();
  std::vector<Word> p(words);
  for (int i = n - 1; i >= 0 && !search->exhausted(); --i) {
    const int v = lg.vertex_to_label[lg.removal[i]];
    if (static_cast<std::size_t>(lg.core_of[v]) + 1 <= search->best().size()) continue;
    std::fill(p.begin(), p.end(), 0);
    const Word* nv = lg.g.row(v);
    for (int w = 0; w < words; ++w) {
      for (Word bits = nv[w]; bits != 0; bits &= bits - 1) {
        const int u = (w << 6) + __builtin_ctzll(bits);
        if (lg.removal_pos[u] > i) p[u >> 6] |= 1ULL << (u & 63);
      }
    }
    search->Run(v, p);
  }
}

// The cliques to solve: `best`, then the greedy cliques of the seeds in order of their size
// (`greedy_size`, by label), each unless kMaxSharedMembers of it lie in one chosen before; at most
// `pool`, none smaller than `min_clique`.
std::vector<std::vector<int>> ChooseCliques(const std::vector<int>& best,
                                            const std::vector<int>& greedy_size,
                                            GreedyCliques* greedy, int words, int min_clique,
                                            std::size_t pool) {
  const int n = static_cast<int>(greedy_size.size());
  std::vector<int> seeds(n);
  std::iota(seeds.begin(), seeds.end(), 0);
  std::stable_sort(seeds.begin(), seeds.end(),
                   [&](int a, int b) { return greedy_size[a] > greedy_size[b]; });
  std::vector<std::vector<int>> chosen;
  std::vector<std::vector<Word>> chosen_sets;
  const auto offer = [&](const std::vector<int>& c) {
    if (static_cast<int>(c.size()) < min_clique) return;
    for (const auto& set : chosen_sets) {
      int shared = 0;
      for (const int v : c) shared += (set[v >> 6] >> (v & 63)) & 1ULL ? 1 : 0;
      if (shared >= kMaxSharedMembers * static_cast<double>(c.size())) return;
    }
    std::vector<Word> set(words, 0);
    for (const int v : c) set[v >> 6] |= 1ULL << (v & 63);
    chosen_sets.push_back(std::move(set));
    chosen.push_back(c);
  };
  offer(best);
  for (const int seed : seeds) {
    // Sorted by size: once one is below min_clique, so are the rest.
    if (chosen.size() >= pool || greedy_size[seed] < min_clique) break;
    offer(greedy->From(seed));
  }
  return chosen;
}

// Each clique (labels of `lg`) solved robustly and re-fit on every pair (independent tasks:
// parallel, deterministic); the distinct solutions with at least 3 inliers, most inliers first, at
// most params.max_candidates.
std::vector<Candidate> SolveCliques(const PointPairs& pairs, const std::vector<int>& sel,
                                    const LabelledGraph& lg,
                                    const std::vector<std::vector<int>>& chosen,
                                    const CliqueParams& params, int threads) {
  const double thr = params.inlier_threshold > 0 ? params.inlier_threshold : params.noise_bound;
  std::vector<Candidate> out;
  std::vector<Candidate> solved(chosen.size());
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
  for (std::size_t k = 0; k < chosen.size(); ++k) {
    PointPairs sub;
    for (const int label : chosen[k]) {
      const int pair = sel[lg.label_to_vertex[label]];
      sub.source.push_back(pairs.source[pair]);
      sub.target.push_back(pairs.target[pair]);
    }
    const Eigen::Isometry3d T = GncTls(sub, params.noise_bound, params);
    solved[k] = Refit(pairs, T, thr * thr, params.yaw_only);
  }
  std::vector<std::size_t> order(solved.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return solved[a].inliers > solved[b].inliers;
  });
  for (const std::size_t k : order) {
    if (static_cast<int>(out.size()) >= params.max_candidates) break;
    if (solved[k].inliers < 3) continue;
    const bool duplicate = std::any_of(out.begin(), out.end(), [&](const Candidate& c) {
      return (c.T_target_source.translation() - solved[k].T_target_source.translation()).norm() <
                 params.distinct_translation &&
             RotationAngle(c.T_target_source.linear(), solved[k].T_target_source.linear()) <
                 params.distinct_rotation;
    });
    if (!duplicate) out.push_back(std::move(solved[k]));
  }
  return out;
}

}  // namespace

absl::StatusOr<CliqueResult> EstimateClique(const PointPairs& pairs, const CliqueParams& params) {
  if (absl::Status s = Validate(pairs, params); !s.ok()) return s;
  CliqueResult result;
  if (static_cast<int>(pairs.size()) < params.min_clique || pairs.size() < 2) return result;
  const int threads = params.threads > 0 ? params.threads : omp_get_max_threads();

  // 1. Vertices (capped) and the compatibility graph in their order.
  const std::vector<int> sel = SelectVertices(pairs, params.max_correspondences);
  const int n = static_cast<int>(sel.size());
  result.stats.vertices = n;
  const Consistency consistent{2.0 * params.noise_bound, std::sin(params.max_tilt),
                               1.0 - std::cos(params.max_tilt), params.yaw_only};
  const std::vector<std::vector<int>> adj = CompatibilityGraph(pairs, sel, consistent, threads);
  for (const auto& a : adj) result.stats.edges += static_cast<std::int64_t>(a.size());
  result.stats.edges /= 2;

  // 2. Cores, degeneracy order, relabelling (most promising first).
  const LabelledGraph lg = Relabel(adj);
  result.stats.degeneracy = lg.degeneracy;

  // 3. A greedy clique per seed (first = most promising candidate, repeatedly). Only the sizes are
  // kept (O(N) memory); the members of the few cliques solved later are recomputed.
  GreedyCliques greedy(lg.g);
  std::vector<int> greedy_size(n, 0);
  int best_seed = -1;
  for (int v = 0; v < n; ++v) {
    if (lg.core_of[v] + 1 < params.min_clique) continue;
    greedy_size[v] = static_cast<int>(greedy.From(v).size());
    if (best_seed < 0 || greedy_size[v] > greedy_size[best_seed]) best_seed = v;
  }

  // 4. Exact maximum clique under the node budget, seeded with the greedy lower bound.
  MaxCliqueSearch search(lg.g, params.max_search_nodes, params.max_search_words);
  search.SetBest(best_seed >= 0 ? greedy.From(best_seed) : std::vector<int>{});
  SearchMaximumClique(lg, &search);
  result.stats.search_nodes = search.nodes();
  result.stats.exact = !search.exhausted();
  result.stats.max_clique = static_cast<int>(search.best().size());

  // 5. Cliques to solve: the maximum one, then greedy ones by size that are not mostly a better
  // one. 6. Each solved robustly.
  const std::size_t pool = static_cast<std::size_t>(kPoolFactor) * params.max_candidates;
  const std::vector<std::vector<int>> chosen =
      ChooseCliques(search.best(), greedy_size, &greedy, lg.g.words(), params.min_clique, pool);
  result.candidates = SolveCliques(pairs, sel, lg, chosen, params, threads);
  return result;
}

}  // namespace mapalign
