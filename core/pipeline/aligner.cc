#include "core/pipeline/aligner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/crossview/gravity.h"
#include "core/pipeline/presets.h"
#include "core/pipeline/stage_util.h"

namespace mapalign {
namespace {

using Clock = std::chrono::steady_clock;
using internal::MsSince;

// Align's errors about its inputs (aligner.h), before any work.
absl::Status Validate(const MapIndex& map, const Cloud& submap, const AlignParams& o,
                      const AlignRequest& request) {
  if (FeatureParamsKey(o.features) != map.info().params_key) {
    return absl::FailedPreconditionError(absl::StrCat(
        "the map index was built with other feature parameters (preset '", map.info().preset,
        "'); use the same preset and voxel size, or rebuild the index"));
  }
  if (submap.empty()) return absl::InvalidArgumentError("sub-map is empty");
  if (o.crossview.mode == CrossViewMode::kOnly && map.bev() == nullptr) {
    return absl::FailedPreconditionError(
        "cross-view only: the map index has no grid (built with the cross-view search off)");
  }
  if (absl::Status s = ValidateAlignRequest(request); !s.ok()) return s;
  if (o.clique_match_k < 1 || o.clique_match_k > 16) {
    return absl::InvalidArgumentError("clique_match_k must be 1..16");
  }
  if (o.prior_candidates < 1 || o.prior_candidates > 64) {
    return absl::InvalidArgumentError("prior_candidates must be 1..64");
  }
  if (o.crossview.refine_candidates < 0 || o.crossview.prescore_candidates < 0 ||
      o.crossview.wide_candidates < 0 || !(o.crossview.icp_distance_cells > 0) ||
      !std::isfinite(o.crossview.min_extent) ||
      !(o.crossview.top_down_vertical_share >= 0 && o.crossview.top_down_vertical_share <= 1) ||
      !(o.crossview.view_contrast >= 0) || o.crossview.view_normals < 1) {
    return absl::InvalidArgumentError(
        "crossview: refine_candidates, wide_candidates and prescore_candidates must be >= 0, "
        "icp_distance_cells > 0, min_extent finite, top_down_vertical_share in [0, 1], "
        "view_contrast >= 0, view_normals >= 1");
  }
  return absl::OkStatus();
}

PrepareParams PrepareParamsFor(const AlignParams& o, const AlignRequest& request,
                               bool descriptors) {
  PrepareParams p;
  p.features = o.features;
  p.descriptor_voxel = o.submap_descriptor_voxel;
  p.descriptors = descriptors;
  p.gravity = request.submap_gravity;
  p.viewpoints = request.submap_viewpoints;
  p.check_continue = [&request] { return CheckAlignRequest(request); };
  return p;
}

MatchStageParams MatchParamsFor(const AlignParams& o, const AlignRequest& request) {
  MatchStageParams p;
  p.matching = o.matching;
  if (o.estimator == EstimatorKind::kClique) {
    p.matching.k = std::max(p.matching.k, o.clique_match_k);
    p.weights = true;
  }
  p.prior = request.prior;
  p.prior_candidates = o.prior_candidates;
  return p;
}

RefineParams RefineParamsFor(const AlignParams& o) {
  RefineParams p;
  p.refine = o.refine;
  p.icp = o.icp;
  p.hypotheses = o.hypotheses;
  p.crossview = o.crossview;
  p.threads = o.threads;
  return p;
}

// Refines and ranks the chosen descriptor candidates with the grid's. In kAuto the descriptors'
// candidates are ranked alone first (scored on the grid all the same); when their answer is
// confident, only the search's candidates that rival it are refined
// (CrossViewParams::confident_probability). Fills the refinement's diagnostics and time.
absl::StatusOr<std::vector<Hypothesis>> RefineAndRank(
    const MapIndex& map, const AlignParams& options, const RefineInputs& inputs,
    const std::vector<Eigen::Isometry3d>& descriptor_poses, AlignResult* result) {
  const RefineParams refine = RefineParamsFor(options);
  AlignDiagnostics& diag = result->diagnostics;
  const auto refine_and_rank = [&](const std::vector<Eigen::Isometry3d>& grid_poses)
      -> absl::StatusOr<std::vector<Hypothesis>> {
    const auto t_refine = Clock::now();
    auto r = RefineAndScore(map, inputs, descriptor_poses, grid_poses, refine);
    if (!r.ok()) return r.status();
    diag.candidates = r->stats.candidates;
    diag.duplicate_candidates = r->stats.duplicate_candidates;
    diag.grid_refined = r->stats.grid_refined;
    result->timings_ms.refinement += MsSince(t_refine);
    RankStats rank;
    auto ranked = RankHypotheses(std::move(r->scored), options.hypotheses, &rank);
    diag.least_above_top = rank.least_above_top;
    return ranked;
  };
  const CrossViewParams& cv = options.crossview;
  const GridSearch& grid = inputs.grid;
  std::optional<std::vector<Hypothesis>> alone;
  if (cv.mode == CrossViewMode::kAuto && !grid.poses.empty() && !descriptor_poses.empty() &&
      cv.confident_probability <= 1.0) {
    auto a = refine_and_rank({});
    if (!a.ok()) return a.status();
    if (!a->empty() && a->front().confidence >= cv.confident_probability) alone = std::move(*a);
  }
  if (!alone) return refine_and_rank(grid.poses);
  // The search's best candidates elsewhere, in its order (best grid score first).
  const Eigen::Isometry3d& best = alone->front().T_map_submap;
  const double trust_t = cv.trust_cells * map.info().bev_cell;
  std::vector<std::pair<double, std::size_t>> elsewhere;
  for (std::size_t i = 0; i < grid.poses.size(); ++i) {
    if (!SamePlacement(best, grid.poses[i], inputs.submap.centroid, trust_t,
                       2.0 * cv.trust_rotation)) {
      elsewhere.emplace_back(grid.scores[i], i);
    }
  }
  std::stable_sort(elsewhere.begin(), elsewhere.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  std::vector<Eigen::Isometry3d> rivals;
  for (const auto& [score, i] : elsewhere) {
    if (static_cast<int>(rivals.size()) >= cv.rival_candidates) break;
    rivals.push_back(grid.poses[i]);
  }
  if (rivals.empty()) return std::move(*alone);
  return refine_and_rank(rivals);
}

}  // namespace

EstimatorParams EstimatorParamsFor(const AlignParams& options, bool yaw_only) {
  switch (options.estimator) {
    case EstimatorKind::kRansac: {
      RansacParams p = options.ransac;
      p.yaw_only = yaw_only;
      return p;
    }
    case EstimatorKind::kClique: {
      CliqueParams p = options.clique;
      p.yaw_only = yaw_only;
      return p;
    }
    case EstimatorKind::kFgr:
      break;
  }
  return options.fgr;
}

namespace {

// The prepared sub-map's timings and sizes in result's timings and diagnostics.
void RecordPrepared(const PreparedSubmap& sub, std::size_t submap_points, AlignResult* result) {
  result->timings_ms.preprocessing = sub.timings.preprocessing;
  result->timings_ms.keypoints = sub.timings.keypoints;
  result->timings_ms.descriptors = sub.timings.descriptors;
  AlignDiagnostics& diag = result->diagnostics;
  diag.gravity_aligned = sub.gravity_aligned;
  diag.submap_points = submap_points;
  diag.voxel_points = sub.geometry->size();
  diag.keypoints = sub.features.keypoints;
  diag.descriptors = sub.features.descriptors.size();
}

// The sub-map prepared (with its descriptors or not), its sizes in result's diagnostics and its
// time, plus extra_ms, in result's preprocessing.
absl::StatusOr<PreparedSubmap> Prepare(const Cloud& submap, const AlignParams& options,
                                       const AlignRequest& request, bool descriptors,
                                       double extra_ms, AlignResult* result) {
  auto prepared = PrepareSubmap(submap, PrepareParamsFor(options, request, descriptors));
  if (!prepared.ok()) return prepared.status();
  RecordPrepared(*prepared, submap.size(), result);
  result->timings_ms.preprocessing += extra_ms;
  return prepared;
}

// The cross-view search of `sub` in `map`'s grid in `mode`, its diagnostics and time recorded in
// *result.
absl::StatusOr<GridSearch> RunGridSearch(const MapIndex& map, const PreparedSubmap& sub,
                                         const AlignParams& options, CrossViewMode mode,
                                         bool gravity_given, AlignResult* result) {
  const auto t0 = Clock::now();
  GridSearchParams gp;
  gp.crossview = options.crossview;
  gp.crossview.mode = mode;
  gp.gravity_given = gravity_given;
  gp.threads = options.threads;
  auto grid = SearchGrid(map, sub, gp);
  if (!grid.ok()) return grid.status();
  AlignDiagnostics& diag = result->diagnostics;
  diag.gravity_estimated = grid->gravity_estimated;
  diag.gravity_tilt = grid->gravity_tilt;
  diag.grid_candidates = grid->found;
  diag.grid = grid->stats;
  result->timings_ms.estimation += MsSince(t0);
  return grid;
}

// The search mode of this request: kAuto becomes kOnly on a map seen from above for a sub-map the
// search takes (as wide as CrossViewParams::min_extent, in the frame the search works in) that
// is a ground view (CrossViewParams::view_contrast). A request with a position prior keeps the
// descriptors: only their matching reads the prior. Sets diag->submap_vertical_share.
CrossViewMode ModeFor(const MapIndex& map, const Cloud& submap, const AlignParams& o,
                      const AlignRequest& request, AlignDiagnostics* diag) {
  const CrossViewParams& cv = o.crossview;
  if (!IsTopDownMap(map, cv) || request.prior) return cv.mode;
  Eigen::Matrix3f R = Eigen::Matrix3f::Identity();
  if (request.submap_gravity) {
    auto g = GravityAlignment(*request.submap_gravity);
    if (!g.ok()) return cv.mode;  // PrepareSubmap reports it
    R = g->cast<float>();
  }
  if (XyExtent(submap, R) < cv.min_extent) return cv.mode;
  GravityParams gp = cv.gravity;
  if (gp.threads == 0) gp.threads = o.threads;
  auto share = VerticalShare(submap, gp, cv.view_normals);
  if (!share.ok()) return cv.mode;  // the stages after report what is wrong with the sub-map
  diag->submap_vertical_share = *share;
  return *share > cv.view_contrast * map.info().vertical_share ? CrossViewMode::kOnly : cv.mode;
}

}  // namespace

bool IsTopDownMap(const MapIndex& map, const CrossViewParams& crossview) {
  return crossview.mode == CrossViewMode::kAuto && map.bev() != nullptr &&
         map.info().vertical_share < crossview.top_down_vertical_share;
}

absl::StatusOr<AlignResult> Align(const MapIndex& map, const Cloud& submap,
                                  const AlignParams& tuning, const AlignRequest& request) {
  const auto t_start = Clock::now();
  const AlignParams options = WithCommonSettings(tuning);
  const auto Check = [&request] { return CheckAlignRequest(request); };
  AlignResult result;
  AlignDiagnostics& diag = result.diagnostics;
  diag.overlap_distance = options.hypotheses.overlap_distance;
  if (absl::Status s = Validate(map, submap, options, request); !s.ok()) return s;
  if (absl::Status s = Check(); !s.ok()) return s;
  const auto t_mode = Clock::now();
  const CrossViewMode grid_mode = ModeFor(map, submap, options, request, &diag);
  const double mode_ms = MsSince(t_mode);
  diag.descriptors_skipped = grid_mode != options.crossview.mode;

  // mode_ms: the sub-map's vertical share.
  auto prepared =
      Prepare(submap, options, request, grid_mode != CrossViewMode::kOnly, mode_ms, &result);
  if (!prepared.ok()) return prepared.status();
  if (absl::Status s = Check(); !s.ok()) return s;

  // The cross-view search, whose candidates join the descriptors' after their pre-selection.
  const bool gravity_given = request.submap_gravity.has_value();
  GridSearch grid;
  if (grid_mode != CrossViewMode::kOff && map.bev() != nullptr) {
    auto g = RunGridSearch(map, *prepared, options, grid_mode, gravity_given, &result);
    if (!g.ok()) return g.status();
    grid = std::move(*g);
    if (absl::Status s = Check(); !s.ok()) return s;
  }
  if (diag.descriptors_skipped && grid.poses.empty()) {
    // Nothing for the grid alone to refine (no ground to take gravity from, no peak): the
    // descriptor stages after all.
    diag.descriptors_skipped = false;
    prepared = Prepare(submap, options, request, true, result.timings_ms.preprocessing, &result);
    if (!prepared.ok()) return prepared.status();
    if (absl::Status s = Check(); !s.ok()) return s;
  }
  const PreparedSubmap& sub = *prepared;

  auto matched = MatchSubmap(map, sub.features.descriptors, MatchParamsFor(options, request));
  if (!matched.ok()) return matched.status();
  const PointPairs& pairs = matched->pairs;
  diag.prior_map_descriptors = matched->prior_map_descriptors;
  diag.correspondences = pairs.size();
  result.timings_ms.matching = matched->ms;
  if (absl::Status s = Check(); !s.ok()) return s;

  auto t0 = Clock::now();
  auto estimated = Estimate(pairs, EstimatorParamsFor(options, gravity_given));
  if (!estimated.ok()) return estimated.status();
  if (options.estimator == EstimatorKind::kClique) diag.clique = estimated->stats.clique;
  result.timings_ms.estimation += MsSince(t0);
  if (absl::Status s = Check(); !s.ok()) return s;

  t0 = Clock::now();
  const Probes probes = MakeProbes(*sub.geometry, options.icp_points, options.icp_coarse_points);
  const std::vector<Eigen::Isometry3d> descriptor_poses =
      SelectForRefinement(map, probes, estimated->candidates, options.hypotheses);
  result.timings_ms.refinement += MsSince(t0);
  const RefineInputs inputs{sub, probes, pairs, estimated->inlier_threshold, grid};
  auto ranked = RefineAndRank(map, options, inputs, descriptor_poses, &result);
  if (!ranked.ok()) return ranked.status();
  result.hypotheses = std::move(*ranked);
  t0 = Clock::now();
  // Each answer's covariance, on the scoring probe at its pose (in the frame ICP worked in: the
  // gravity rotation below turns the sub-map's frame, not the pose's position or the map's axes).
  if (absl::Status s = AddCovariances(map, *probes.score, options.hypotheses.overlap_distance,
                                      &result.hypotheses);
      !s.ok()) {
    return s;
  }
  if (gravity_given) {
    for (Hypothesis& h : result.hypotheses) h.T_map_submap.linear() *= sub.R_aligned_submap;
  }
  result.timings_ms.refinement += MsSince(t0);
  result.timings_ms.total = MsSince(t_start);
  return result;
}

}  // namespace mapalign
