// Registration of a sub-map into a precomputed map (the paper's pipeline, Sec. III).
#pragma once

#include <cstddef>
#include <vector>

#include "absl/status/statusor.h"
#include "core/pipeline/hypotheses.h"
#include "core/pipeline/map_index.h"
#include "core/pipeline/stages.h"

namespace mapalign {

/// Counts that explain a result.
struct AlignDiagnostics {
  std::size_t submap_points = 0;  ///< finite input points
  std::size_t voxel_points = 0;   ///< after cleaning and the voxel filter
  std::size_t keypoints = 0;      ///< key-points or segments
  std::size_t descriptors = 0;
  std::size_t correspondences = 0;  ///< after the mutual / ratio filters
  std::size_t candidates = 0;       ///< estimator candidates refined and scored
  /// Candidates not refined because they start near a better one (they would converge with it).
  std::size_t duplicate_candidates = 0;
  /// Map descriptors inside the position prior's region (0 without a prior).
  std::size_t prior_map_descriptors = 0;
  bool gravity_aligned = false;  ///< the sub-map was rotated to the given gravity (4-DoF search)
  /// The cross-view search ran on gravity estimated from the sub-map (none was given) ...
  bool gravity_estimated = false;
  double gravity_tilt = 0.0;        ///< ... tilted this far from the sub-map frame's +z [rad]
  std::size_t grid_candidates = 0;  ///< cross-view search candidates (before ICP)
  /// Cross-view candidates refined by ICP: all (up to CrossViewParams::prescore_candidates), or,
  /// when the descriptors alone were confident, only those rivalling their answer.
  std::size_t grid_refined = 0;
  /// HypothesisParams::overlap_distance the hypotheses were scored with [m] (the confidence
  /// model's rmse feature is relative to it).
  double overlap_distance = 0.0;
  /// RankStats::least_above_top of the ranking (the confidence model's free-space feature is
  /// each hypothesis's excess over it).
  double least_above_top = 0.0;
  /// kAuto on a map seen from above (CrossViewParams::top_down_vertical_share): the sub-map went
  /// to the grid alone, without the descriptor stages.
  bool descriptors_skipped = false;
  /// VerticalShare of the sub-map, when the map was seen from above and the sub-map wide enough
  /// for the search (else 0).
  double submap_vertical_share = 0.0;
  BevSearchStats grid;  ///< the cross-view search (when it ran)
  CliqueStats clique;   ///< the clique estimator's graph and search (when it ran)
};

/// Ranked distinct hypotheses (possibly none: "no confident answer") and time per stage.
struct AlignResult {
  std::vector<Hypothesis> hypotheses;
  StageTimings timings_ms;
  AlignDiagnostics diagnostics;
};

/// Registers `submap` (finite points, sub-map frame) into `map` with the tuning `params` (a
/// preset; its feature parameters must be those the index was built with; its threads and seed
/// go to every stage, WithCommonSettings) and what `request` adds. Errors: INVALID_ARGUMENT for an
/// empty or degenerate sub-map, a request ValidateAlignRequest refuses, or prior_candidates out of
/// 1..64; FAILED_PRECONDITION when params and index disagree, or for CrossViewMode::kOnly with an
/// index built without the grid; whatever request.check_continue returns; DEADLINE_EXCEEDED past
/// request.deadline (both checked between stages). With the cross-view search on
/// (CrossViewParams) and no submap_gravity, gravity is estimated from the sub-map for the search
/// alone (diagnostics.gravity_estimated); the descriptor stages keep their 6-DoF search.
/// Whether `map` was seen from above for `crossview` (kAuto, a grid, and a vertical share under
/// CrossViewParams::top_down_vertical_share): there kAuto searches wide sub-maps on the grid alone.
bool IsTopDownMap(const MapIndex& map, const CrossViewParams& crossview);

absl::StatusOr<AlignResult> Align(const MapIndex& map, const Cloud& submap,
                                  const AlignParams& params, const AlignRequest& request = {});

}  // namespace mapalign
