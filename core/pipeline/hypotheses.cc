#include "core/pipeline/hypotheses.h"

#include <algorithm>
#include <cmath>

namespace mapalign {
namespace {

// Ties on the evidence q: the tangent-plane share plus this weight of fitness, and candidates
// with a grid score below kTieGridShare of the best rank after the others (see RankHypotheses).
constexpr double kTieFitnessWeight = 0.25;
constexpr double kTieGridShare = 0.6;

double Ramp(double v, double floor, double full) {
  return std::clamp((v - floor) / std::max(full - floor, 1e-9), 0.0, 1.0);
}

double Agreement(const OverlapScore& o) { return o.near > 0 ? std::min(1.0, o.overlap / o.near) : 0.0; }

// The evidence of one refined candidate before the margin (see RankHypotheses).
double Quality(const OverlapScore& o, const HypothesisParams& p) {
  return Ramp(Agreement(o) + o.structure, p.evidence_floor, p.evidence_full) *
         Ramp(o.overlap, p.overlap_floor, p.overlap_full);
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
  double best_grid = 0.0;
  for (const auto& c : candidates) best_grid = std::max(best_grid, c.grid_score);
  for (auto& c : candidates) {
    if ((!c.from_grid && c.inliers < p.min_inliers) || !c.T_map_submap.matrix().allFinite()) continue;
    // Ties on q (on an airborne tile every candidate has q = 0) are broken mainly by the share of
    // points on the map's tangent planes: unlike fitness it is not capped by the map's sampling,
    // which penalised right poses on a sparse tile. A quarter of fitness separates poses whose
    // ground fits alike (a flat synthetic town: the right pose and one 7 deg off tie on it to
    // 0.001). A candidate far below the best grid score ranks after the others whatever its 3-D
    // fit: on that town a pose 16 m off (grid score 0.25, the right one's 0.57) laid its ground on
    // the map's best. Measured on the tile runs with every grid candidate refined: fitness weights
    // up to 0.25 and grid shares of 0.5-0.7 lose none of the 32 of 48 right answers that the
    // tangent-plane share alone picks; fitness plus that share picks 29
    // (docs/eval/crossview-ranking/).
    const bool gated = best_grid > 0 && c.grid_score < kTieGridShare * best_grid;
    const double tie =
        c.overlap.plane_overlap + kTieFitnessWeight * c.overlap.overlap - (gated ? 2.0 : 0.0);
    ranked.push_back({c, Quality(c.overlap, p) + 1e-6 * tie});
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
    const auto& c = distinct[i].c;
    double other = 0.0;
    for (std::size_t j = 0; j < distinct.size(); ++j) {
      if (j != i) other = std::max(other, Quality(distinct[j].c.overlap, p));
    }
    const double q = Quality(c.overlap, p);
    const double ratio = q > 0 ? std::min(1.0, other / q) : 1.0;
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
    h.confidence = std::clamp(q * (1.0 - ratio * ratio), 0.0, 1.0);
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
