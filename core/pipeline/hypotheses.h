// Ranked, distinct SE(3) hypotheses with a confidence derived from evidence.
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <vector>

#include "core/pipeline/options.h"
#include "core/refine/icp.h"
#include "core/types/alignment.h"

namespace mapalign {

/// A refined estimator candidate before ranking.
struct ScoredCandidate {
  Eigen::Isometry3d T_map_submap = Eigen::Isometry3d::Identity();
  int inliers = 0;
  int correspondences = 0;  ///< putative correspondences the inliers were counted among
  OverlapScore overlap;
  bool from_grid = false;          ///< a cross-view grid candidate: min_inliers does not apply
  double grid_score = 0.0;         ///< Hypothesis::grid_score
  double above_top = 0.0;          ///< Hypothesis::above_top
  double above_top_support = 0.0;  ///< Hypothesis::above_top_support
};

/// True when a and b differ by less than max_translation [m] and max_rotation [rad].
bool IsNearDuplicate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double max_translation,
                     double max_rotation);

/// The features of `c` for the confidence model (kConfidenceFeatures, in the order of
/// HypothesisParams::confidence_weights; scripts/fit_confidence.py computes the same).
/// `least_above_top`: the smallest above_top among the request's candidates (the last feature is
/// c's excess over it).
std::array<double, kConfidenceFeatures> ConfidenceFeatures(const ScoredCandidate& c,
                                                           const HypothesisParams& params,
                                                           double least_above_top = 0.0);

/// The logit of `c` against "none of these": confidence_weights . ConfidenceFeatures(c).
double ConfidenceLogit(const ScoredCandidate& c, const HypothesisParams& params,
                       double least_above_top = 0.0);

/// What RankHypotheses saw besides the hypotheses it returns.
struct RankStats {
  /// The smallest above_top among the candidates ranked whose above_top_support is at least
  /// kLeastAboveTopSupport (0 without any): the placement that puts the least of the sub-map in
  /// space the aerial sensor saw empty.
  double least_above_top = 0.0;
};

/// A placement counts for RankStats::least_above_top only when at least this share of the sub-map
/// lies on observed cells (one mostly off the map is clean for want of evidence).
inline constexpr double kLeastAboveTopSupport = 0.5;

/// Merges near-duplicates (the best of each group stays), ranks by the logit and assigns each
/// distinct hypothesis i its probability of being the right one, against the others and "none":
///   p_i = exp(s_i) / (1 + sum_j exp(s_j)),  s = ConfidenceLogit
/// so the probabilities of one answer add up to at most 1; two equally good, different answers
/// (a symmetric site) get about half each. Drops hypotheses under params.min_confidence,
/// descriptor candidates with fewer than params.min_inliers, and all but the best
/// params.max_hypotheses. The evidence is how the sub-map lies on the map after ICP; descriptor
/// inliers weigh little (right answers of cross-modal sub-maps often have no more inliers than a
/// wrong pose gets by chance).
std::vector<Hypothesis> RankHypotheses(std::vector<ScoredCandidate> candidates,
                                       const HypothesisParams& params, RankStats* stats = nullptr);

}  // namespace mapalign
