#include "core/eval/sessions.h"

#include <chrono>

#include "absl/strings/str_format.h"
#include "core/eval/metrics.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/map_index.h"
#include "core/sim/scene.h"
#include "core/util/hash.h"

namespace mapalign {

absl::StatusOr<SessionReport> RunSessions(const EvalRun& run, const SessionParams& params) {
  if (run.map == nullptr || run.map->empty())
    return absl::InvalidArgumentError("sessions: empty map");
  if (run.scans.empty() || run.scans.size() != run.T_odom_scan.size()) {
    return absl::InvalidArgumentError("sessions: scans and poses differ in number (or none)");
  }
  if (params.sessions < 1 || params.k_step < 1 || params.max_scans < 0 ||
      params.new_data_exponents.empty() || !(params.local_map_voxel >= 0)) {
    return absl::InvalidArgumentError("sessions: bad parameters");
  }
  for (const double e : params.new_data_exponents) {
    HypothesisTrackerParams t = params.tracker;
    t.new_data_exponent = e;
    if (absl::Status s = HypothesisTracker::Validate(t); !s.ok()) return s;
  }
  auto options = MakePresetForMap(params.preset, *run.map, params.overrides);
  if (!options.ok()) return options.status();
  options->hypotheses.min_confidence = 0.0;  // the tracker sees every distinct hypothesis
  options->hypotheses.max_hypotheses = 64;
  const int n = params.max_scans > 0
                    ? std::min<int>(params.max_scans, static_cast<int>(run.scans.size()))
                    : static_cast<int>(run.scans.size());
  std::vector<int> ks;
  for (int k = params.k_step; k <= n; k += params.k_step) ks.push_back(k);
  if (ks.empty()) ks.push_back(n);
  std::vector<CloudPtr> local;
  for (const int k : ks) {
    auto l = AccumulateLocalMap(run, k, params.local_map_voxel);
    if (!l.ok()) return l.status();
    local.push_back(*l);
  }
  auto index = MapIndex::Build(*run.map, *options);
  if (!index.ok()) return index.status();

  SessionReport report;
  report.scene = run.scene;
  report.new_data_exponents = params.new_data_exponents;
  const auto judge = [&](const Eigen::Isometry3d& T_map_odom, double probability) {
    ShownAnswer a;
    a.probability = probability;
    a.right = IsSuccess(ComputePoseError(T_map_odom, run.T_map_odom), params.max_translation_error,
                        params.max_rotation_error);
    return a;
  };
  for (int s = 0; s < params.sessions; ++s) {
    // The robot's odometry frame as the server sees it: unknown, fixed for the session.
    const Eigen::Isometry3d T_sub_odom =
        TrialPerturbation(SplitMix64(params.seed * 7919ULL + static_cast<std::uint64_t>(s)),
                          params.perturbation_translation, params.perturbation_max_tilt);
    std::vector<HypothesisTracker> trackers;
    for (const double e : params.new_data_exponents) {
      HypothesisTrackerParams t = params.tracker;
      t.new_data_exponent = e;
      trackers.emplace_back(t);
    }
    SessionOutcome outcome;
    outcome.session = s;
    for (std::size_t i = 0; i < ks.size(); ++i) {
      SessionStep step;
      step.k = ks[i];
      const CloudPtr sub = TransformCloud(*local[i], T_sub_odom);
      step.submap_points = sub->size();
      const auto t0 = std::chrono::steady_clock::now();
      auto result = Align(*index, *sub, *options);
      step.align_ms =
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      std::vector<Hypothesis> in_odom;  // T_map_odom = T_map_sub * T_sub_odom
      if (result.ok()) {
        for (Hypothesis h : result->hypotheses) {
          h.T_map_submap = h.T_map_submap * T_sub_odom;
          in_odom.push_back(h);
        }
      }
      if (!in_odom.empty()) step.single = judge(in_odom[0].T_map_submap, in_odom[0].confidence);
      for (auto& tracker : trackers) {
        // The sub-map only grows here: what is new is what the previous one lacked.
        const double prev = i == 0 ? 0.0 : static_cast<double>(local[i - 1]->size());
        tracker.Update(in_odom, 1.0 - prev / std::max<double>(1.0, step.submap_points));
        const auto belief = tracker.Belief();
        step.tracked.push_back(belief.empty() ? ShownAnswer{}
                                              : judge(belief[0].T_map_odom, belief[0].probability));
      }
      outcome.steps.push_back(step);
    }
    if (params.progress) {
      params.progress(absl::StrFormat("sessions: %s session %d of %d, %zu alignments", run.scene,
                                      s + 1, params.sessions, ks.size()));
    }
    report.sessions.push_back(std::move(outcome));
  }
  return report;
}

}  // namespace mapalign
