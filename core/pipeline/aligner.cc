#include "core/pipeline/aligner.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include <omp.h>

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
  return absl::OkStatus();
}

// Mutual nearest-neighbour matching restricted to the map descriptors in the prior's region
// (`inside`, one flag per map descriptor): each sub-map descriptor takes the nearest of its
// `candidates` nearest map descriptors that is inside, then the mutual check (that map
// descriptor's nearest sub-map descriptor is this one) as in MatchDescriptors. Querying the full
// map index with a few more neighbours avoids building an index over the region per request.
absl::StatusOr<std::vector<DescriptorMatch>> MatchInRegion(const DescriptorSet& source,
                                                           const DescriptorSet& target,
                                                           const DescriptorIndex& target_index,
                                                           const std::vector<char>& inside,
                                                           int candidates,
                                                           const MatchParams& params) {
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
  auto sub = ExtractFeatures(input, sub_params, &result.timings_ms, options.check_continue);
  if (!sub.ok()) return sub.status();
  // ICP and scoring work on the sub-map at the map's voxel size.
  CloudPtr geometry = sub->cloud;
  if (coarse) {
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
  while (n_refine > 1 && prescore[n_refine - 1].first < hp.refine_min_prescore * prescore[0].first) {
    --n_refine;
  }
  const int threads = options.threads > 0 ? options.threads : omp_get_max_threads();
  std::vector<Eigen::Isometry3d> poses(n_refine);
  std::vector<absl::Status> errors(n_refine);
  for (std::size_t i = 0; i < n_refine; ++i) poses[i] = candidates[prescore[i].second].T_target_source;
  IcpParams icp = options.icp;
  if (icp.threads == 0) icp.threads = threads;
  const bool two_pass = options.refine && icp.fine_correspondence_distance > 0 &&
                        icp_coarse_probe.get() != icp_probe.get();
  std::vector<char> keep(n_refine, 1);
  if (two_pass) {
    // ICP's wide pass for every candidate; then a candidate that has converged onto a better
    // pre-scored one (within the narrow pass's distance and the merge rotation) is dropped: its
    // narrow pass would end at the same pose, and ranking would merge the two.
    IcpParams wide = icp;
    wide.fine_correspondence_distance = 0.0;
    const auto wide_pass = [&](int i) {
      auto r = map.surface().Refine(*icp_coarse_probe, poses[i], wide);
      if (r.ok()) {
        poses[i] = r->T_target_source;
      } else {
        errors[i] = r.status();
      }
    };
    // One candidate: outside any parallel region, so that ICP's correspondence search uses the
    // cores (a nested region would start its threads anew); several: one per thread.
    if (n_refine == 1) {
      wide_pass(0);
    } else {
#pragma omp parallel for schedule(dynamic) num_threads(threads)
      for (int i = 0; i < static_cast<int>(n_refine); ++i) wide_pass(i);
    }
    const double same_t = std::min(icp.fine_correspondence_distance, hp.merge_translation);
    for (std::size_t i = 1; i < n_refine; ++i) {
      for (std::size_t j = 0; j < i && keep[i]; ++j) {
        if (keep[j] && IsNearDuplicate(poses[i], poses[j], same_t, hp.merge_rotation)) keep[i] = 0;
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
      T = r->T_target_source;
    }
    scored[i].T_map_submap = T;
    scored[i].inliers = CountInliers(pairs, T, inlier_threshold);
    scored[i].correspondences = static_cast<int>(pairs.size());
    scored[i].overlap = map.surface().Score(*probe, T, hp.overlap_distance, hp.near_factor);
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
  result.hypotheses = RankHypotheses(std::move(refined), options.hypotheses);
  if (options.submap_gravity) {
    for (Hypothesis& h : result.hypotheses) h.T_map_submap.linear() *= R_aligned_submap;
  }
  result.timings_ms.refinement = MsSince(t0);
  result.timings_ms.total = MsSince(t_start);
  return result;
}

}  // namespace mapalign
