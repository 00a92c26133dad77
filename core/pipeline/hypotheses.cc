#include "core/pipeline/hypotheses.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace mapalign {
namespace {

double Agreement(const OverlapScore& o) {
  return o.near > 0 ? std::min(1.0, o.overlap / o.near) : 0.0;
}

}  // namespace

std::array<double, kConfidenceFeatures> ConfidenceFeatures(const ScoredCandidate& c,
                                                           const HypothesisParams& p,
                                                           double least_above_top) {
  const OverlapScore& o = c.overlap;
  return {1.0,
          o.overlap,
          Agreement(o),
          o.structure,
          o.plane_overlap,
          std::min(1.0, o.rmse / std::max(p.overlap_distance, 1e-9)),
          std::max(0.0, c.above_top - least_above_top)};
}

double ConfidenceLogit(const ScoredCandidate& c, const HypothesisParams& p,
                       double least_above_top) {
  const std::array<double, kConfidenceFeatures> x = ConfidenceFeatures(c, p, least_above_top);
  double s = 0.0;
  for (int i = 0; i < kConfidenceFeatures; ++i) s += p.confidence_weights[i] * x[i];
  return s;
}

bool IsNearDuplicate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double max_translation,
                     double max_rotation) {
  const Eigen::Isometry3d d = a.inverse() * b;
  const double c = std::clamp((d.linear().trace() - 1.0) / 2.0, -1.0, 1.0);
  return (a.translation() - b.translation()).norm() < max_translation &&
         std::acos(c) < max_rotation;
}

std::vector<Hypothesis> RankHypotheses(std::vector<ScoredCandidate> candidates,
                                       const HypothesisParams& p, RankStats* stats) {
  struct Ranked {
    ScoredCandidate c;
    double logit;
  };
  const auto eligible = [&](const ScoredCandidate& c) {
    return (c.from_grid || c.inliers >= p.min_inliers) && c.T_map_submap.matrix().allFinite();
  };
  // Free-space evidence is judged against the cleanest placement of this sub-map: what lies above
  // the map's top at every placement (a ceiling an indoor drone flew under) is no evidence.
  double least = std::numeric_limits<double>::infinity();
  for (const auto& c : candidates) {
    if (eligible(c) && c.above_top_support >= kLeastAboveTopSupport) {
      least = std::min(least, c.above_top);
    }
  }
  if (!std::isfinite(least)) least = 0.0;
  if (stats != nullptr) stats->least_above_top = least;
  std::vector<Ranked> ranked;
  for (auto& c : candidates) {
    if (!eligible(c)) continue;
    const double s = ConfidenceLogit(c, p, least);
    if (std::isfinite(s)) ranked.push_back({std::move(c), s});
  }
  std::stable_sort(ranked.begin(), ranked.end(),
                   [](const Ranked& a, const Ranked& b) { return a.logit > b.logit; });
  // Near-duplicates are one answer: keep the best of each group.
  std::vector<Ranked> distinct;
  for (auto& r : ranked) {
    bool dup = false;
    for (const auto& d : distinct) {
      dup = dup || IsNearDuplicate(r.c.T_map_submap, d.c.T_map_submap, p.merge_translation,
                                   p.merge_rotation);
    }
    if (!dup) distinct.push_back(std::move(r));
  }
  // p_i = exp(s_i) / (exp(0) + sum_j exp(s_j)), shifted by the largest logit for stability.
  double top = 0.0;
  for (const auto& d : distinct) top = std::max(top, d.logit);
  double total = std::exp(-top);
  for (const auto& d : distinct) total += std::exp(d.logit - top);
  std::vector<Hypothesis> out;
  for (const auto& d : distinct) {
    const auto& c = d.c;
    Hypothesis h;
    h.T_map_submap = c.T_map_submap;
    h.inliers = c.inliers;
    h.fitness = c.overlap.overlap;
    h.rmse = c.overlap.rmse;
    h.structure = c.overlap.structure;
    h.agreement = Agreement(c.overlap);
    h.from_grid = c.from_grid;
    h.grid_score = c.grid_score;
    h.plane_fitness = c.overlap.plane_overlap;
    h.above_top = c.above_top;
    h.above_top_support = c.above_top_support;
    h.confidence = std::clamp(std::exp(d.logit - top) / total, 0.0, 1.0);
    if (h.confidence >= p.min_confidence) out.push_back(h);
  }
  if (out.size() > static_cast<std::size_t>(std::max(0, p.max_hypotheses))) {
    out.resize(std::max(0, p.max_hypotheses));
  }
  return out;
}

}  // namespace mapalign
