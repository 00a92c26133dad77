#include "core/matching/matcher.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <flann/flann.hpp>
#include <limits>

namespace mapalign {

namespace {

// What both matchers require of their inputs.
absl::Status CheckSets(const DescriptorSet& source, const DescriptorSet& target,
                       const DescriptorIndex& target_index) {
  if (source.kind != target.kind || source.dim != target.dim) {
    return absl::InvalidArgumentError("matching: descriptor kinds differ");
  }
  if (target_index.size() != target.size()) {
    return absl::InvalidArgumentError("matching: index was not built over the target set");
  }
  return absl::OkStatus();
}

// The k nearest target rows of every source row (k per row, row-major; -1 where fewer) and their
// squared distances.
absl::Status NearestTargets(const DescriptorSet& source, const DescriptorIndex& target_index, int k,
                            const MatchParams& params, std::vector<int>* idx,
                            std::vector<float>* dist) {
  return target_index.Knn(source.data.data(), source.size(), source.dim, k, params.checks,
                          params.threads, idx, dist);
}

}  // namespace

absl::StatusOr<std::vector<DescriptorMatch>> MatchDescriptors(const DescriptorSet& source,
                                                              const DescriptorSet& target,
                                                              const DescriptorIndex& target_index,
                                                              const MatchParams& params) {
  if (absl::Status s = CheckSets(source, target, target_index); !s.ok()) return s;
  std::vector<DescriptorMatch> matches;
  if (source.size() == 0 || target.size() == 0) return matches;
  const bool use_ratio = params.ratio > 0.0 && params.ratio < 1.0;
  const int k = std::max(params.k, use_ratio ? 2 : 1);
  std::vector<int> idx;
  std::vector<float> dist;
  if (absl::Status s = NearestTargets(source, target_index, k, params, &idx, &dist); !s.ok()) {
    return s;
  }
  for (std::size_t i = 0; i < source.size(); ++i) {
    if (use_ratio) {
      const int second = idx[i * k + 1];
      // Squared distances: d1 < r * d2  <=>  d1^2 < r^2 * d2^2.
      if (second >= 0 && !(dist[i * k] < params.ratio * params.ratio * dist[i * k + 1])) continue;
    }
    for (int j = 0; j < params.k; ++j) {
      const int t = idx[i * k + j];
      if (t < 0) continue;
      matches.push_back({static_cast<int>(i), t, std::sqrt(dist[i * k + j])});
    }
  }
  if (!params.mutual || matches.empty()) return matches;

  return KeepMutual(source, target, matches, params);
}

namespace {

// A FLANN result set that counts the rows that come before a given row `self` at squared
// distance `bound` in the order (distance, row index), and, once `cap` are found, reports a
// negative worst distance: FLANN's kd-tree then prunes every branch left, so a search that has its
// answer stops.
class BeforeCounter : public flann::ResultSet<float> {
 public:
  BeforeCounter(float bound, std::size_t self, int cap)
      : bound_(bound),
        reach_(std::nextafter(bound, std::numeric_limits<float>::infinity())),
        self_(self),
        cap_(cap) {}
  bool full() const override { return count_ >= cap_; }
  void addPoint(float dist, std::size_t index) override {
    if (dist < bound_ || (dist == bound_ && index < self_)) ++count_;
  }
  // Rows at exactly `bound` must reach addPoint too (FLANN passes on only dist < worstDist()).
  float worstDist() const override { return count_ >= cap_ ? -1.0f : reach_; }
  int count() const { return count_; }

 private:
  float bound_;
  float reach_;
  std::size_t self_;
  int cap_;
  int count_ = 0;
};

// The mutual filter by k-nearest search: each matched target row's kb nearest source rows.
absl::StatusOr<std::vector<DescriptorMatch>> KeepMutualByKnn(
    const DescriptorSet& source, const DescriptorSet& target,
    const std::vector<DescriptorMatch>& matches, const MatchParams& params, int kb) {
  auto source_index = DescriptorIndex::Build(source, params.index);
  if (!source_index.ok()) return source_index.status();
  std::vector<int> targets;
  targets.reserve(matches.size());
  for (const auto& m : matches) targets.push_back(m.target);
  std::sort(targets.begin(), targets.end());
  targets.erase(std::unique(targets.begin(), targets.end()), targets.end());
  std::vector<float> queries;
  queries.reserve(targets.size() * target.dim);
  for (int t : targets) queries.insert(queries.end(), target.row(t), target.row(t) + target.dim);
  std::vector<int> back;
  std::vector<float> back_dist;
  if (absl::Status s = source_index->Knn(queries.data(), targets.size(), target.dim, kb,
                                         params.checks, params.threads, &back, &back_dist);
      !s.ok()) {
    return s;
  }
  std::vector<DescriptorMatch> kept;
  kept.reserve(matches.size());
  for (const auto& m : matches) {
    const std::size_t ti =
        std::lower_bound(targets.begin(), targets.end(), m.target) - targets.begin();
    for (int j = 0; j < kb; ++j) {
      if (back[ti * kb + j] == m.source) {
        kept.push_back(m);
        break;
      }
    }
  }
  return kept;
}

}  // namespace

absl::StatusOr<std::vector<DescriptorMatch>> KeepMutual(const DescriptorSet& source,
                                                        const DescriptorSet& target,
                                                        const std::vector<DescriptorMatch>& matches,
                                                        const MatchParams& params) {
  if (source.kind != target.kind || source.dim != target.dim) {
    return absl::InvalidArgumentError("matching: descriptor kinds differ");
  }
  for (const auto& m : matches) {
    if (m.source < 0 || static_cast<std::size_t>(m.source) >= source.size() || m.target < 0 ||
        static_cast<std::size_t>(m.target) >= target.size()) {
      return absl::InvalidArgumentError("mutual filter: a match refers to no descriptor");
    }
  }
  if (matches.empty()) return matches;
  const int kb = std::max(1, params.k);
  if (params.index.algorithm != DescriptorIndexParams::Algorithm::kExact) {
    return KeepMutualByKnn(source, target, matches, params, kb);
  }
  // Exact: (s, t) is kept when fewer than kb source rows come before s in t's order of source
  // rows by (distance, row index): the k-nearest test, with equal distances broken by the lower
  // index (FLANN's k-nearest search breaks them by the order it meets the rows in). The search can
  // stop as soon as kb such rows are found, which is where most matches end (on the 3DMatch sub-map
  // 86 % of the matches are not mutual). Per target, its matches in that order: once one has kb
  // rows before it, so have all the later ones.
  const flann::L2<float> l2;
  std::vector<float> bound(matches.size());
  for (std::size_t i = 0; i < matches.size(); ++i) {
    // FLANN's own distance function, with the target row as the query as in the search below.
    bound[i] = l2(target.row(matches[i].target), source.row(matches[i].source),
                  static_cast<std::size_t>(source.dim));
  }
  std::vector<int> order(matches.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    if (matches[a].target != matches[b].target) return matches[a].target < matches[b].target;
    if (bound[a] != bound[b]) return bound[a] < bound[b];
    if (matches[a].source != matches[b].source) return matches[a].source < matches[b].source;
    return a < b;
  });
  std::vector<std::size_t> group_start;
  for (std::size_t i = 0; i < order.size(); ++i) {
    if (i == 0 || matches[order[i]].target != matches[order[i - 1]].target)
      group_start.push_back(i);
  }
  group_start.push_back(order.size());

  std::vector<float> data = source.data;  // FLANN takes a mutable matrix (and copies it, reordered)
  flann::Matrix<float> rows(data.data(), source.size(), source.dim);
  flann::KDTreeSingleIndex<flann::L2<float>> index(rows, flann::KDTreeSingleIndexParams());
  index.buildIndex();
  const flann::SearchParams search(flann::FLANN_CHECKS_UNLIMITED, 0.0f);
  std::vector<char> keep(matches.size(), 0);
  const int threads = params.threads > 0 ? params.threads : omp_get_max_threads();
  const auto groups = static_cast<std::ptrdiff_t>(group_start.size() - 1);
#pragma omp parallel for num_threads(threads) schedule(dynamic, 16)
  for (std::ptrdiff_t g = 0; g < groups; ++g) {
    for (std::size_t i = group_start[g]; i < group_start[g + 1]; ++i) {
      const DescriptorMatch& m = matches[order[i]];
      BeforeCounter before(bound[order[i]], static_cast<std::size_t>(m.source), kb);
      index.findNeighbors(before, target.row(m.target), search);
      if (before.count() >= kb) break;
      keep[order[i]] = 1;
    }
  }
  std::vector<DescriptorMatch> kept;
  for (std::size_t i = 0; i < matches.size(); ++i) {
    if (keep[i]) kept.push_back(matches[i]);
  }
  return kept;
}

absl::StatusOr<std::vector<DescriptorMatch>> MatchInRegion(
    const DescriptorSet& source, const DescriptorSet& target, const DescriptorIndex& target_index,
    const std::vector<char>& inside, int candidates, const MatchParams& params) {
  std::vector<DescriptorMatch> matches;
  if (source.size() == 0 || target.size() == 0) return matches;
  if (absl::Status s = CheckSets(source, target, target_index); !s.ok()) return s;
  if (inside.size() != target.size()) {
    return absl::InvalidArgumentError("matching: one region flag per target row expected");
  }
  const int k = std::max(candidates, params.k);
  std::vector<int> idx;
  std::vector<float> dist;
  if (absl::Status s = NearestTargets(source, target_index, k, params, &idx, &dist); !s.ok()) {
    return s;
  }
  for (std::size_t i = 0; i < source.size(); ++i) {
    int kept = 0;
    for (int j = 0; j < k && kept < params.k; ++j) {
      const int t = idx[i * k + j];
      if (t < 0 || !inside[static_cast<std::size_t>(t)]) continue;
      matches.push_back({static_cast<int>(i), t, std::sqrt(dist[i * k + j])});
      ++kept;
    }
  }
  if (!params.mutual || matches.empty()) return matches;
  return KeepMutual(source, target, matches, params);
}

}  // namespace mapalign
