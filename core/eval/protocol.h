// The evaluation protocol of Gawel et al. (Sec. V-B): register the UGV's local map after k = 1..N
// scans into the UAV map under random initial perturbations, in three set-ups, for each
// configuration; success is e_t <= 3 m and e_r <= 5 deg, reliable is >= 90 % of trials.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/eval/metrics.h"
#include "core/pipeline/extract.h"
#include "core/pipeline/presets.h"

namespace mapalign {

/// How much of the UAV map the registration searches (the paper's three set-ups).
enum class EvalSetup {
  kBasic,         ///< cropped to the current local map's footprint plus a margin
  kIntermediate,  ///< cropped to the final local map's footprint plus a margin
  kComplex,       ///< the full map
};

/// "basic", "intermediate", "complex".
const char* EvalSetupName(EvalSetup setup);
/// Parses a set-up name. Errors: INVALID_ARGUMENT.
absl::StatusOr<EvalSetup> ParseEvalSetup(const std::string& name);

/// A run to evaluate: the UAV map and the UGV's scans with their odometry poses.
struct EvalRun {
  std::string scene;
  CloudPtr map;                                                  ///< UAV map, map frame
  std::vector<CloudPtr> scans;                                   ///< sensor frame each
  std::vector<Eigen::Isometry3d> T_odom_scan;                    ///< one per scan
  Eigen::Isometry3d T_map_odom = Eigen::Isometry3d::Identity();  ///< ground truth
};

/// One evaluated configuration: a preset plus the modes beyond the paper (estimator, gravity,
/// prior).
struct EvalConfig {
  std::string name;    ///< as given, e.g. "default", "clique", "default+clique+gravity"
  std::string preset;  ///< a PresetNames() entry
  std::optional<EstimatorKind> estimator;  ///< overrides the preset's estimator
  bool gravity = false;  ///< gives each trial the sub-map's gravity (with EvalParams' tilt error)
  bool prior = false;    ///< gives each trial a position prior (EvalParams' radius and error)
  /// "+grid": the cross-view search alone (CrossViewMode::kOnly); "+nogrid": off; none: the
  /// preset's.
  std::optional<CrossViewMode> crossview;
};

/// Parses "PRESET[+ransac|+fgr|+clique][+gravity][+prior][+grid|+nogrid]"; the aliases "clique" and
/// "gravity" stand for "default+clique" and "default+gravity". Errors: INVALID_ARGUMENT for an
/// unknown preset or modifier.
absl::StatusOr<EvalConfig> ParseEvalConfig(const std::string& name);

/// How far a long evaluation has got, for a progress display.
struct EvalProgress {
  std::size_t done = 0;   ///< steps finished: (configuration, set-up, k) triples, or sessions
  std::size_t total = 0;  ///< steps in all
  std::string line;       ///< what the last step did, one line
};

struct EvalParams {
  /// Configuration names (ParseEvalConfig); empty: every preset (PresetNames()). Consecutive
  /// configurations with the same feature parameters share their map indexes.
  std::vector<std::string> presets;
  /// Estimator for every configuration that does not name one; none: each preset's own.
  std::optional<EstimatorKind> estimator;
  /// Gravity configurations: the true gravity of the trial's sub-map, tilted by this angle about a
  /// random horizontal axis (an IMU's attitude error) [rad].
  double gravity_tilt_error = 1.0 * M_PI / 180.0;
  /// Prior configurations: the robot's true position at scan k (map frame) moved this far in xy in
  /// a random direction (a GNSS error) [m] ...
  double prior_error = 5.0;
  double prior_radius = 60.0;  ///< ... with this radius [m] (sensor range + path + error)
  std::vector<EvalSetup> setups = {EvalSetup::kBasic, EvalSetup::kIntermediate,
                                   EvalSetup::kComplex};
  int max_scans = 0;       ///< N; 0: every scan of the run
  int k_step = 1;          ///< evaluate k = 1, 1 + k_step, ... and always N
  int trials = 10;         ///< R random perturbations per k
  std::uint64_t seed = 1;  ///< perturbations (the same for every configuration and set-up)
  double perturbation_translation = 20.0;  ///< per axis [m]
  /// The perturbation's rotation: uniform on SO(3) at pi (the paper's protocol); below pi, any yaw
  /// and a tilt (roll/pitch) up to this about a random horizontal axis [rad] (a ground robot's
  /// sub-map: its frame's up is roughly up).
  double perturbation_max_tilt = M_PI;
  double local_map_voxel = 0.1;  ///< the accumulated local map is voxelised to this [m]
  double crop_margin = 5.0;      ///< added around a footprint [m]
  /// Crop boxes are rounded outward to this grid [m] so that a slowly growing footprint reuses the
  /// map side already computed (basic set-up).
  double crop_snap = 2.0;
  double max_translation_error = 3.0;              ///< success threshold [m]
  double max_rotation_error = 5.0 * M_PI / 180.0;  ///< success threshold [rad]
  double reliable_fraction = 0.9;  ///< share of successful trials that makes k reliable
  PresetOverrides overrides;       ///< voxel size, descriptor radius for every preset
  /// The best hypothesis is judged whatever its confidence (as the paper judged the estimate);
  /// the confidence is recorded. Raise it to evaluate only confident answers.
  double min_confidence = 0.0;
  /// Every cross-view candidate gets the full refinement (refine_candidates = prescore_candidates)
  /// and every distinct hypothesis is returned (max_hypotheses 64): what a study of the ranking
  /// needs (each trial's hypotheses with their scores and errors). Slower; not the product's
  /// behaviour.
  bool all_candidates = false;
  /// CrossViewParams::refine_candidates for every configuration; 0: the preset's (ignored with
  /// all_candidates).
  int refine_candidates = 0;
  /// HypothesisParams::max_hypotheses for every configuration; 0: the preset's (5). The
  /// confidence model's fit (scripts/calibration_eval.sh) records every distinct hypothesis, as
  /// the probabilities are computed over all of them.
  int max_hypotheses = 0;
  int jobs = 0;  ///< trials registered in parallel (each single-threaded); 0: all cores
  /// Called after each step (the caller decides where it goes); may be empty.
  std::function<void(const EvalProgress&)> progress;
};

/// One registration of one trial.
/// One returned hypothesis of a trial, judged against the truth.
struct HypothesisOutcome {
  double confidence = 0.0;
  double fitness = 0.0;
  double structure = 0.0;          ///< Hypothesis::structure
  double agreement = 0.0;          ///< Hypothesis::agreement
  double grid_score = 0.0;         ///< Hypothesis::grid_score
  double plane_fitness = 0.0;      ///< Hypothesis::plane_fitness
  double above_top = 0.0;          ///< Hypothesis::above_top
  double above_top_support = 0.0;  ///< Hypothesis::above_top_support
  double rmse = 0.0;               ///< Hypothesis::rmse [m]
  bool from_grid = false;          ///< Hypothesis::from_grid
  int inliers = 0;
  PoseError error;
  /// e^T cov^-1 e of the error e (position [m], then the rotation vector [rad], both in the map's
  /// axes: Hypothesis::covariance's order) under the hypothesis's covariance; NaN without one.
  /// For a consistent covariance it follows chi-square with 6 degrees of freedom.
  double nees = std::numeric_limits<double>::quiet_NaN();
  /// Standard deviations of the position along the covariance's least and best constrained
  /// directions (square roots of the extreme eigenvalues of its x, y, z block) [m]; NaN without a
  /// covariance. Their ratio tells a placement fixed in every direction from one that slides
  /// (flat open ground).
  double position_sd_max = std::numeric_limits<double>::quiet_NaN();
  double position_sd_min = std::numeric_limits<double>::quiet_NaN();
  bool success = false;
};

struct TrialOutcome {
  std::string preset;
  EvalSetup setup = EvalSetup::kComplex;
  int k = 0;  ///< scans in the local map
  int trial = 0;
  bool answered = false;  ///< at least one hypothesis
  bool success = false;
  PoseError error;  ///< of the best hypothesis (infinite when none)
  double confidence = 0.0;
  int inliers = 0;                  ///< of the best hypothesis
  double fitness = 0.0;             ///< of the best hypothesis (overlap share)
  std::size_t correspondences = 0;  ///< putative correspondences of the registration
  double overlap_distance = 0.0;    ///< AlignDiagnostics::overlap_distance [m]
  double least_above_top = 0.0;     ///< AlignDiagnostics::least_above_top
  int clique_size = 0;              ///< largest clique (clique estimator only)
  StageTimings timings_ms;
  std::size_t map_points = 0;                 ///< in the (cropped) map
  std::size_t local_points = 0;               ///< in the local map
  std::vector<HypothesisOutcome> hypotheses;  ///< every returned hypothesis, best first
};

/// Per-stage mean and standard deviation [ms].
struct TimingStats {
  StageTimings mean;
  StageTimings stddev;
  int samples = 0;
};

/// One configuration in one set-up.
struct ConfigSummary {
  std::string preset;
  EvalSetup setup = EvalSetup::kComplex;
  std::vector<int> ks;               ///< evaluated k, ascending
  std::vector<double> success_rate;  ///< per k
  std::optional<int> min_scans;      ///< first reliable k (Table II); none: never reliable
  std::optional<int> reliable_from;  ///< reliable at this k and every later evaluated one
  TimingStats timings;               ///< over every trial (Table III)
  double index_build_ms = 0.0;       ///< map side, summed over the crops this needed
};

/// Reliability of the reported confidence: of the trials whose best hypothesis had a confidence
/// in [lo, hi), how many were right.
struct ReliabilityBin {
  double lo = 0.0;
  double hi = 0.0;
  int count = 0;    ///< answered trials in the bin
  int correct = 0;  ///< ... that succeeded (e_t and e_r within the thresholds)
};

/// What accepting answers at confidence >= threshold would have given.
struct AcceptanceRow {
  double threshold = 0.0;
  int accepted = 0;       ///< answered trials at or above the threshold
  int wrong = 0;          ///< ... that were not successes (confident wrong answers)
  int correct_total = 0;  ///< successful trials at any confidence (recall denominator)
};

/// Bins of width 1 / bins over [0, 1] (the last includes 1) over every answered outcome.
std::vector<ReliabilityBin> ComputeReliability(const std::vector<TrialOutcome>& outcomes,
                                               int bins = 10);

/// One row per threshold (ascending) over every answered outcome.
std::vector<AcceptanceRow> ComputeAcceptance(const std::vector<TrialOutcome>& outcomes,
                                             const std::vector<double>& thresholds);

/// The smallest threshold whose accepted answers are wrong at most `max_wrong_share` of the time
/// and that accepts at least one answer; none when no threshold qualifies.
std::optional<double> PickAcceptanceThreshold(const std::vector<AcceptanceRow>& rows,
                                              double max_wrong_share);

struct EvalReport {
  std::vector<TrialOutcome> outcomes;
  std::vector<ConfigSummary> summaries;
  std::vector<ReliabilityBin> reliability;  ///< over every configuration's trials
  std::vector<AcceptanceRow> acceptance;    ///< thresholds 0.05, 0.10, ..., 0.95
  std::vector<int> ks;
  double wall_seconds = 0.0;
  int index_builds = 0;
  double voxel_size = 0.0;  ///< the working voxel used: the override, or chosen from the map [m]
};

/// First k at which at least `reliable_fraction` of the trials succeeded, and the first k from
/// which every evaluated k is reliable. `outcomes` are of one configuration and set-up.
struct MinScans {
  std::optional<int> first;
  std::optional<int> stable;
};
MinScans ComputeMinScans(const std::vector<TrialOutcome>& outcomes, double reliable_fraction);

/// Mean and standard deviation of each stage's time over `outcomes`.
TimingStats ComputeTimingStats(const std::vector<TrialOutcome>& outcomes);

/// The key of trial `trial` at k scans under `seed` (EvalParams::seed): what TrialPerturbation
/// takes, so that every configuration, and a peer evaluated apart, sees the same sub-maps.
std::uint64_t TrialKey(std::uint64_t seed, int k, int trial);

/// The unknown T_sub_odom of one trial (key: seed, k and trial mixed): a translation of up to
/// max_translation per axis [m] and a uniform rotation (max_tilt >= pi) or a uniform yaw and a
/// tilt of up to max_tilt about a random horizontal axis [rad].
Eigen::Isometry3d TrialPerturbation(std::uint64_t key, double max_translation, double max_tilt);

/// The local map after `k` scans in the odometry frame, voxelised. Errors: INVALID_ARGUMENT.
absl::StatusOr<CloudPtr> AccumulateLocalMap(const EvalRun& run, int k, double voxel);

/// Runs the protocol. Errors: INVALID_ARGUMENT for an inconsistent run or bad parameters, and
/// whatever map indexing returns.
absl::StatusOr<EvalReport> RunEvaluation(const EvalRun& run, const EvalParams& params);

}  // namespace mapalign
