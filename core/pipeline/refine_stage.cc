// SelectForRefinement, RefineAndScore and AddCovariances (stages.h): ICP on the map's surface and
// the scores the confidence model reads.
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <utility>

#include "core/pipeline/stages.h"

namespace mapalign {
namespace {

// Probe sizes: every candidate is pre-scored on a small probe (cheap), and only the best few are
// refined by ICP and scored on a larger one, so that the cost is bounded whatever the sub-map size.
constexpr std::size_t kPrescorePoints = 500;
constexpr std::size_t kScorePoints = 2000;

// A pass that only has to bring a pose within the reach (correspondence distance) of the pass
// after it stops once its step is under this share of that reach; the last pass converges fully
// (IcpParams::transformation_epsilon). Point-to-point ICP creeps: on the tile's grid candidates
// the first pass moves 1-3 cm an iteration for most of its 30, against the 1.2 m reach of the
// wide pass after it; with this share it stops after 6-9 iterations, the wide pass (2 cm of the
// narrow pass's 0.4 m) after 16-18 instead of 28.
constexpr double kReachShare = 0.05;

// `pass` stopping within kReachShare of `next_reach` [m].
IcpParams UntilWithin(IcpParams pass, double next_reach) {
  const double step = kReachShare * next_reach;
  pass.transformation_epsilon = std::max(pass.transformation_epsilon, step * step);
  return pass;
}

// Every n-th point so that at most max_points remain (deterministic).
CloudPtr Thin(const Cloud& cloud, std::size_t max_points) {
  auto out = std::make_shared<Cloud>();
  const std::size_t step = std::max<std::size_t>(1, (cloud.size() + max_points - 1) / max_points);
  out->reserve(cloud.size() / step + 1);
  for (std::size_t i = 0; i < cloud.size(); i += step) out->push_back(cloud[i]);
  return out;
}

int CountInliers(const PointPairs& pairs, const Eigen::Isometry3d& T, double threshold) {
  int n = 0;
  const double t2 = threshold * threshold;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if ((T * pairs.source[i] - pairs.target[i]).squaredNorm() <= t2) ++n;
  }
  return n;
}

// The poses being refined: the descriptor candidates first, then the grid's, with where each
// grid candidate started (the centre of its trust region).
struct Work {
  std::vector<Eigen::Isometry3d> poses;
  std::vector<Eigen::Isometry3d> grid_start;
  std::vector<absl::Status> errors;
  std::size_t n_descriptor = 0;
};

// What one refinement shares between its passes.
struct Context {
  const MapIndex& map;
  const RefineInputs& in;
  const RefineParams& params;
  IcpParams icp{};   // threads resolved
  IcpParams wide{};  // ICP's wide pass
  bool two_pass = false;
  int threads = 1;
  double trust_t = 0.0;  // the trust region [m] ...
  double trust_r = 0.0;  // ... [rad]
};

// A grid candidate's ICP may not leave the grid's basin: on a ground-dominated sub-map (flat
// terrain, few walls) point-to-plane ICP is unconstrained along the ground and can slide off
// (measured: hundreds of metres on a synthetic town). Beyond the trust region the grid's own pose
// is kept (and scored as it is). The motion is measured at the sub-map's centroid.
bool Trusted(const Context& c, const Work& w, std::size_t i, const Eigen::Isometry3d& T) {
  return i < w.n_descriptor || SamePlacement(w.grid_start[i - w.n_descriptor], T,
                                             c.in.submap.centroid, c.trust_t, c.trust_r);
}

// `pass` for candidate i: a grid candidate's ICP stops once it leaves the trust region (its pose
// would not be kept). On the tile's sub-maps most narrow passes that ran to the iteration limit
// were sliding out of it along the ground.
IcpParams InRegion(const Context& c, const Work& w, std::size_t i, IcpParams pass) {
  if (i >= w.n_descriptor) {
    pass.region = [&c, &w, i](const Eigen::Isometry3d& T) { return Trusted(c, w, i, T); };
  }
  return pass;
}

// Whether ICP's result r for candidate i is kept.
bool Kept(const Context& c, const Work& w, std::size_t i, const IcpResult& r) {
  return !r.left_region && Trusted(c, w, i, r.T_target_source);
}

// One ICP pass of candidate i on the coarse probe from its current pose, kept when it stays in
// the trust region; false (and errors[i] set) when ICP fails.
bool CoarsePass(const Context& c, Work& w, std::size_t i, const IcpParams& pass) {
  auto r = c.map.surface().Refine(*c.in.probes.icp_coarse, w.poses[i], InRegion(c, w, i, pass));
  if (!r.ok()) {
    w.errors[i] = r.status();
    return false;
  }
  if (Kept(c, w, i, *r)) w.poses[i] = r->T_target_source;
  return true;
}

// Runs pass(i) for every grid candidate i, one candidate per thread.
template <typename Pass>
void ForEachGridCandidate(const Context& c, const Work& w, const Pass& pass) {
  const int begin = static_cast<int>(w.n_descriptor);
  const int end = static_cast<int>(w.poses.size());
#pragma omp parallel for schedule(dynamic) num_threads(c.threads)
  for (int i = begin; i < end; ++i) pass(static_cast<std::size_t>(i));
}

// The grid candidates' first passes. A grid candidate is off by up to a cell and a yaw bin: a
// pass at a few cells pulls it into the wide pass's reach.
void GridFirstPasses(const Context& c, Work& w) {
  IcpParams pre = c.icp;
  pre.max_correspondence_distance =
      std::max(c.icp.max_correspondence_distance,
               c.params.crossview.icp_distance_cells * c.map.info().bev_cell);
  pre.fine_correspondence_distance = 0.0;
  // Point-to-point: slower to converge but well-posed where point-to-plane is not (the ground
  // constrains neither x, y nor yaw).
  pre.point_to_plane = false;
  pre = UntilWithin(pre, c.icp.max_correspondence_distance);
  ForEachGridCandidate(c, w, [&](std::size_t i) { CoarsePass(c, w, i, pre); });
}

// ICP's wide pass for the grid candidates left, before the pre-score that picks the narrow
// pass's few: after the first pass alone that pre-score left right poses out of the refined few
// (tile sub-maps of 11 scans or more: 26 of 48 right with 8 refined, 27 with 16; with the wide
// pass first, 32 with 8; docs/eval/crossview-ablation/).
void GridWidePasses(const Context& c, Work& w) {
  if (c.two_pass) ForEachGridCandidate(c, w, [&](std::size_t i) { CoarsePass(c, w, i, c.wide); });
}

// The first error among the candidates' passes, or OK.
absl::Status FirstError(const Work& w) {
  for (const auto& e : w.errors) {
    if (!e.ok()) return e;
  }
  return absl::OkStatus();
}

// The grid candidates' 3-D pre-score: the share of the small probe on the map's tangent planes.
// Only the best `keep` stay.
void KeepBestGrid(const Context& c, Work& w, std::size_t keep) {
  if (w.grid_start.size() <= keep) return;
  const HypothesisParams& hp = c.params.hypotheses;
  std::vector<std::pair<double, std::size_t>> order;
  for (std::size_t g = 0; g < w.grid_start.size(); ++g) {
    const OverlapScore o = c.map.surface().Score(*c.in.probes.prescore, w.poses[w.n_descriptor + g],
                                                 hp.overlap_distance, hp.near_factor);
    order.emplace_back(o.plane_overlap, g);
  }
  std::stable_sort(order.begin(), order.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  order.resize(keep);
  std::vector<Eigen::Isometry3d> kept_poses(w.poses.begin(), w.poses.begin() + w.n_descriptor);
  std::vector<Eigen::Isometry3d> kept_start;
  for (const auto& [score, g] : order) {
    kept_poses.push_back(w.poses[w.n_descriptor + g]);
    kept_start.push_back(w.grid_start[g]);
  }
  w.poses = std::move(kept_poses);
  w.grid_start = std::move(kept_start);
  w.errors.assign(w.poses.size(), absl::OkStatus());
}

// ICP's wide pass for every descriptor candidate (the grid's had theirs before the pre-score);
// then a candidate that has converged onto a better pre-scored one (within the narrow pass's
// distance and the merge rotation) is dropped: its narrow pass would end at the same pose, and
// ranking would merge the two. Returns which candidates stay.
std::vector<char> WidePassAndDeduplicate(const Context& c, Work& w, std::size_t* duplicates) {
  std::vector<char> keep(w.poses.size(), 1);
  if (!c.two_pass) return keep;
  const auto wide_pass = [&](std::size_t i) { CoarsePass(c, w, i, c.wide); };
  // One candidate: outside any parallel region, so that ICP's correspondence search uses the cores
  // (a nested region would start its threads anew); several: one per thread.
  if (w.n_descriptor == 1) {
    wide_pass(0);
  } else {
    const int n = static_cast<int>(w.n_descriptor);
#pragma omp parallel for schedule(dynamic) num_threads(c.threads)
    for (int i = 0; i < n; ++i) wide_pass(static_cast<std::size_t>(i));
  }
  const HypothesisParams& hp = c.params.hypotheses;
  const double same_t = std::min(c.icp.fine_correspondence_distance, hp.merge_translation);
  for (std::size_t i = 1; i < w.poses.size(); ++i) {
    for (std::size_t j = 0; j < i && keep[i]; ++j) {
      if (keep[j] && IsNearDuplicate(w.poses[i], w.poses[j], same_t, hp.merge_rotation)) {
        keep[i] = 0;
      }
    }
    if (!keep[i]) ++*duplicates;
  }
  return keep;
}

// ICP's narrow pass (or its only one) on candidate i, then the scores of where it ends.
void RefineAndScoreOne(const Context& c, Work& w, std::size_t i, ScoredCandidate* out) {
  const HypothesisParams& hp = c.params.hypotheses;
  const Probes& probes = c.in.probes;
  Eigen::Isometry3d T = w.poses[i];
  if (c.params.refine) {
    IcpParams pass = c.icp;
    if (c.two_pass) {  // the narrow pass
      pass.max_correspondence_distance = c.icp.fine_correspondence_distance;
      pass.fine_correspondence_distance = 0.0;
    }
    auto r = c.map.surface().Refine(*probes.icp, T, InRegion(c, w, i, pass));
    if (!r.ok()) {
      w.errors[i] = r.status();
      return;
    }
    if (Kept(c, w, i, *r)) T = r->T_target_source;
  }
  out->T_map_submap = T;
  out->inliers = CountInliers(c.in.pairs, T, c.in.inlier_threshold);
  out->correspondences = static_cast<int>(c.in.pairs.size());
  out->overlap = c.map.surface().Score(*probes.score, T, hp.overlap_distance, hp.near_factor);
  out->from_grid = i >= w.n_descriptor;
  out->grid_score = c.in.grid.Score(c.map, T);
  if (c.map.bev() != nullptr && !probes.score->empty()) {
    std::size_t on_map = 0;
    out->above_top = AboveTopShare(*c.map.bev(), *probes.score, T, hp.above_top_margin, &on_map);
    out->above_top_support =
        static_cast<double>(on_map) / static_cast<double>(probes.score->size());
  }
}

}  // namespace

bool SamePlacement(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b,
                   const Eigen::Vector3d& point, double max_translation, double max_rotation) {
  const Eigen::Matrix3d d = a.linear().transpose() * b.linear();
  const double angle = std::acos(std::clamp((d.trace() - 1.0) / 2.0, -1.0, 1.0));
  return (b * point - a * point).norm() <= max_translation && angle <= max_rotation;
}

Probes MakeProbes(const Cloud& geometry, int icp_points, int icp_coarse_points) {
  Probes p;
  p.prescore = Thin(geometry, kPrescorePoints);
  p.score = Thin(geometry, kScorePoints);
  // ICP's probes (its narrow pass on icp_points, its wide pass on icp_coarse_points, which only has
  // to pull the pose into the narrow pass's basin): `larger` when they would not be smaller, the
  // scoring probes when the sizes agree (the defaults), else a thinning of their own.
  const auto thinning = [&](int points, const CloudPtr& larger) -> CloudPtr {
    const std::size_t n = points > 0 ? static_cast<std::size_t>(points) : larger->size();
    if (n >= larger->size()) return larger;
    if (n == kScorePoints) return p.score;
    if (n == kPrescorePoints) return p.prescore;
    return Thin(geometry, n);
  };
  p.icp = thinning(icp_points, p.score);
  p.icp_coarse = thinning(icp_coarse_points, p.icp);
  return p;
}

std::vector<Eigen::Isometry3d> SelectForRefinement(const MapIndex& map, const Probes& probes,
                                                   const std::vector<Candidate>& candidates,
                                                   const HypothesisParams& params) {
  std::vector<std::pair<double, int>> prescore;
  for (int i = 0; i < static_cast<int>(candidates.size()); ++i) {
    const OverlapScore o = map.surface().Score(*probes.prescore, candidates[i].T_target_source,
                                               params.overlap_distance);
    prescore.emplace_back(o.overlap * candidates[i].inliers, i);
  }
  std::stable_sort(prescore.begin(), prescore.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  std::size_t n = std::min<std::size_t>(prescore.size(), std::max(0, params.refine_candidates));
  while (n > 1 && prescore[n - 1].first < params.refine_min_prescore * prescore[0].first) --n;
  std::vector<Eigen::Isometry3d> poses;
  for (std::size_t i = 0; i < n; ++i)
    poses.push_back(candidates[prescore[i].second].T_target_source);
  return poses;
}

absl::StatusOr<RefineResult> RefineAndScore(const MapIndex& map, const RefineInputs& inputs,
                                            const std::vector<Eigen::Isometry3d>& descriptor_poses,
                                            const std::vector<Eigen::Isometry3d>& grid_poses,
                                            const RefineParams& params) {
  Context c{map, inputs, params};
  c.threads = params.threads > 0 ? params.threads : omp_get_max_threads();
  c.icp = params.icp;
  if (c.icp.threads == 0) c.icp.threads = c.threads;
  c.two_pass = params.refine && c.icp.fine_correspondence_distance > 0 &&
               inputs.probes.icp_coarse.get() != inputs.probes.icp.get();
  c.wide = c.icp;
  c.wide.fine_correspondence_distance = 0.0;
  if (c.two_pass) c.wide = UntilWithin(c.wide, c.icp.fine_correspondence_distance);
  c.trust_t = params.crossview.trust_cells * map.info().bev_cell;
  c.trust_r = params.crossview.trust_rotation;

  RefineResult out;
  out.stats.grid_refined = grid_poses.size();
  Work w;
  w.n_descriptor = descriptor_poses.size();
  w.poses = descriptor_poses;
  w.poses.insert(w.poses.end(), grid_poses.begin(), grid_poses.end());
  w.grid_start = grid_poses;
  w.errors.assign(w.poses.size(), absl::OkStatus());

  // The grid candidates: the first pass for all, the wide pass for the best wide_candidates by
  // the pre-score after it, the narrow pass for the best refine_candidates after that.
  const CrossViewParams& cv = params.crossview;
  const auto narrow_keep = static_cast<std::size_t>(std::max(0, cv.refine_candidates));
  if (params.refine && !grid_poses.empty()) {
    GridFirstPasses(c, w);
    if (auto e = FirstError(w); !e.ok()) return e;
    KeepBestGrid(c, w,
                 std::max(narrow_keep, static_cast<std::size_t>(std::max(0, cv.wide_candidates))));
    GridWidePasses(c, w);
    if (auto e = FirstError(w); !e.ok()) return e;
  }
  KeepBestGrid(c, w, narrow_keep);
  const std::vector<char> keep = WidePassAndDeduplicate(c, w, &out.stats.duplicate_candidates);
  const std::size_t n = w.poses.size();
  out.stats.candidates = n - out.stats.duplicate_candidates;

  std::vector<ScoredCandidate> scored(n);
  std::vector<int> todo;
  for (std::size_t i = 0; i < n; ++i) {
    if (keep[i] && w.errors[i].ok()) todo.push_back(static_cast<int>(i));
  }
  if (todo.size() == 1) {  // as the wide pass
    RefineAndScoreOne(c, w, static_cast<std::size_t>(todo[0]), &scored[todo[0]]);
  } else {
#pragma omp parallel for schedule(dynamic) num_threads(c.threads)
    for (int k = 0; k < static_cast<int>(todo.size()); ++k) {
      RefineAndScoreOne(c, w, static_cast<std::size_t>(todo[k]), &scored[todo[k]]);
    }
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (keep[i]) out.scored.push_back(std::move(scored[i]));
  }
  if (auto e = FirstError(w); !e.ok()) return e;
  return out;
}

absl::Status AddCovariances(const MapIndex& map, const Cloud& probe, double max_distance,
                            std::vector<Hypothesis>* hypotheses) {
  PoseCovarianceParams cp;
  cp.max_distance = max_distance;
  for (Hypothesis& h : *hypotheses) {
    auto cov = map.surface().Covariance(probe, h.T_map_submap, cp);
    if (cov.ok()) {
      h.covariance = *cov;
      h.has_covariance = true;
    } else if (!absl::IsFailedPrecondition(cov.status())) {
      return cov.status();
    }
  }
  return absl::OkStatus();
}

}  // namespace mapalign
