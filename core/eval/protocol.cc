// The paper's evaluation protocol (Gawel et al., Sec. V-B, Tables II and III, Fig. 5).
#include "core/eval/protocol.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/cloud/filters.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/map_index.h"
#include "core/sim/scene.h"

namespace mapalign {
namespace {

std::uint64_t Mix(std::uint64_t x) { return SplitMix64(x); }

// A uniform number in [0, 1) from a key.
double Unit(std::uint64_t key) { return static_cast<double>(Mix(key) >> 11) * 0x1.0p-53; }

}  // namespace

// RandomTransform's (uniform rotation) at max_tilt >= pi; else a uniform yaw, then a tilt of up
// to max_tilt about a random horizontal axis, and the same translation.
std::uint64_t TrialKey(std::uint64_t seed, int k, int trial) {
  return Mix(seed * 1000003ULL + static_cast<std::uint64_t>(k) * 1009ULL +
             static_cast<std::uint64_t>(trial));
}

Eigen::Isometry3d TrialPerturbation(std::uint64_t key, double max_translation, double max_tilt) {
  Eigen::Isometry3d T = RandomTransform(key, max_translation);
  if (max_tilt >= M_PI) return T;
  const double yaw = 2.0 * M_PI * Unit(key ^ 0x796177ULL);
  const double phi = 2.0 * M_PI * Unit(key ^ 0x61786973ULL);
  const double tilt = max_tilt * Unit(key ^ 0x74696c74ULL);
  T.linear() = (Eigen::AngleAxisd(tilt, Eigen::Vector3d(std::cos(phi), std::sin(phi), 0.0)) *
                Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()))
                   .toRotationMatrix();
  return T;
}

namespace {

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct CropBox {
  Eigen::Vector2d lo, hi;
  bool full = false;
  std::string Key() const {
    return full ? "full" : absl::StrFormat("%.3f,%.3f,%.3f,%.3f", lo.x(), lo.y(), hi.x(), hi.y());
  }
};

CropBox FootprintBox(const Cloud& local, const Eigen::Isometry3d& T_map_odom, double margin,
                     double snap) {
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector2d hi = -lo;
  for (const auto& p : local) {
    const Eigen::Vector3d q = T_map_odom * p.getVector3fMap().cast<double>();
    lo = lo.cwiseMin(q.head<2>());
    hi = hi.cwiseMax(q.head<2>());
  }
  CropBox box;
  box.lo = lo - Eigen::Vector2d::Constant(margin);
  box.hi = hi + Eigen::Vector2d::Constant(margin);
  if (snap > 0) {
    box.lo = (box.lo / snap).array().floor() * snap;
    box.hi = (box.hi / snap).array().ceil() * snap;
  }
  return box;
}

CloudPtr Crop(const Cloud& map, CropBox* box) {
  auto out = std::make_shared<Cloud>();
  for (const auto& p : map) {
    if (p.x >= box->lo.x() && p.x <= box->hi.x() && p.y >= box->lo.y() && p.y <= box->hi.y()) {
      out->push_back(p);
    }
  }
  out->width = out->size();
  out->height = 1;
  box->full = out->size() == map.size();
  return out;
}

// Runs fn(i) for i in [0, n) on `jobs` threads.
void ParallelFor(int n, int jobs, const std::function<void(int)>& fn) {
  jobs = std::max(1, std::min(jobs, n));
  if (jobs == 1) {
    for (int i = 0; i < n; ++i) fn(i);
    return;
  }
  std::atomic<int> next{0};
  std::vector<std::thread> pool;
  for (int j = 0; j < jobs; ++j) {
    pool.emplace_back([&] {
      for (int i = next++; i < n; i = next++) fn(i);
    });
  }
  for (auto& t : pool) t.join();
}

void AddScaled(StageTimings& acc, const StageTimings& t, double s) {
  acc.preprocessing += s * t.preprocessing;
  acc.keypoints += s * t.keypoints;
  acc.descriptors += s * t.descriptors;
  acc.matching += s * t.matching;
  acc.estimation += s * t.estimation;
  acc.refinement += s * t.refinement;
  acc.total += s * t.total;
}

// RunEvaluation's refusals of its inputs (protocol.h), before any work.
absl::Status ValidateEvaluation(const EvalRun& run, const EvalParams& params) {
  if (run.map == nullptr || run.map->empty()) return absl::InvalidArgumentError("eval: empty map");
  if (run.scans.empty() || run.scans.size() != run.T_odom_scan.size()) {
    return absl::InvalidArgumentError("eval: scans and poses differ in number (or none)");
  }
  if (params.trials < 1 || params.k_step < 1 || params.max_scans < 0 || params.setups.empty() ||
      !(params.reliable_fraction > 0 && params.reliable_fraction <= 1) || params.crop_margin < 0 ||
      params.local_map_voxel < 0 || params.crop_snap < 0) {
    return absl::InvalidArgumentError("eval: bad parameters");
  }
  return absl::OkStatus();
}

// The tuning of one configuration: its preset at the run's voxel, with the evaluation's
// hypothesis selection and the configuration's estimator and grid mode.
absl::StatusOr<AlignParams> ConfigParams(const EvalConfig& config, const PresetOverrides& overrides,
                                         const EvalParams& params) {
  auto o = MakePreset(config.preset, overrides);
  if (!o.ok()) return o.status();
  o->threads = 0;
  o->hypotheses.min_confidence = params.min_confidence;
  if (params.refine_candidates > 0) o->crossview.refine_candidates = params.refine_candidates;
  if (params.max_hypotheses > 0) o->hypotheses.max_hypotheses = params.max_hypotheses;
  if (params.all_candidates) {
    o->crossview.refine_candidates = o->crossview.prescore_candidates;
    o->crossview.wide_candidates = o->crossview.prescore_candidates;
    o->hypotheses.max_hypotheses = 64;
  }
  if (config.estimator) {
    o->estimator = *config.estimator;
  } else if (params.estimator) {
    o->estimator = *params.estimator;
  }
  if (config.crossview) o->crossview.mode = *config.crossview;
  return o;
}

// What trial `key` of `config` at k scans knows: the true gravity in the sub-map frame tilted by
// gravity_tilt_error about a random horizontal axis, and a prior prior_error off the robot's last
// position in a random direction (each when the configuration asks for it).
AlignRequest TrialRequest(const EvalConfig& config, const EvalRun& run, const EvalParams& params,
                          int k, std::uint64_t key, const Eigen::Isometry3d& T_map_sub_true) {
  AlignRequest request;
  if (config.gravity) {
    const Eigen::Vector3d g = T_map_sub_true.linear().transpose() * -Eigen::Vector3d::UnitZ();
    const double phi = 2.0 * M_PI * static_cast<double>(Mix(key ^ 0x67726176ULL) >> 11) * 0x1.0p-53;
    const Eigen::Vector3d axis_map(std::cos(phi), std::sin(phi), 0.0);
    const Eigen::Vector3d axis = T_map_sub_true.linear().transpose() * axis_map;
    request.submap_gravity = Eigen::AngleAxisd(params.gravity_tilt_error, axis) * g;
  }
  if (config.prior) {
    const Eigen::Vector3d robot =
        run.T_map_odom * run.T_odom_scan[static_cast<std::size_t>(k) - 1].translation();
    const double phi = 2.0 * M_PI * static_cast<double>(Mix(key ^ 0x7072696fULL) >> 11) * 0x1.0p-53;
    PositionPrior prior;
    prior.position =
        robot + params.prior_error * Eigen::Vector3d(std::cos(phi), std::sin(phi), 0.0);
    prior.radius = params.prior_radius;
    request.prior = prior;
  }
  return request;
}

// One hypothesis against the truth: its evidence, error, success and (with a covariance) NEES.
HypothesisOutcome OutcomeOf(const Hypothesis& h, const Eigen::Isometry3d& T_map_sub_true,
                            const EvalParams& params) {
  HypothesisOutcome ho;
  ho.confidence = h.confidence;
  ho.fitness = h.fitness;
  ho.structure = h.structure;
  ho.agreement = h.agreement;
  ho.grid_score = h.grid_score;
  ho.plane_fitness = h.plane_fitness;
  ho.above_top = h.above_top;
  ho.above_top_support = h.above_top_support;
  ho.rmse = h.rmse;
  ho.from_grid = h.from_grid;
  ho.inliers = h.inliers;
  ho.error = ComputePoseError(h.T_map_submap, T_map_sub_true);
  if (h.has_covariance) {
    Eigen::Matrix<double, 6, 1> e;
    e.head<3>() = h.T_map_submap.translation() - T_map_sub_true.translation();
    const Eigen::AngleAxisd d(h.T_map_submap.linear() * T_map_sub_true.linear().transpose());
    e.tail<3>() = d.angle() * d.axis();
    ho.nees = e.dot(h.covariance.ldlt().solve(e));
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> position(
        h.covariance.topLeftCorner<3, 3>());
    ho.position_sd_max = std::sqrt(std::max(0.0, position.eigenvalues().maxCoeff()));
    ho.position_sd_min = std::sqrt(std::max(0.0, position.eigenvalues().minCoeff()));
  }
  ho.success = IsSuccess(ho.error, params.max_translation_error, params.max_rotation_error);
  return ho;
}

// The result of one trial into `o`: timings, diagnostics, the best hypothesis and every one.
void RecordResult(const AlignResult& result, const Eigen::Isometry3d& T_map_sub_true,
                  const EvalParams& params, TrialOutcome* o) {
  o->timings_ms = result.timings_ms;
  o->correspondences = result.diagnostics.correspondences;
  o->overlap_distance = result.diagnostics.overlap_distance;
  o->least_above_top = result.diagnostics.least_above_top;
  o->clique_size = result.diagnostics.clique.max_clique;
  if (result.hypotheses.empty()) return;
  o->answered = true;
  o->confidence = result.hypotheses.front().confidence;
  o->inliers = result.hypotheses.front().inliers;
  o->fitness = result.hypotheses.front().fitness;
  o->error = ComputePoseError(result.hypotheses.front().T_map_submap, T_map_sub_true);
  o->success = IsSuccess(o->error, params.max_translation_error, params.max_rotation_error);
  for (const Hypothesis& h : result.hypotheses) {
    o->hypotheses.push_back(OutcomeOf(h, T_map_sub_true, params));
  }
}

// The summary of one configuration and set-up over its trials.
ConfigSummary Summarise(const std::string& preset, EvalSetup setup, const std::vector<int>& ks,
                        const std::vector<TrialOutcome>& outcomes, double reliable_fraction,
                        double index_build_ms) {
  ConfigSummary s;
  s.preset = preset;
  s.setup = setup;
  s.ks = ks;
  for (const int k : ks) {
    int ok = 0, all = 0;
    for (const auto& o : outcomes) {
      if (o.k != k) continue;
      ++all;
      ok += o.success ? 1 : 0;
    }
    s.success_rate.push_back(all > 0 ? static_cast<double>(ok) / all : 0.0);
  }
  const MinScans m = ComputeMinScans(outcomes, reliable_fraction);
  s.min_scans = m.first;
  s.reliable_from = m.stable;
  std::vector<TrialOutcome> timed;
  for (const auto& o : outcomes) {
    if (o.timings_ms.total > 0) timed.push_back(o);
  }
  s.timings = ComputeTimingStats(timed);
  s.index_build_ms = index_build_ms;
  return s;
}

// Map indices per crop, shared by consecutive configurations with the same feature parameters
// (and grid); for the basic set-up only its latest crop is kept besides the full map and the
// final crop.
class IndexCache {
 public:
  using Entry = std::shared_ptr<const absl::StatusOr<MapIndex>>;

  IndexCache(CloudPtr map, std::string final_key)
      : map_(std::move(map)), final_key_(std::move(final_key)) {}

  // Starts a configuration: forgets every index when its feature parameters (or grid) differ from
  // the previous configuration's.
  void Use(const AlignParams& params) {
    // An index holds the cross-view grid only when built with the search on.
    const std::string key = FeatureParamsKey(params.features) +
                            (params.crossview.mode == CrossViewMode::kOff ? "" : "+grid");
    if (key != features_) {
      entries_.clear();
      features_ = key;
    }
  }

  // The index of `setup` over `box` (complex: the full map) and its map's point count; built with
  // `params` when missing, its time added to *build_ms [ms] and counted in *builds.
  std::pair<Entry, std::size_t> Get(EvalSetup setup, CropBox box, const AlignParams& params,
                                    double* build_ms, int* builds) {
    CloudPtr cropped = map_;
    if (setup == EvalSetup::kComplex) {
      box.full = true;
    } else {
      cropped = Crop(*map_, &box);
    }
    const std::string key = box.Key();
    auto it = entries_.find(key);
    if (it == entries_.end()) {
      if (setup == EvalSetup::kBasic) {
        for (auto c = entries_.begin(); c != entries_.end();) {
          c = c->first != "full" && c->first != final_key_ ? entries_.erase(c) : std::next(c);
        }
      }
      const auto t0 = std::chrono::steady_clock::now();
      auto built = std::make_shared<const absl::StatusOr<MapIndex>>(
          cropped->empty() ? absl::StatusOr<MapIndex>(absl::InvalidArgumentError("empty crop"))
                           : MapIndex::Build(*cropped, params));
      *build_ms += 1000.0 * Seconds(t0);
      ++*builds;
      it = entries_.emplace(key, built).first;
    }
    return {it->second, cropped->size()};
  }

 private:
  CloudPtr map_;
  std::string final_key_;
  std::string features_;
  std::map<std::string, Entry> entries_;
};

// Trial o->trial of `config` at o->k scans: the local map `local` under the trial's perturbation,
// registered into `index` (nullptr: there is none, a failed trial) and compared with the truth.
void RunTrial(const EvalRun& run, const EvalParams& params, const EvalConfig& config,
              const AlignParams& align, const MapIndex* index, const Cloud& local,
              TrialOutcome* o) {
  o->error.translation = o->error.rotation = std::numeric_limits<double>::infinity();
  if (index == nullptr) return;
  const std::uint64_t key = TrialKey(params.seed, o->k, o->trial);
  const Eigen::Isometry3d T_sub_odom =
      TrialPerturbation(key, params.perturbation_translation, params.perturbation_max_tilt);
  const Eigen::Isometry3d T_map_sub_true = run.T_map_odom * T_sub_odom.inverse();
  const CloudPtr sub = TransformCloud(local, T_sub_odom);
  const AlignRequest request = TrialRequest(config, run, params, o->k, key, T_map_sub_true);
  auto result = Align(*index, *sub, align, request);
  if (!result.ok()) return;  // a degenerate sub-map is a failed trial, not a failed run
  RecordResult(*result, T_map_sub_true, params, o);
}

// The evaluation's overrides with the working voxel set: the given one, or chosen from the map.
absl::StatusOr<PresetOverrides> WorkingOverrides(const EvalRun& run, const EvalParams& params) {
  PresetOverrides overrides = params.overrides;
  if (overrides.voxel_size == 0.0) {
    auto v = ChooseVoxelSize(*run.map);
    if (!v.ok()) return v.status();
    overrides.voxel_size = *v;
  }
  return overrides;
}

// The configurations named by `presets`, each checked to make a preset under `overrides`.
absl::StatusOr<std::vector<EvalConfig>> ParseConfigs(const std::vector<std::string>& presets,
                                                     const PresetOverrides& overrides) {
  std::vector<EvalConfig> configs;
  for (const auto& name : presets) {
    auto c = ParseEvalConfig(name);
    if (!c.ok()) return c.status();
    if (auto o = MakePreset(c->preset, overrides); !o.ok()) return o.status();
    configs.push_back(*c);
  }
  return configs;
}

// The scan counts evaluated: 1, 1 + k_step, ... and always n itself last.
std::vector<int> EvaluatedKs(int n, int k_step) {
  std::vector<int> ks;
  for (int k = 1; k <= n; k += k_step) ks.push_back(k);
  if (ks.back() != n) ks.push_back(n);
  return ks;
}

// The local map at each evaluated k and its crop box in the map, shared by every configuration.
struct LocalMaps {
  std::map<int, CloudPtr> cloud;
  std::map<int, CropBox> footprint;
};

// Accumulates the local map of every k in `ks` and its footprint box.
absl::StatusOr<LocalMaps> BuildLocalMaps(const EvalRun& run, const EvalParams& params,
                                         const std::vector<int>& ks) {
  LocalMaps maps;
  for (const int k : ks) {
    auto l = AccumulateLocalMap(run, k, params.local_map_voxel);
    if (!l.ok()) return l.status();
    maps.cloud[k] = *l;
    maps.footprint[k] = FootprintBox(**l, run.T_map_odom, params.crop_margin, params.crop_snap);
  }
  return maps;
}

// The key of the final local map's crop of `map` (the intermediate set-up's), which the index
// cache keeps.
std::string FinalCropKey(const Cloud& map, CropBox final_box) {
  Crop(map, &final_box);
  return final_box.Key();
}

// The threads the trials run on: params.jobs, or one per hardware thread.
int TrialJobs(const EvalParams& params) {
  return params.jobs > 0 ? params.jobs
                         : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
}

// Tells params.progress, if set, that `done` of `total` steps are finished, the last as `line`.
void Say(const EvalParams& params, std::size_t done, std::size_t total, const std::string& line) {
  if (params.progress) params.progress({done, total, line});
}

// What every configuration's trials share: the inputs, the local maps, the last k and the thread
// count, and how many configurations and steps there are (for the progress reports).
struct EvalContext {
  const EvalRun& run;
  const EvalParams& params;
  const LocalMaps& local;
  int n;
  int jobs;
  std::size_t configs;
  std::size_t steps;        ///< (configuration, set-up, k) triples in all
  std::size_t* steps_done;  ///< finished so far
};

// The trials of configuration `pi` in `setup` at k scans on context.jobs threads, against
// `index` (its map of `map_points` points); says one progress line.
std::vector<TrialOutcome> RunTrialsAtK(const EvalContext& context, std::size_t pi,
                                       const EvalConfig& config, const AlignParams& align_options,
                                       EvalSetup setup, int k, const IndexCache::Entry& index,
                                       std::size_t map_points) {
  const EvalParams& params = context.params;
  const std::string& preset = config.name;
  const CloudPtr& lm = context.local.cloud.at(k);
  std::vector<TrialOutcome> outcomes(params.trials);
  const auto t0 = std::chrono::steady_clock::now();
  ParallelFor(params.trials, context.jobs, [&](int trial) {
    TrialOutcome& o = outcomes[trial];
    o.preset = preset;
    o.setup = setup;
    o.k = k;
    o.trial = trial;
    o.map_points = map_points;
    o.local_points = lm->size();
    RunTrial(context.run, params, config, align_options, index->ok() ? &**index : nullptr, *lm, &o);
  });
  int ok = 0;
  for (const auto& o : outcomes) ok += o.success ? 1 : 0;
  Say(params, ++*context.steps_done, context.steps,
      absl::StrFormat("[%zu/%zu] %-12s %-12s k=%3d  %2d/%d ok  map %zu pts%s  %.1f s", pi + 1,
                      context.configs, preset, EvalSetupName(setup), k, ok, params.trials,
                      map_points, index->ok() ? "" : " (no index)", Seconds(t0)));
  return outcomes;
}

// Configuration `pi` in every set-up at every k: its outcomes and one summary per set-up appended
// to *report, its index builds counted there.
absl::Status EvaluateConfig(const EvalContext& context, std::size_t pi, const EvalConfig& config,
                            const PresetOverrides& overrides, IndexCache* cache,
                            EvalReport* report) {
  const EvalParams& params = context.params;
  auto build_options = ConfigParams(config, overrides, params);
  if (!build_options.ok()) return build_options.status();
  AlignParams align_options = *build_options;
  align_options.threads = 1;  // trials run in parallel instead
  cache->Use(*build_options);
  std::map<EvalSetup, double> build_ms;
  for (const EvalSetup setup : params.setups) {
    std::vector<TrialOutcome> config_outcomes;
    for (const int k : report->ks) {
      const CropBox box = setup == EvalSetup::kBasic ? context.local.footprint.at(k)
                                                     : context.local.footprint.at(context.n);
      const auto [index, map_points] =
          cache->Get(setup, box, *build_options, &build_ms[setup], &report->index_builds);
      const std::vector<TrialOutcome> outcomes =
          RunTrialsAtK(context, pi, config, align_options, setup, k, index, map_points);
      config_outcomes.insert(config_outcomes.end(), outcomes.begin(), outcomes.end());
    }
    const ConfigSummary s = Summarise(config.name, setup, report->ks, config_outcomes,
                                      params.reliable_fraction, build_ms[setup]);
    report->summaries.push_back(s);
    report->outcomes.insert(report->outcomes.end(), config_outcomes.begin(), config_outcomes.end());
  }
  return absl::OkStatus();
}

}  // namespace

const char* EvalSetupName(EvalSetup setup) {
  switch (setup) {
    case EvalSetup::kBasic:
      return "basic";
    case EvalSetup::kIntermediate:
      return "intermediate";
    case EvalSetup::kComplex:
      return "complex";
  }
  return "unknown";
}

absl::StatusOr<EvalSetup> ParseEvalSetup(const std::string& name) {
  for (const EvalSetup s : {EvalSetup::kBasic, EvalSetup::kIntermediate, EvalSetup::kComplex}) {
    if (name == EvalSetupName(s)) return s;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown set-up '", name, "' (basic, intermediate, complex)"));
}

absl::StatusOr<EvalConfig> ParseEvalConfig(const std::string& name) {
  EvalConfig c;
  c.name = name;
  std::string spec = name;
  if (spec == "clique" || spec == "gravity") spec = "default+" + spec;
  std::vector<std::string> parts = absl::StrSplit(spec, '+');
  c.preset = parts[0];
  bool known = false;
  for (const auto& p : PresetNames()) known = known || p == c.preset;
  if (!known) return absl::InvalidArgumentError(absl::StrCat("unknown preset '", c.preset, "'"));
  for (std::size_t i = 1; i < parts.size(); ++i) {
    if (parts[i] == "gravity") {
      c.gravity = true;
    } else if (parts[i] == "prior") {
      c.prior = true;
    } else if (parts[i] == "grid") {
      c.crossview = CrossViewMode::kOnly;
    } else if (parts[i] == "nogrid") {
      c.crossview = CrossViewMode::kOff;
    } else if (auto e = ParseEstimatorKind(parts[i]); e.ok()) {
      c.estimator = *e;
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat("configuration '", name, "': unknown modifier '", parts[i],
                       "' (ransac, fgr, clique, gravity, prior, grid, nogrid)"));
    }
  }
  return c;
}

std::vector<ReliabilityBin> ComputeReliability(const std::vector<TrialOutcome>& outcomes,
                                               int bins) {
  bins = std::max(1, bins);
  std::vector<ReliabilityBin> out(bins);
  for (int b = 0; b < bins; ++b) {
    out[b].lo = static_cast<double>(b) / bins;
    out[b].hi = static_cast<double>(b + 1) / bins;
  }
  for (const auto& o : outcomes) {
    if (!o.answered) continue;
    const int b = std::clamp(static_cast<int>(std::floor(o.confidence * bins)), 0, bins - 1);
    ++out[b].count;
    out[b].correct += o.success ? 1 : 0;
  }
  return out;
}

std::vector<AcceptanceRow> ComputeAcceptance(const std::vector<TrialOutcome>& outcomes,
                                             const std::vector<double>& thresholds) {
  int correct_total = 0;
  for (const auto& o : outcomes) correct_total += o.success ? 1 : 0;
  std::vector<AcceptanceRow> rows;
  for (const double t : thresholds) {
    AcceptanceRow r;
    r.threshold = t;
    r.correct_total = correct_total;
    for (const auto& o : outcomes) {
      if (!o.answered || o.confidence < t) continue;
      ++r.accepted;
      r.wrong += o.success ? 0 : 1;
    }
    rows.push_back(r);
  }
  return rows;
}

std::optional<double> PickAcceptanceThreshold(const std::vector<AcceptanceRow>& rows,
                                              double max_wrong_share) {
  for (const auto& r : rows) {
    if (r.accepted > 0 && r.wrong <= max_wrong_share * r.accepted) return r.threshold;
  }
  return std::nullopt;
}

MinScans ComputeMinScans(const std::vector<TrialOutcome>& outcomes, double reliable_fraction) {
  std::map<int, std::pair<int, int>> per_k;  // k -> (successes, trials)
  for (const auto& o : outcomes) {
    auto& c = per_k[o.k];
    c.first += o.success ? 1 : 0;
    c.second += 1;
  }
  MinScans m;
  for (const auto& [k, c] : per_k) {
    // A small tolerance so that 9 of 10 counts as 90 % despite rounding.
    const bool reliable = c.second > 0 && c.first >= reliable_fraction * c.second - 1e-9;
    if (reliable) {
      if (!m.first) m.first = k;
      if (!m.stable) m.stable = k;
    } else {
      m.stable.reset();
    }
  }
  return m;
}

TimingStats ComputeTimingStats(const std::vector<TrialOutcome>& outcomes) {
  TimingStats s;
  s.samples = static_cast<int>(outcomes.size());
  if (outcomes.empty()) return s;
  const double w = 1.0 / outcomes.size();
  for (const auto& o : outcomes) AddScaled(s.mean, o.timings_ms, w);
  const auto var = [&](double StageTimings::*f) {
    double acc = 0;
    for (const auto& o : outcomes) acc += std::pow(o.timings_ms.*f - s.mean.*f, 2);
    return std::sqrt(acc * w);
  };
  s.stddev.preprocessing = var(&StageTimings::preprocessing);
  s.stddev.keypoints = var(&StageTimings::keypoints);
  s.stddev.descriptors = var(&StageTimings::descriptors);
  s.stddev.matching = var(&StageTimings::matching);
  s.stddev.estimation = var(&StageTimings::estimation);
  s.stddev.refinement = var(&StageTimings::refinement);
  s.stddev.total = var(&StageTimings::total);
  return s;
}

absl::StatusOr<CloudPtr> AccumulateLocalMap(const EvalRun& run, int k, double voxel) {
  if (k < 1 || k > static_cast<int>(run.scans.size()) ||
      run.scans.size() != run.T_odom_scan.size()) {
    return absl::InvalidArgumentError(absl::StrCat("local map: bad k ", k));
  }
  auto local = std::make_shared<Cloud>();
  for (int i = 0; i < k; ++i) {
    if (run.scans[i] == nullptr) return absl::InvalidArgumentError("local map: missing scan");
    *local += *TransformCloud(*run.scans[i], run.T_odom_scan[i]);
  }
  if (local->empty()) return absl::InvalidArgumentError("local map: no points");
  if (voxel > 0) return VoxelDownsample(*local, voxel);
  return local;
}

absl::StatusOr<EvalReport> RunEvaluation(const EvalRun& run, const EvalParams& params) {
  const auto t_start = std::chrono::steady_clock::now();
  if (absl::Status s = ValidateEvaluation(run, params); !s.ok()) return s;
  const std::vector<std::string> presets = params.presets.empty() ? PresetNames() : params.presets;
  // One working voxel for every configuration and crop: the override, or chosen from the full map.
  auto overrides = WorkingOverrides(run, params);
  if (!overrides.ok()) return overrides.status();
  auto configs = ParseConfigs(presets, *overrides);
  if (!configs.ok()) return configs.status();
  if (!(params.gravity_tilt_error >= 0) || !(params.gravity_tilt_error < M_PI / 2) ||
      !(params.prior_error >= 0) || !std::isfinite(params.prior_error) ||
      !(params.prior_radius > 0) || !std::isfinite(params.prior_radius)) {
    return absl::InvalidArgumentError("eval: bad gravity tilt or prior parameters");
  }
  const int n = params.max_scans > 0
                    ? std::min<int>(params.max_scans, static_cast<int>(run.scans.size()))
                    : static_cast<int>(run.scans.size());
  EvalReport report;
  report.voxel_size = overrides->voxel_size;
  report.ks = EvaluatedKs(n, params.k_step);
  auto local = BuildLocalMaps(run, params, report.ks);
  if (!local.ok()) return local.status();
  const std::size_t steps = presets.size() * params.setups.size() * report.ks.size();
  std::size_t steps_done = 0;
  Say(params, 0, steps,
      absl::StrFormat(
          "eval: %zu presets x %zu set-ups x %zu k x %d trials; local map %zu -> %zu points",
          presets.size(), params.setups.size(), report.ks.size(), params.trials,
          local->cloud.at(report.ks.front())->size(), local->cloud.at(n)->size()));
  const EvalContext context{run,   params,     *local, n, TrialJobs(params), presets.size(),
                            steps, &steps_done};
  IndexCache cache(run.map, FinalCropKey(*run.map, local->footprint.at(n)));
  for (std::size_t pi = 0; pi < presets.size(); ++pi) {
    if (absl::Status s = EvaluateConfig(context, pi, (*configs)[pi], *overrides, &cache, &report);
        !s.ok()) {
      return s;
    }
  }
  report.reliability = ComputeReliability(report.outcomes);
  std::vector<double> thresholds;
  for (int i = 1; i <= 19; ++i) thresholds.push_back(0.05 * i);
  report.acceptance = ComputeAcceptance(report.outcomes, thresholds);
  report.wall_seconds = Seconds(t_start);
  return report;
}

}  // namespace mapalign
