#include "core/pipeline/aligner.h"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <optional>

#include "absl/strings/str_cat.h"
#include "core/pipeline/presets.h"
#include "core/pipeline/stage_util.h"

namespace mapalign {
namespace {

using Clock = std::chrono::steady_clock;

using internal::MsSince;

absl::Status Check(const AlignOptions& o) { return internal::CheckContinue(o.check_continue); }

// Every n-th point so that at most max_points remain (deterministic).
CloudPtr Thin(const Cloud& cloud, std::size_t max_points) {
  auto out = std::make_shared<Cloud>();
  const std::size_t step = std::max<std::size_t>(1, (cloud.size() + max_points - 1) / max_points);
  out->reserve(cloud.size() / step + 1);
  for (std::size_t i = 0; i < cloud.size(); i += step) out->push_back(cloud[i]);
  return out;
}

// Whether poses a and b put the sub-map in one place: `point` (its centroid) moved at most
// max_translation [m] and the rotation between them at most max_rotation [rad].
bool SamePlacement(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b,
                   const Eigen::Vector3d& point, double max_translation, double max_rotation) {
  const Eigen::Matrix3d d = a.linear().transpose() * b.linear();
  const double angle = std::acos(std::clamp((d.trace() - 1.0) / 2.0, -1.0, 1.0));
  return (b * point - a * point).norm() <= max_translation && angle <= max_rotation;
}

// The sub-map rotated by R (gravity alignment), points only.
CloudPtr Rotate(const Cloud& cloud, const Eigen::Matrix3d& rotation) {
  auto out = std::make_shared<Cloud>(cloud);
  const Eigen::Matrix3f r = rotation.cast<float>();
  for (auto& p : out->points) p.getVector3fMap() = r * p.getVector3fMap();
  return out;
}

absl::Status ValidateModes(const AlignOptions& o) {
  if (o.submap_gravity) {
    if (absl::StatusOr<Eigen::Matrix3d> r = GravityAlignment(*o.submap_gravity); !r.ok()) {
      return r.status();
    }
  }
  if (o.prior) {
    if (!o.prior->position.allFinite()) {
      return absl::InvalidArgumentError("position prior: non-finite position");
    }
    if (!(o.prior->radius > 0.0) || !std::isfinite(o.prior->radius)) {
      return absl::InvalidArgumentError("position prior: radius must be finite and > 0");
    }
  }
  if (o.clique_match_k < 1 || o.clique_match_k > 16) {
    return absl::InvalidArgumentError("clique_match_k must be 1..16");
  }
  if (o.prior_candidates < 1 || o.prior_candidates > 64) {
    return absl::InvalidArgumentError("prior_candidates must be 1..64");
  }
  if (o.crossview.refine_candidates < 0 || o.crossview.prescore_candidates < 0 ||
      !(o.crossview.icp_distance_cells > 0) || !std::isfinite(o.crossview.min_extent)) {
    return absl::InvalidArgumentError(
        "crossview: refine_candidates and prescore_candidates must be >= 0, icp_distance_cells > "
        "0, min_extent finite");
  }
  return absl::OkStatus();
}

// Mutual nearest-neighbour matching restricted to the map descriptors in the prior's region
// (`inside`, one flag per map descriptor): each sub-map descriptor takes the nearest of its
// `candidates` nearest map descriptors that is inside, then the mutual check (that map
// descriptor's nearest sub-map descriptor is this one) as in MatchDescriptors. Querying the full
// map index with a few more neighbours avoids building an index over the region per request.
absl::StatusOr<std::vector<DescriptorMatch>> MatchInRegion(
    const DescriptorSet& source, const DescriptorSet& target, const DescriptorIndex& target_index,
    const std::vector<char>& inside, int candidates, const MatchParams& params) {
  std::vector<DescriptorMatch> matches;
  if (source.size() == 0 || target.size() == 0) return matches;
  if (source.kind != target.kind || source.dim != target.dim) {
    return absl::InvalidArgumentError("matching: descriptor kinds differ");
  }
  const int k = std::max(candidates, params.k);
  std::vector<int> idx;
  std::vector<float> dist;
  if (absl::Status s = target_index.Knn(source.data.data(), source.size(), source.dim, k,
                                        params.checks, params.threads, &idx, &dist);
      !s.ok()) {
    return s;
  }
  for (std::size_t i = 0; i < source.size(); ++i) {
    int kept = 0;
    for (int j = 0; j < k && kept < params.k; ++j) {
      const int t = idx[i * k + j];
      if (t < 0 || !inside[static_cast<std::size_t>(t)]) continue;
      matches.push_back({static_cast<int>(i), t, std::sqrt(dist[i * k + j])});
      ++kept;
    }
  }
  if (!params.mutual || matches.empty()) return matches;
  return KeepMutual(source, target, matches, params);
}

int CountInliers(const PointPairs& pairs, const Eigen::Isometry3d& T, double threshold) {
  int n = 0;
  const double t2 = threshold * threshold;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if ((T * pairs.source[i] - pairs.target[i]).squaredNorm() <= t2) ++n;
  }
  return n;
}

// The cross-view search on one sub-map: its candidates as poses of `geometry`'s frame (the
// sub-map, or its gravity-aligned copy when gravity was given) in the map, and what scores a pose
// on the grid later. No candidates when the sub-map is too narrow (kAuto) or shows no ground to
// estimate gravity from.
struct GridSearch {
  // One searched orientation: the sub-map prepared in a gravity-aligned frame.
  struct Frame {
    BevSubmap sub;
    Eigen::Isometry3d T_aligned_geometry = Eigen::Isometry3d::Identity();
  };
  std::vector<Eigen::Isometry3d> poses;
  std::vector<double> scores;  // each pose's BevCandidate::score
  std::vector<Frame> frames;

  // The best grid score of a pose of `geometry`'s frame in the map over the searched frames (0
  // without a search).
  double Score(const MapIndex& map, const Eigen::Isometry3d& T_map_geometry) const {
    double best = 0.0;
    for (const Frame& f : frames) {
      best = std::max(
          best, ScoreBevPose(*map.bev(), f.sub, T_map_geometry * f.T_aligned_geometry.inverse()));
    }
    return best;
  }
};

// Gravity estimates closer than this are one orientation to search [rad].
constexpr double kSameGravity = 1.5 * M_PI / 180.0;

absl::StatusOr<GridSearch> GridCandidates(const MapIndex& map, const Cloud& geometry,
                                          const AlignOptions& options,
                                          const Eigen::Matrix3d& R_aligned_submap,
                                          AlignDiagnostics* diagnostics) {
  GridSearch out;
  const CrossViewParams& cv = options.crossview;
  const int wanted = std::max(cv.refine_candidates, cv.prescore_candidates);
  if (geometry.empty() || cv.refine_candidates == 0) return out;
  Eigen::Vector2f lo(std::numeric_limits<float>::max(), std::numeric_limits<float>::max());
  Eigen::Vector2f hi = -lo;
  for (const PointT& p : geometry.points) {
    lo = lo.cwiseMin(Eigen::Vector2f(p.x, p.y));
    hi = hi.cwiseMax(Eigen::Vector2f(p.x, p.y));
  }
  if (cv.mode == CrossViewMode::kAuto && (hi - lo).maxCoeff() < cv.min_extent) return out;
  // The aligned frames (gravity -z) to search. Given gravity has already rotated `geometry`;
  // estimated gravity gives one or two (walls and ground, ground alone) when they disagree.
  std::vector<Eigen::Matrix3d> rotations;
  if (options.submap_gravity) {
    rotations.push_back(Eigen::Matrix3d::Identity());
  } else {
    GravityParams gp = cv.gravity;
    if (gp.threads == 0) gp.threads = options.threads;
    auto g = EstimateGravity(geometry, gp);
    if (!g.ok()) {
      if (absl::IsFailedPrecondition(g.status())) return out;  // no ground to go by
      return g.status();
    }
    diagnostics->gravity_estimated = true;
    diagnostics->gravity_tilt = g->tilt;
    rotations.push_back(
        Eigen::Quaterniond::FromTwoVectors(g->up, Eigen::Vector3d::UnitZ()).toRotationMatrix());
    if (std::acos(std::clamp(g->up.dot(g->up_ground), -1.0, 1.0)) > kSameGravity) {
      rotations.push_back(Eigen::Quaterniond::FromTwoVectors(g->up_ground, Eigen::Vector3d::UnitZ())
                              .toRotationMatrix());
    }
  }
  BevSearchParams sp = cv.search;
  if (sp.threads == 0) sp.threads = options.threads;
  sp.candidates = std::max(sp.candidates, wanted);
  // Each frame's candidates, best first; then taken in turn so that each frame gets its share.
  std::vector<std::vector<BevCandidate>> found;
  for (const Eigen::Matrix3d& R : rotations) {
    const CloudPtr aligned = Rotate(geometry, R);
    // The centre: the robot's scan positions when known (the sub-map is densest around them).
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    if (!options.submap_viewpoints.empty()) {
      for (const Eigen::Vector3f& v : options.submap_viewpoints) {
        centre += R * (R_aligned_submap * v.cast<double>());
      }
      centre /= static_cast<double>(options.submap_viewpoints.size());
    } else {
      for (const PointT& p : aligned->points) centre += p.getVector3fMap().cast<double>();
      centre /= static_cast<double>(aligned->size());
    }
    auto sub = PrepareBevSubmap(*map.bev(), *aligned, centre);
    if (!sub.ok()) {
      if (absl::IsInvalidArgument(sub.status())) continue;  // nothing near its centre
      return sub.status();
    }
    auto c = SearchBev(*map.bev(), *sub, sp, &diagnostics->grid);
    if (!c.ok()) return c.status();
    diagnostics->grid_candidates += c->size();
    GridSearch::Frame f;
    f.sub = std::move(*sub);
    f.T_aligned_geometry.linear() = R;
    out.frames.push_back(std::move(f));
    found.push_back(std::move(*c));
  }
  for (std::size_t rank = 0; static_cast<int>(out.poses.size()) < wanted; ++rank) {
    bool any = false;
    for (std::size_t f = 0; f < found.size(); ++f) {
      if (rank >= found[f].size() || static_cast<int>(out.poses.size()) >= wanted) {
        continue;
      }
      out.poses.push_back(found[f][rank].T_map_aligned * out.frames[f].T_aligned_geometry);
      out.scores.push_back(found[f][rank].score);
      any = true;
    }
    if (!any) break;
  }
  return out;
}

}  // namespace

bool InPriorRegion(const PositionPrior& prior, const Eigen::Vector3d& p) {
  return (p.head<2>() - prior.position.head<2>()).squaredNorm() <= prior.radius * prior.radius;
}

absl::StatusOr<Eigen::Matrix3d> GravityAlignment(const Eigen::Vector3d& gravity) {
  if (!gravity.allFinite()) return absl::InvalidArgumentError("gravity: non-finite vector");
  const double norm = gravity.norm();
  if (!(norm > 1e-9)) return absl::InvalidArgumentError("gravity: zero-length vector");
  return Eigen::Quaterniond::FromTwoVectors(gravity / norm, -Eigen::Vector3d::UnitZ())
      .toRotationMatrix();
}

absl::StatusOr<AlignResult> Align(const MapIndex& map, const Cloud& submap,
                                  const AlignOptions& options) {
  const auto t_start = Clock::now();
  AlignResult result;
  result.diagnostics.overlap_distance = options.hypotheses.overlap_distance;
  if (FeatureParamsKey(options.features) != map.info().params_key) {
    return absl::FailedPreconditionError(absl::StrCat(
        "the map index was built with other feature parameters (preset '", map.info().preset,
        "'); use the same preset and voxel size, or rebuild the index"));
  }
  if (submap.empty()) return absl::InvalidArgumentError("sub-map is empty");
  if (absl::Status s = ValidateModes(options); !s.ok()) return s;
  if (absl::Status s = Check(options); !s.ok()) return s;

  // Gravity-aware: work in a sub-map frame whose gravity is -z (as the map's), so that the
  // estimators need only yaw and translation; T_map_submap = T_map_aligned * R_aligned_submap.
  Eigen::Matrix3d R_aligned_submap = Eigen::Matrix3d::Identity();
  CloudPtr aligned;
  if (options.submap_gravity) {
    R_aligned_submap = *GravityAlignment(*options.submap_gravity);
    aligned = Rotate(submap, R_aligned_submap);
    result.diagnostics.gravity_aligned = true;
  }
  const Cloud& input = aligned ? *aligned : submap;

  FeatureParams sub_params = options.features;
  sub_params.normals.orientation = NormalOrientation::kViewpoint;
  sub_params.normals.viewpoints.clear();
  for (const Eigen::Vector3f& v : options.submap_viewpoints) {
    sub_params.normals.viewpoints.push_back(R_aligned_submap.cast<float>() * v);
  }
  const double descriptor_voxel = options.submap_descriptor_voxel;
  const bool coarse = descriptor_voxel > 0 && descriptor_voxel != options.features.voxel_size;
  if (coarse) {
    sub_params.normals.radius *= descriptor_voxel / options.features.voxel_size;
    sub_params.voxel_size = descriptor_voxel;
  }
  const CrossViewMode grid_mode = options.crossview.mode;
  if (grid_mode == CrossViewMode::kOnly && map.bev() == nullptr) {
    return absl::FailedPreconditionError(
        "cross-view only: the map index has no grid (built with the cross-view search off)");
  }
  const bool use_descriptors = grid_mode != CrossViewMode::kOnly;
  absl::StatusOr<SideFeatures> sub = SideFeatures{};
  if (use_descriptors) {
    sub = ExtractFeatures(input, sub_params, &result.timings_ms, options.check_continue);
    if (!sub.ok()) return sub.status();
  }
  // ICP and scoring work on the sub-map at the map's voxel size.
  CloudPtr geometry = sub->cloud;
  if (coarse || !use_descriptors) {
    const auto t_geo = Clock::now();
    auto g = CleanAndVoxelise(input, options.features);
    if (!g.ok()) return g.status();
    geometry = *g;
    result.timings_ms.preprocessing += MsSince(t_geo);
  }
  result.diagnostics.submap_points = submap.size();
  result.diagnostics.voxel_points = geometry->size();
  result.diagnostics.keypoints = sub->keypoints;
  result.diagnostics.descriptors = sub->descriptors.size();
  if (absl::Status s = Check(options); !s.ok()) return s;

  auto t0 = Clock::now();
  const SideFeatures& m = map.features();
  std::vector<DescriptorMatch> matches;
  MatchParams match = options.matching;
  if (options.estimator == EstimatorKind::kClique) {
    match.k = std::max(match.k, options.clique_match_k);
  }
  if (sub->descriptors.size() > 0 && options.prior) {
    std::vector<char> inside(m.descriptors.size(), 0);
    for (std::size_t i = 0; i < inside.size(); ++i) {
      inside[i] = InPriorRegion(*options.prior, m.descriptors.positions[i].cast<double>()) ? 1 : 0;
      result.diagnostics.prior_map_descriptors += inside[i];
    }
    auto mm = MatchInRegion(sub->descriptors, m.descriptors, map.descriptor_index(), inside,
                            options.prior_candidates, match);
    if (!mm.ok()) return mm.status();
    matches = std::move(*mm);
  } else if (sub->descriptors.size() > 0) {
    auto mm = MatchDescriptors(sub->descriptors, m.descriptors, map.descriptor_index(), match);
    if (!mm.ok()) return mm.status();
    matches = std::move(*mm);
  }
  PointPairs pairs;
  pairs.source.reserve(matches.size());
  pairs.target.reserve(matches.size());
  for (const auto& c : matches) {
    pairs.source.push_back(sub->descriptors.positions[c.source].cast<double>());
    pairs.target.push_back(m.descriptors.positions[c.target].cast<double>());
  }
  if (options.estimator == EstimatorKind::kClique) {
    // The clique estimator's vertex cap keeps the most similar descriptors first.
    pairs.weight.reserve(matches.size());
    for (const auto& c : matches) pairs.weight.push_back(1.0 / (1.0 + c.distance));
  }
  result.diagnostics.correspondences = pairs.size();
  result.timings_ms.matching = MsSince(t0);
  if (absl::Status s = Check(options); !s.ok()) return s;

  t0 = Clock::now();
  std::vector<Candidate> candidates;
  double inlier_threshold = options.ransac.inlier_threshold;
  if (pairs.size() >= 3) {
    if (options.estimator == EstimatorKind::kRansac) {
      RansacParams ransac = options.ransac;
      ransac.yaw_only = options.submap_gravity.has_value();
      auto c = EstimateRansac(pairs, ransac);
      if (!c.ok()) return c.status();
      candidates = std::move(*c);
    } else if (options.estimator == EstimatorKind::kClique) {
      CliqueParams clique = options.clique;
      clique.yaw_only = options.submap_gravity.has_value();
      auto c = EstimateClique(pairs, clique);
      if (!c.ok()) return c.status();
      inlier_threshold = clique.inlier_threshold > 0 ? clique.inlier_threshold : clique.noise_bound;
      result.diagnostics.clique = c->stats;
      candidates = std::move(c->candidates);
    } else {
      auto c = EstimateFgr(pairs, options.fgr);
      if (!c.ok()) return c.status();
      inlier_threshold = options.fgr.inlier_threshold;
      if (c->inliers > 0) candidates.push_back(std::move(*c));
    }
  }
  result.timings_ms.estimation = MsSince(t0);
  if (absl::Status s = Check(options); !s.ok()) return s;

  // The cross-view search, whose candidates join the descriptors' after their pre-selection.
  GridSearch grid;
  if (grid_mode != CrossViewMode::kOff && map.bev() != nullptr) {
    t0 = Clock::now();
    auto g = GridCandidates(map, *geometry, options, R_aligned_submap, &result.diagnostics);
    if (!g.ok()) return g.status();
    grid = std::move(*g);
    result.timings_ms.estimation += MsSince(t0);
    if (absl::Status s = Check(options); !s.ok()) return s;
  }

  t0 = Clock::now();
  // Two passes keep the cost bounded whatever the sub-map size: every candidate is pre-scored on a
  // small probe (cheap), and only the best few are refined by ICP and scored on a larger one.
  constexpr std::size_t kPrescorePoints = 500;
  constexpr std::size_t kScorePoints = 2000;
  const CloudPtr coarse_probe = Thin(*geometry, kPrescorePoints);
  const CloudPtr probe = Thin(*geometry, kScorePoints);
  // ICP's probes (its narrow pass on icp_points, its wide pass on icp_coarse_points, which only has
  // to pull the pose into the narrow pass's basin): `larger` when they would not be smaller, the
  // scoring probes when the sizes agree (the defaults), else a thinning of their own.
  const auto icp_thinning = [&](int points, const CloudPtr& larger) -> CloudPtr {
    const std::size_t n = points > 0 ? static_cast<std::size_t>(points) : larger->size();
    if (n >= larger->size()) return larger;
    if (n == kScorePoints) return probe;
    if (n == kPrescorePoints) return coarse_probe;
    return Thin(*geometry, n);
  };
  const CloudPtr icp_probe = icp_thinning(options.icp_points, probe);
  const CloudPtr icp_coarse_probe = icp_thinning(options.icp_coarse_points, icp_probe);
  const HypothesisParams& hp = options.hypotheses;
  std::vector<std::pair<double, int>> prescore;
  for (int i = 0; i < static_cast<int>(candidates.size()); ++i) {
    const OverlapScore o =
        map.surface().Score(*coarse_probe, candidates[i].T_target_source, hp.overlap_distance);
    prescore.emplace_back(o.overlap * candidates[i].inliers, i);
  }
  std::stable_sort(prescore.begin(), prescore.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  // Candidates far behind the best cannot end up confident (the margin term is squared): do not
  // spend ICP on them.
  std::size_t n_refine = std::min<std::size_t>(prescore.size(), std::max(0, hp.refine_candidates));
  while (n_refine > 1 &&
         prescore[n_refine - 1].first < hp.refine_min_prescore * prescore[0].first) {
    --n_refine;
  }
  const int threads = options.threads > 0 ? options.threads : omp_get_max_threads();
  const std::size_t n_descriptor = n_refine;
  result.timings_ms.refinement += MsSince(t0);
  // Where a pose puts the sub-map is judged at its centroid, not at its frame's origin (which may
  // lie far from the points, where a small turn moves it far).
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const PointT& p : geometry->points) centroid += p.getVector3fMap().cast<double>();
  if (!geometry->empty()) centroid /= static_cast<double>(geometry->size());
  // The trust region of a grid candidate's ICP (below), and what counts as another placement.
  const double trust_t = options.crossview.trust_cells * map.info().bev_cell;
  const double trust_r = options.crossview.trust_rotation;
  // Refines the descriptor candidates chosen above and `grid`'s, scores and ranks them.
  const auto refine_and_rank = [&](const std::vector<Eigen::Isometry3d>& grid_poses)
      -> absl::StatusOr<std::vector<Hypothesis>> {
    const auto t_refine = Clock::now();
    result.diagnostics.duplicate_candidates = 0;
    result.diagnostics.grid_refined = grid_poses.size();
    std::size_t n_refine = n_descriptor + grid_poses.size();
    std::vector<Eigen::Isometry3d> poses(n_refine);
    std::vector<absl::Status> errors(n_refine);
    for (std::size_t i = 0; i < n_descriptor; ++i) {
      poses[i] = candidates[prescore[i].second].T_target_source;
    }
    for (std::size_t i = 0; i < grid_poses.size(); ++i) poses[n_descriptor + i] = grid_poses[i];
    // Where each grid candidate started (the trust region's centre), in the order of `poses`.
    std::vector<Eigen::Isometry3d> grid_start = grid_poses;
    // A grid candidate's ICP may not leave the grid's basin: on a ground-dominated sub-map (flat
    // terrain, few walls) point-to-plane ICP is unconstrained along the ground and can slide off
    // (measured: hundreds of metres on a synthetic town). Beyond the trust region the grid's own
    // pose is kept (and scored as it is). The motion is measured at the sub-map's centroid.
    const auto trusted = [&](std::size_t i, const Eigen::Isometry3d& T) {
      return i < n_descriptor ||
             SamePlacement(grid_start[i - n_descriptor], T, centroid, trust_t, trust_r);
    };
    IcpParams icp = options.icp;
    if (icp.threads == 0) icp.threads = threads;
    const bool two_pass = options.refine && icp.fine_correspondence_distance > 0 &&
                          icp_coarse_probe.get() != icp_probe.get();
    IcpParams wide = icp;
    wide.fine_correspondence_distance = 0.0;
    // One ICP pass of candidate i on the coarse probe from its current pose, kept when it stays in
    // the trust region; false (and errors[i] set) when ICP fails.
    const auto coarse_pass = [&](int i, const IcpParams& pass) {
      auto r = map.surface().Refine(*icp_coarse_probe, poses[i], pass);
      if (!r.ok()) {
        errors[i] = r.status();
        return false;
      }
      if (trusted(i, r->T_target_source)) poses[i] = r->T_target_source;
      return true;
    };
    if (options.refine && !grid_poses.empty()) {
      // A grid candidate is off by up to a cell and a yaw bin: a first pass at a few cells pulls it
      // into the wide pass's reach.
      const std::vector<double> distances = {
          std::max(icp.max_correspondence_distance,
                   options.crossview.icp_distance_cells * map.info().bev_cell)};
      const auto pre_pass = [&](int i) {
        for (double d : distances) {
          IcpParams pre = icp;
          pre.max_correspondence_distance = d;
          pre.fine_correspondence_distance = 0.0;
          // Point-to-point: slower to converge but well-posed where point-to-plane is not (the
          // ground constrains neither x, y nor yaw).
          pre.point_to_plane = false;
          if (!coarse_pass(i, pre)) return;
        }
        // ICP's wide pass too, before the pre-score: after the first pass alone the pre-score
        // left right poses out of the refined few (tile sub-maps of 11 scans or more: 26 of 48
        // right with 8 refined, 27 with 16; with the wide pass first, 32 with 8;
        // docs/eval/crossview-ablation/).
        if (two_pass) coarse_pass(i, wide);
      };
#pragma omp parallel for schedule(dynamic) num_threads(threads)
      for (int i = static_cast<int>(n_descriptor); i < static_cast<int>(n_refine); ++i) pre_pass(i);
    }
    for (const auto& e : errors) {
      if (!e.ok()) return e;
    }
    // The grid candidates' 3-D pre-score (after the first and the wide pass): the share of the
    // small probe on the map's tangent planes. Only the best refine_candidates go on to the narrow
    // pass.
    const std::size_t grid_keep =
        static_cast<std::size_t>(std::max(0, options.crossview.refine_candidates));
    if (grid_start.size() > grid_keep) {
      std::vector<std::pair<double, std::size_t>> order;
      for (std::size_t g = 0; g < grid_start.size(); ++g) {
        const OverlapScore o = map.surface().Score(*coarse_probe, poses[n_descriptor + g],
                                                   hp.overlap_distance, hp.near_factor);
        order.emplace_back(o.plane_overlap, g);
      }
      std::stable_sort(order.begin(), order.end(),
                       [](const auto& a, const auto& b) { return a.first > b.first; });
      order.resize(grid_keep);
      std::vector<Eigen::Isometry3d> kept_poses(poses.begin(), poses.begin() + n_descriptor);
      std::vector<Eigen::Isometry3d> kept_start;
      for (const auto& [score, g] : order) {
        kept_poses.push_back(poses[n_descriptor + g]);
        kept_start.push_back(grid_start[g]);
      }
      poses = std::move(kept_poses);
      grid_start = std::move(kept_start);
      n_refine = poses.size();
      errors.assign(n_refine, absl::OkStatus());
    }
    std::vector<char> keep(n_refine, 1);
    if (two_pass) {
      // ICP's wide pass for every descriptor candidate (the grid's had theirs before the
      // pre-score); then a candidate that has converged onto a better pre-scored one (within the
      // narrow pass's distance and the merge rotation) is dropped: its narrow pass would end at the
      // same pose, and ranking would merge the two.
      const auto wide_pass = [&](int i) { coarse_pass(i, wide); };
      // One candidate: outside any parallel region, so that ICP's correspondence search uses the
      // cores (a nested region would start its threads anew); several: one per thread.
      if (n_descriptor == 1) {
        wide_pass(0);
      } else {
#pragma omp parallel for schedule(dynamic) num_threads(threads)
        for (int i = 0; i < static_cast<int>(n_descriptor); ++i) wide_pass(i);
      }
      const double same_t = std::min(icp.fine_correspondence_distance, hp.merge_translation);
      for (std::size_t i = 1; i < n_refine; ++i) {
        for (std::size_t j = 0; j < i && keep[i]; ++j) {
          if (keep[j] && IsNearDuplicate(poses[i], poses[j], same_t, hp.merge_rotation))
            keep[i] = 0;
        }
        if (!keep[i]) ++result.diagnostics.duplicate_candidates;
      }
    }
    result.diagnostics.candidates = n_refine - result.diagnostics.duplicate_candidates;
    std::vector<ScoredCandidate> scored(n_refine);
    std::vector<int> todo;
    for (std::size_t i = 0; i < n_refine; ++i) {
      if (keep[i] && errors[i].ok()) todo.push_back(static_cast<int>(i));
    }
    const auto refine_and_score = [&](int i) {
      Eigen::Isometry3d T = poses[i];
      if (options.refine) {
        IcpParams pass = icp;
        if (two_pass) {  // the narrow pass
          pass.max_correspondence_distance = icp.fine_correspondence_distance;
          pass.fine_correspondence_distance = 0.0;
        }
        auto r = map.surface().Refine(*icp_probe, T, pass);
        if (!r.ok()) {
          errors[i] = r.status();
          return;
        }
        if (trusted(i, r->T_target_source)) T = r->T_target_source;
      }
      scored[i].T_map_submap = T;
      scored[i].inliers = CountInliers(pairs, T, inlier_threshold);
      scored[i].correspondences = static_cast<int>(pairs.size());
      scored[i].overlap = map.surface().Score(*probe, T, hp.overlap_distance, hp.near_factor);
      scored[i].from_grid = static_cast<std::size_t>(i) >= n_descriptor;
      scored[i].grid_score = grid.Score(map, T);
      if (map.bev() != nullptr && !probe->empty()) {
        std::size_t on_map = 0;
        scored[i].above_top = AboveTopShare(*map.bev(), *probe, T, hp.above_top_margin, &on_map);
        scored[i].above_top_support =
            static_cast<double>(on_map) / static_cast<double>(probe->size());
      }
    };
    if (todo.size() == 1) {  // as the wide pass
      refine_and_score(todo[0]);
    } else {
#pragma omp parallel for schedule(dynamic) num_threads(threads)
      for (int k = 0; k < static_cast<int>(todo.size()); ++k) refine_and_score(todo[k]);
    }
    std::vector<ScoredCandidate> refined;
    for (std::size_t i = 0; i < n_refine; ++i) {
      if (keep[i]) refined.push_back(std::move(scored[i]));
    }
    for (const auto& e : errors) {
      if (!e.ok()) return e;
    }
    result.timings_ms.refinement += MsSince(t_refine);
    RankStats rank;
    auto ranked = RankHypotheses(std::move(refined), options.hypotheses, &rank);
    result.diagnostics.least_above_top = rank.least_above_top;
    return ranked;
  };

  // In kAuto the descriptors' candidates are ranked alone first (scored on the grid all the same);
  // when their answer is confident, only the search's candidates that rival it are refined
  // (CrossViewParams::confident_probability).
  const CrossViewParams& cv = options.crossview;
  std::vector<Hypothesis> ranked;
  std::optional<std::vector<Hypothesis>> alone;
  if (grid_mode == CrossViewMode::kAuto && !grid.poses.empty() && n_descriptor > 0 &&
      cv.confident_probability <= 1.0) {
    auto a = refine_and_rank({});
    if (!a.ok()) return a.status();
    if (!a->empty() && a->front().confidence >= cv.confident_probability) alone = std::move(*a);
  }
  if (alone) {
    const Eigen::Isometry3d& best = alone->front().T_map_submap;
    // The search's best candidates elsewhere, in its order (best grid score first).
    std::vector<std::pair<double, std::size_t>> elsewhere;
    for (std::size_t i = 0; i < grid.poses.size(); ++i) {
      if (!SamePlacement(best, grid.poses[i], centroid, trust_t, 2.0 * trust_r)) {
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
    if (rivals.empty()) {
      ranked = std::move(*alone);
    } else {
      auto r = refine_and_rank(rivals);
      if (!r.ok()) return r.status();
      ranked = std::move(*r);
    }
  } else {
    auto all = refine_and_rank(grid.poses);
    if (!all.ok()) return all.status();
    ranked = std::move(*all);
  }
  result.hypotheses = std::move(ranked);
  t0 = Clock::now();
  // Each answer's covariance, on the scoring probe at its pose (in the frame ICP worked in: the
  // gravity rotation below turns the sub-map's frame, not the pose's position or the map's axes).
  PoseCovarianceParams cp;
  cp.max_distance = hp.overlap_distance;
  for (Hypothesis& h : result.hypotheses) {
    auto cov = map.surface().Covariance(*probe, h.T_map_submap, cp);
    if (cov.ok()) {
      h.covariance = *cov;
      h.has_covariance = true;
    } else if (!absl::IsFailedPrecondition(cov.status())) {
      return cov.status();
    }
  }
  if (options.submap_gravity) {
    for (Hypothesis& h : result.hypotheses) h.T_map_submap.linear() *= R_aligned_submap;
  }
  result.timings_ms.refinement += MsSince(t0);
  result.timings_ms.total = MsSince(t_start);
  return result;
}

}  // namespace mapalign
