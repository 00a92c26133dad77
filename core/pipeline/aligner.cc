#include "core/pipeline/aligner.h"

#include <algorithm>
#include <chrono>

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

int CountInliers(const PointPairs& pairs, const Eigen::Isometry3d& T, double threshold) {
  int n = 0;
  const double t2 = threshold * threshold;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if ((T * pairs.source[i] - pairs.target[i]).squaredNorm() <= t2) ++n;
  }
  return n;
}

}  // namespace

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
  if (absl::Status s = Check(options); !s.ok()) return s;

  FeatureParams sub_params = options.features;
  const double descriptor_voxel = options.submap_descriptor_voxel;
  const bool coarse = descriptor_voxel > 0 && descriptor_voxel != options.features.voxel_size;
  if (coarse) {
    sub_params.normals.radius *= descriptor_voxel / options.features.voxel_size;
    sub_params.voxel_size = descriptor_voxel;
  }
  auto sub = ExtractFeatures(submap, sub_params, &result.timings_ms, options.check_continue);
  if (!sub.ok()) return sub.status();
  // ICP and scoring work on the sub-map at the map's voxel size.
  CloudPtr geometry = sub->cloud;
  if (coarse) {
    const auto t_geo = Clock::now();
    auto g = CleanAndVoxelise(submap, options.features);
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
  if (sub->descriptors.size() > 0) {
    auto mm = MatchDescriptors(sub->descriptors, m.descriptors, map.descriptor_index(),
                               options.matching);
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
  result.diagnostics.correspondences = pairs.size();
  result.timings_ms.matching = MsSince(t0);
  if (absl::Status s = Check(options); !s.ok()) return s;

  t0 = Clock::now();
  std::vector<Candidate> candidates;
  double inlier_threshold = options.ransac.inlier_threshold;
  if (pairs.size() >= 3) {
    if (options.estimator == EstimatorKind::kRansac) {
      auto c = EstimateRansac(pairs, options.ransac);
      if (!c.ok()) return c.status();
      candidates = std::move(*c);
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
  const CloudPtr coarse_probe = Thin(*geometry, 500);
  const CloudPtr probe = Thin(*geometry, 2000);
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
  result.diagnostics.candidates = n_refine;
  std::vector<ScoredCandidate> scored(n_refine);
  std::vector<absl::Status> errors(n_refine);
  const int threads = options.threads > 0 ? options.threads : omp_get_max_threads();
#pragma omp parallel for schedule(dynamic) num_threads(threads)
  for (int i = 0; i < static_cast<int>(n_refine); ++i) {
    Eigen::Isometry3d T = candidates[prescore[i].second].T_target_source;
    if (options.refine) {
      auto r = map.surface().Refine(*probe, T, options.icp);
      if (!r.ok()) {
        errors[i] = r.status();
        continue;
      }
      T = r->T_target_source;
    }
    scored[i].T_map_submap = T;
    scored[i].inliers = CountInliers(pairs, T, inlier_threshold);
    scored[i].correspondences = static_cast<int>(pairs.size());
    scored[i].overlap = map.surface().Score(*probe, T, hp.overlap_distance);
  }
  for (const auto& e : errors) {
    if (!e.ok()) return e;
  }
  result.hypotheses = RankHypotheses(std::move(scored), options.hypotheses);
  result.timings_ms.refinement = MsSince(t0);
  result.timings_ms.total = MsSince(t_start);
  return result;
}

}  // namespace mapalign
