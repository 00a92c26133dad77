// Localize sessions replayed offline: one growing sub-map of a run aligned every few scans, as the
// server's Localize does, each answer shown to the robot both alone (the alignment's own
// probabilities) and as the session's accumulated belief (HypothesisTracker). It measures what
// the accumulation should give: a right answer at >= 0.5 after fewer scans, and no wrong one
// at >= 0.5.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/eval/protocol.h"
#include "core/pipeline/hypothesis_tracker.h"
#include "core/pipeline/presets.h"

namespace mapalign {

/// What the replay runs.
struct SessionParams {
  std::string preset = "default";
  PresetOverrides overrides;
  int sessions = 3;   ///< per run, each under its own unknown T_sub_odom
  int k_step = 4;     ///< an alignment after every k_step scans (k = k_step, 2 k_step, ..., N)
  int max_scans = 0;  ///< N; 0: every scan of the run
  std::uint64_t seed = 1;
  double perturbation_translation = 20.0;              ///< per axis [m]
  double perturbation_max_tilt = 10.0 * M_PI / 180.0;  ///< any yaw, this much tilt [rad]
  double local_map_voxel = 0.1;                        ///< the sub-map's voxel [m]
  double max_translation_error = 3.0;                  ///< a right answer [m] ...
  double max_rotation_error = 5.0 * M_PI / 180.0;      ///< ... and [rad]
  /// Tracker settings replayed on the same alignments (HypothesisTrackerParams otherwise).
  std::vector<double> new_data_exponents = {1.0, 0.5, 0.0};
  HypothesisTrackerParams tracker;
  /// Called after each session (the caller decides where it goes); may be empty.
  std::function<void(const EvalProgress&)> progress;
};

/// The best answer shown to the robot at one step.
struct ShownAnswer {
  double probability = 0.0;  ///< 0 when there is no answer
  bool right = false;        ///< within the thresholds (false when there is no answer)
};

/// One hypothesis of an alignment, in the odometry frame, judged against the truth.
struct ListedHypothesis {
  Eigen::Isometry3d T_map_odom = Eigen::Isometry3d::Identity();
  double probability = 0.0;  ///< the alignment's own [0, 1]
  double e_t = 0.0;          ///< translation error [m]
  double e_r = 0.0;          ///< rotation error [rad]
  bool right = false;        ///< within the thresholds
};

/// One alignment of a session.
struct SessionStep {
  int k = 0;
  std::size_t submap_points = 0;
  double new_share = 1.0;  ///< share of the sub-map the previous alignment did not see [0, 1]
  /// Every distinct hypothesis of the alignment, most probable first: what a tracker rule can be
  /// replayed on offline.
  std::vector<ListedHypothesis> listed;
  ShownAnswer single;                ///< the alignment alone
  std::vector<ShownAnswer> tracked;  ///< per new_data_exponents entry
  double align_ms = 0.0;
};

struct SessionOutcome {
  int session = 0;
  std::vector<SessionStep> steps;
};

struct SessionReport {
  std::string scene;
  std::vector<double> new_data_exponents;
  std::vector<SessionOutcome> sessions;
};

/// Replays params.sessions sessions of `run` on its full map. Errors: INVALID_ARGUMENT for an
/// inconsistent run or bad parameters, and whatever map indexing returns.
absl::StatusOr<SessionReport> RunSessions(const EvalRun& run, const SessionParams& params);

}  // namespace mapalign
