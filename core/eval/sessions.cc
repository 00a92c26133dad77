#include "core/eval/sessions.h"

#include <chrono>

#include "absl/strings/str_format.h"
#include "core/eval/metrics.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/map_index.h"
#include "core/sim/scene.h"
#include "core/util/hash.h"

namespace mapalign {
namespace {

// RunSessions' refusals of its inputs (sessions.h), before any work.
absl::Status ValidateSessions(const EvalRun& run, const SessionParams& params) {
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
  return absl::OkStatus();
}

// The preset for the run's map, listing every distinct hypothesis for the trackers to see.
absl::StatusOr<AlignParams> SessionAlignParams(const EvalRun& run, const SessionParams& params) {
  auto options = MakePresetForMap(params.preset, *run.map, params.overrides);
  if (!options.ok()) return options.status();
  options->hypotheses.min_confidence = 0.0;  // the tracker sees every distinct hypothesis
  options->hypotheses.max_hypotheses = 64;
  return options;
}

// The scan counts aligned: k_step, 2 k_step, ... up to N (N alone when k_step exceeds it).
std::vector<int> SessionKs(const EvalRun& run, const SessionParams& params) {
  const int n = params.max_scans > 0
                    ? std::min<int>(params.max_scans, static_cast<int>(run.scans.size()))
                    : static_cast<int>(run.scans.size());
  std::vector<int> ks;
  for (int k = params.k_step; k <= n; k += params.k_step) ks.push_back(k);
  if (ks.empty()) ks.push_back(n);
  return ks;
}

// The local map after each of `ks` scans.
absl::StatusOr<std::vector<CloudPtr>> LocalMapsAt(const EvalRun& run, const std::vector<int>& ks,
                                                  double voxel) {
  std::vector<CloudPtr> local;
  for (const int k : ks) {
    auto l = AccumulateLocalMap(run, k, voxel);
    if (!l.ok()) return l.status();
    local.push_back(*l);
  }
  return local;
}

// What every session replays: the inputs, the map's index, the alignment settings and the local
// map at each aligned scan count.
struct SessionContext {
  const EvalRun& run;
  const SessionParams& params;
  const MapIndex& index;
  const AlignParams& options;
  const std::vector<int>& ks;
  const std::vector<CloudPtr>& local;
};

// The answer T_map_odom shown with `probability`, judged against the run's true T_map_odom.
ShownAnswer Judge(const SessionContext& c, const Eigen::Isometry3d& T_map_odom,
                  double probability) {
  ShownAnswer a;
  a.probability = probability;
  a.right = IsSuccess(ComputePoseError(T_map_odom, c.run.T_map_odom),
                      c.params.max_translation_error, c.params.max_rotation_error);
  return a;
}

// One tracker per new_data_exponents entry, in that order.
std::vector<HypothesisTracker> MakeTrackers(const SessionParams& params) {
  std::vector<HypothesisTracker> trackers;
  for (const double e : params.new_data_exponents) {
    HypothesisTrackerParams t = params.tracker;
    t.new_data_exponent = e;
    trackers.emplace_back(t);
  }
  return trackers;
}

// The alignment's hypotheses with T_map_submap turned into T_map_odom = T_map_sub * T_sub_odom;
// none when the alignment failed.
std::vector<Hypothesis> HypothesesInOdom(const absl::StatusOr<AlignResult>& result,
                                         const Eigen::Isometry3d& T_sub_odom) {
  std::vector<Hypothesis> in_odom;
  if (result.ok()) {
    for (Hypothesis h : result->hypotheses) {
      h.T_map_submap = h.T_map_submap * T_sub_odom;
      in_odom.push_back(h);
    }
  }
  return in_odom;
}

// Step i of a session under T_sub_odom: the local map of ks[i] scans aligned, its best answer
// judged alone and after folding it into each of *trackers.
SessionStep RunStep(const SessionContext& c, std::size_t i, const Eigen::Isometry3d& T_sub_odom,
                    std::vector<HypothesisTracker>* trackers) {
  SessionStep step;
  step.k = c.ks[i];
  const CloudPtr sub = TransformCloud(*c.local[i], T_sub_odom);
  step.submap_points = sub->size();
  const auto t0 = std::chrono::steady_clock::now();
  auto result = Align(c.index, *sub, c.options);
  step.align_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  const std::vector<Hypothesis> in_odom = HypothesesInOdom(result, T_sub_odom);
  for (const Hypothesis& h : in_odom) {
    const PoseError e = ComputePoseError(h.T_map_submap, c.run.T_map_odom);
    step.listed.push_back(
        {h.T_map_submap, h.confidence, e.translation, e.rotation,
         IsSuccess(e, c.params.max_translation_error, c.params.max_rotation_error)});
  }
  // The alignment alone shows its most probable hypothesis.
  if (!step.listed.empty()) step.single = {step.listed[0].probability, step.listed[0].right};
  // The sub-map only grows here: what is new is what the previous one lacked.
  const double prev = i == 0 ? 0.0 : static_cast<double>(c.local[i - 1]->size());
  step.new_share = 1.0 - prev / std::max<double>(1.0, step.submap_points);
  for (auto& tracker : *trackers) {
    tracker.Update(in_odom, step.new_share);
    const auto belief = tracker.Belief();
    step.tracked.push_back(belief.empty() ? ShownAnswer{}
                                          : Judge(c, belief[0].T_map_odom, belief[0].probability));
  }
  return step;
}

// Session s: every step under the session's own unknown T_sub_odom, with fresh trackers.
SessionOutcome RunSession(const SessionContext& c, int s) {
  // The robot's odometry frame as the server sees it: unknown, fixed for the session.
  const Eigen::Isometry3d T_sub_odom =
      TrialPerturbation(SplitMix64(c.params.seed * 7919ULL + static_cast<std::uint64_t>(s)),
                        c.params.perturbation_translation, c.params.perturbation_max_tilt);
  std::vector<HypothesisTracker> trackers = MakeTrackers(c.params);
  SessionOutcome outcome;
  outcome.session = s;
  for (std::size_t i = 0; i < c.ks.size(); ++i) {
    outcome.steps.push_back(RunStep(c, i, T_sub_odom, &trackers));
  }
  return outcome;
}

}  // namespace

absl::StatusOr<SessionReport> RunSessions(const EvalRun& run, const SessionParams& params) {
  if (absl::Status s = ValidateSessions(run, params); !s.ok()) return s;
  auto options = SessionAlignParams(run, params);
  if (!options.ok()) return options.status();
  const std::vector<int> ks = SessionKs(run, params);
  auto local = LocalMapsAt(run, ks, params.local_map_voxel);
  if (!local.ok()) return local.status();
  auto index = MapIndex::Build(*run.map, *options);
  if (!index.ok()) return index.status();

  SessionReport report;
  report.scene = run.scene;
  report.new_data_exponents = params.new_data_exponents;
  const SessionContext context{run, params, *index, *options, ks, *local};
  for (int s = 0; s < params.sessions; ++s) {
    SessionOutcome outcome = RunSession(context, s);
    if (params.progress) {
      params.progress({static_cast<std::size_t>(s) + 1, static_cast<std::size_t>(params.sessions),
                       absl::StrFormat("sessions: %s session %d of %d, %zu alignments", run.scene,
                                       s + 1, params.sessions, ks.size())});
    }
    report.sessions.push_back(std::move(outcome));
  }
  return report;
}

}  // namespace mapalign
