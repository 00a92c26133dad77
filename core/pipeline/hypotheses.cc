#include "core/pipeline/hypotheses.h"

#include <algorithm>
#include <cmath>

namespace mapalign {
namespace {

// Evidence from descriptor correspondences: inliers beyond the 3 of a minimal sample and beyond
// those a wrong pose keeps by chance among many correspondences.
double Support(const ScoredCandidate& c, const HypothesisParams& p) {
  const double excess = c.inliers - 3.0 - p.chance_inlier_ratio * c.correspondences;
  return excess <= 0 ? 0.0 : 1.0 - std::exp(-excess / std::max(p.support_scale, 1e-9));
}

}  // namespace

bool IsNearDuplicate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double max_translation,
                     double max_rotation) {
  const Eigen::Isometry3d d = a.inverse() * b;
  const double c = std::clamp((d.linear().trace() - 1.0) / 2.0, -1.0, 1.0);
  return (a.translation() - b.translation()).norm() < max_translation &&
         std::acos(c) < max_rotation;
}

std::vector<Hypothesis> RankHypotheses(std::vector<ScoredCandidate> candidates,
                                       const HypothesisParams& p) {
  struct Ranked {
    ScoredCandidate c;
    double score;
  };
  std::vector<Ranked> ranked;
  for (auto& c : candidates) {
    if (c.inliers < p.min_inliers || !c.T_map_submap.matrix().allFinite()) continue;
    ranked.push_back({c, c.overlap.matched * Support(c, p)});
  }
  std::stable_sort(ranked.begin(), ranked.end(),
                   [](const Ranked& a, const Ranked& b) { return a.score > b.score; });
  // Near-duplicates are one answer: keep the best-scored of each group.
  std::vector<Ranked> distinct;
  for (const auto& r : ranked) {
    bool dup = false;
    for (const auto& d : distinct) {
      dup = dup || IsNearDuplicate(r.c.T_map_submap, d.c.T_map_submap, p.merge_translation,
                                   p.merge_rotation);
    }
    if (!dup) distinct.push_back(r);
  }
  std::vector<Hypothesis> out;
  for (std::size_t i = 0; i < distinct.size(); ++i) {
    double other = 0.0;
    for (std::size_t j = 0; j < distinct.size(); ++j) {
      if (j != i) other = std::max(other, distinct[j].score);
    }
    const auto& c = distinct[i].c;
    // The margin over the runner-up, squared so that a clearly better answer takes most of it.
    const double si = distinct[i].score * distinct[i].score;
    const double share = si > 0 ? si / (si + other * other) : 0.0;
    const double span = std::max(p.overlap_full - p.overlap_floor, 1e-9);
    const double overlap = std::clamp((c.overlap.overlap - p.overlap_floor) / span, 0.0, 1.0);
    Hypothesis h;
    h.T_map_submap = c.T_map_submap;
    h.inliers = c.inliers;
    h.fitness = c.overlap.overlap;
    h.rmse = c.overlap.rmse;
    h.confidence = std::clamp(overlap * Support(c, p) * share, 0.0, 1.0);
    if (h.confidence >= p.min_confidence) out.push_back(h);
  }
  std::stable_sort(out.begin(), out.end(), [](const Hypothesis& a, const Hypothesis& b) {
    return a.confidence > b.confidence;
  });
  if (out.size() > static_cast<std::size_t>(std::max(0, p.max_hypotheses))) {
    out.resize(std::max(0, p.max_hypotheses));
  }
  return out;
}

}  // namespace mapalign
