// Evidence accumulated over one Localize session: successive alignments of a growing sub-map,
// each a list of hypotheses T_map_odom with probabilities (RankHypotheses), folded into one belief
// over distinct placements. Consistent answers reinforce each other, conflicting ones compete,
// and an early leader that later alignments no longer list loses its belief to the new one.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <cstddef>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "core/pipeline/hypotheses.h"

namespace mapalign {

/// How the tracker associates and weighs alignments.
struct HypothesisTrackerParams {
  /// A hypothesis continues a track when its T_map_odom is within this of the track's [m] ...
  double match_translation = 3.0;
  double match_rotation = 5.0 * M_PI / 180.0;  ///< ... and this [rad]
  /// The weight of an alignment (the power of its probabilities in the update) is this power of
  /// the share of its sub-map that is new since the previous update: 0 counts every alignment
  /// fully, as if independent; 1 in proportion to its new data. Successive alignments of a
  /// growing sub-map share most of their data, so counting each fully would be overconfident.
  /// [0, 1]; chosen by the session evaluation (docs/evaluation.md, "Localize sessions").
  double new_data_exponent = 0.5;
  int max_tracks = 16;  ///< the weakest tracks beyond this are dropped (their belief to "none")

  /// A placement that stays put. Successive alignments share most of their data, so their
  /// probabilities cannot simply multiply; but a wrong placement that fits one sub-map mostly
  /// stops fitting when it grows, and the best answer moves. So when the best hypothesis of each
  /// of the last `stable_alignments` alignments lies within stable_translation / stable_rotation
  /// of the latest one, and in each of them is at least `stable_margin` times as probable as the
  /// alignment's second (two equal placements are not settled by repetition), the belief shown
  /// gives that placement at least `stable_probability`, the other tracks and "none" scaled down
  /// to make room; the Bayes belief underneath is unchanged. 0 alignments: off. The defaults come
  /// from the fit set of the session evaluation (scripts/session_stability.py,
  /// docs/evaluation.md "Localize sessions"): the gate is the 95th percentile of a right answer's
  /// move between alignments there; 4 alignments, the fewest that showed no wrong answer; 0.97
  /// under the 95 % lower bound of the share of such answers that were right (135 of 135).
  int stable_alignments = 4;
  double stable_translation = 1.01;              ///< [m]
  double stable_rotation = 2.39 * M_PI / 180.0;  ///< [rad]
  double stable_margin = 2.0;                    ///< best / second best probability, >= 1
  double stable_probability = 0.97;              ///< (0, 1)
};

/// One placement the session believes in.
struct TrackedHypothesis {
  Eigen::Isometry3d T_map_odom = Eigen::Isometry3d::Identity();  ///< the latest matched pose
  double probability = 0.0;  ///< belief that this placement is right [0, 1]
  int updates = 0;           ///< alignments that listed it
  Hypothesis latest;         ///< the latest matched hypothesis (evidence, covariance)
  /// The best answer of the last stable_alignments alignments, staying put: `probability` is
  /// then at least HypothesisTrackerParams::stable_probability.
  bool stable = false;
};

/// The belief over placements of one session. Not thread-safe (one session, one tracker).
class HypothesisTracker {
 public:
  explicit HypothesisTracker(const HypothesisTrackerParams& params = {});

  /// Checks the parameters. Errors: INVALID_ARGUMENT for non-finite or out-of-range values.
  static absl::Status Validate(const HypothesisTrackerParams& params);

  /// Folds in one alignment: `hypotheses` with T_map_submap = T_map_odom (the sub-map in the
  /// odometry frame) and `confidence` = their probabilities (sum <= 1, the rest "none of these");
  /// `new_share` the share of its sub-map that the previous alignment did not see [0, 1] (points
  /// added since, over the sub-map's size; a capped sub-map that replaces old points still gets
  /// new data). It sets the weight; the first update counts fully.
  /// The belief is a Bayes update with the alignment's probabilities as likelihoods, tempered by
  /// the weight: a track gets the probability of the hypothesis that matches it, or the "none"
  /// probability when none does; a hypothesis that matches no track starts one from the belief
  /// in "none". Each track then follows its latest matched pose (odometry drift).
  void Update(const std::vector<Hypothesis>& hypotheses, double new_share);

  /// The tracks as shown, most probable first; their probabilities add up to at most 1 (the
  /// rest: none). A stable placement (TrackedHypothesis::stable) is raised as the parameters say.
  std::vector<TrackedHypothesis> Belief() const;

  /// The belief in "none of the tracks" as shown [0, 1] (1 before any update).
  double none() const;
  int updates() const { return updates_; }

 private:
  // Records this alignment's best and finds the stable track, if any.
  void UpdateStability(const std::vector<Hypothesis>& hypotheses);
  // The factor of every shown probability but the stable track's (1: none is stable).
  double ShownScale() const;

  HypothesisTrackerParams params_;
  std::vector<TrackedHypothesis> tracks_;  // the Bayes belief
  double none_ = 1.0;
  int updates_ = 0;
  // Each recent alignment's best hypothesis (T_map_odom), when it had one that led its second by
  // stable_margin; the latest last, at most stable_alignments.
  std::vector<std::pair<bool, Eigen::Isometry3d>> recent_best_;
  int stable_track_ = -1;  // index in tracks_ of the stable placement, -1: none
};

}  // namespace mapalign
