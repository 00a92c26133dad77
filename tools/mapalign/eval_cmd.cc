// mapalign eval: the paper's protocol (core/eval/protocol.h) on a run manifest; writes results.json
// and results.csv for scripts/plot_eval.py.
#include <pcl/console/print.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/cloud/io.h"
#include "core/eval/protocol.h"
#include "core/eval/sessions.h"
#include "core/pipeline/presets.h"
#include "core/util/file.h"
#include "tools/common/args.h"
#include "tools/common/eval_run.h"
#include "tools/common/progress.h"
#include "tools/common/result_json.h"
#include "tools/common/run_manifest.h"
#include "tools/mapalign/commands.h"

namespace mapalign::tools {
namespace {

constexpr double kDeg = M_PI / 180.0;

nlohmann::json Finite(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

nlohmann::json HypothesesToJson(const std::vector<HypothesisOutcome>& hs) {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& h : hs) {
    out.push_back({{"confidence", h.confidence},
                   {"fitness", h.fitness},
                   {"structure", h.structure},
                   {"agreement", h.agreement},
                   {"grid_score", h.grid_score},
                   {"plane_fitness", h.plane_fitness},
                   {"above_top", h.above_top},
                   {"above_top_support", h.above_top_support},
                   {"rmse", h.rmse},
                   {"from_grid", h.from_grid},
                   {"inliers", h.inliers},
                   {"nees", Finite(h.nees)},
                   {"position_sd_max", Finite(h.position_sd_max)},
                   {"position_sd_min", Finite(h.position_sd_min)},
                   {"e_t", Finite(h.error.translation)},
                   {"e_r_deg", Finite(h.error.rotation / kDeg)},
                   {"success", h.success}});
  }
  return out;
}

nlohmann::json OptionalInt(const std::optional<int>& v) {
  return v ? nlohmann::json(*v) : nlohmann::json();
}

absl::Status WriteText(const std::filesystem::path& path, const std::string& text) {
  return WriteFileAtomically(path.string(), text);
}

std::string ToCsv(const EvalReport& r, const std::string& scene) {
  std::string s =
      "scene,preset,setup,k,trial,answered,success,e_t,e_r_deg,confidence,map_points,local_points,"
      "t_preprocessing,t_keypoints,t_descriptors,t_matching,t_estimation,t_refinement,t_total\n";
  for (const auto& o : r.outcomes) {
    const auto num = [](double v) {
      return std::isfinite(v) ? absl::StrFormat("%.4f", v) : std::string();
    };
    const auto& t = o.timings_ms;
    absl::StrAppend(
        &s, scene, ",", o.preset, ",", EvalSetupName(o.setup), ",", o.k, ",", o.trial, ",",
        o.answered ? 1 : 0, ",", o.success ? 1 : 0, ",", num(o.error.translation), ",",
        num(o.error.rotation / kDeg), ",", absl::StrFormat("%.4f", o.confidence), ",", o.map_points,
        ",", o.local_points, ",",
        absl::StrFormat("%.2f,%.2f,%.2f,%.2f,%.2f,%.2f,%.2f\n", t.preprocessing, t.keypoints,
                        t.descriptors, t.matching, t.estimation, t.refinement, t.total));
  }
  return s;
}

}  // namespace

CommandSpec SubmapSpec() {
  return {
      "submap",
      "a run's first scans accumulated in the odometry frame (a robot's sub-map)",
      "Writes the sub-map a robot would send: the run's first K scans in the odometry frame,\n"
      "voxelised if M > 0; --truth-out writes its ground truth {\"T_map_submap\": [16 numbers,\n"
      "row-major]} (what mapalign-load --truth reads).",
      "mapalign submap --run runs/site-1/manifest.json --scans 20 --out sub.pcd --truth-out "
      "truth.json",
      {{"run", "MANIFEST", "the run's manifest.json (`mapalign simulate`) (required)"},
       {"out", "FILE", "the sub-map to write (.pcd) (required)"},
       {"scans", "K", "scans accumulated (default: all)"},
       {"voxel-size", "M", "voxel the sub-map is thinned to [m] (default 0: none)"},
       {"truth-out", "FILE", "also write the sub-map's ground truth (JSON)"}}};
}

int SubmapCommand(const Args& a) {
  if (!a.Has("run") || !a.Has("out")) {
    return ReportFailure(
        absl::InvalidArgumentError("submap: --run MANIFEST and --out FILE are required"));
  }
  namespace fs = std::filesystem;
  const fs::path manifest_path = *a.Get("run");
  auto manifest = ReadManifest(manifest_path.string());
  if (!manifest.ok()) return ReportFailure(manifest.status());
  auto scans = a.GetInt("scans", static_cast<long long>(manifest->scans.size()));
  auto voxel = a.GetDouble("voxel-size", 0.0);
  if (!scans.ok()) return ReportFailure(scans.status());
  if (!voxel.ok()) return ReportFailure(voxel.status());
  if (*scans < 1 || *scans > static_cast<long long>(manifest->scans.size()) || *voxel < 0) {
    return ReportFailure(absl::InvalidArgumentError(absl::StrCat(
        "submap: --scans must be 1..", manifest->scans.size(), ", --voxel-size >= 0")));
  }
  auto run = LoadEvalRun(*manifest, manifest_path.parent_path(), static_cast<int>(*scans));
  if (!run.ok()) return ReportFailure(run.status());
  auto local = AccumulateLocalMap(*run, static_cast<int>(*scans), *voxel);
  if (!local.ok()) return ReportFailure(local.status());
  if (absl::Status s = SavePcd(*a.Get("out"), **local); !s.ok()) return ReportFailure(s);
  if (auto truth = a.Get("truth-out")) {
    nlohmann::json t = nlohmann::json::array();
    const Eigen::Matrix4d T = run->T_map_odom.matrix();
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) t.push_back(T(r, c));
    }
    if (absl::Status s = WriteText(*truth, nlohmann::json{{"T_map_submap", t}}.dump() + "\n");
        !s.ok()) {
      return ReportFailure(s);
    }
  }
  std::printf("sub-map of %lld scans: %zu points -> %s\n", static_cast<long long>(*scans),
              (*local)->size(), a.Get("out")->c_str());
  return 0;
}

namespace {

// The replayed sessions as JSON: every step's hypotheses, its answer alone and as tracked.
nlohmann::json SessionsToJson(const SessionReport& report) {
  const auto shown = [](const ShownAnswer& s) {
    return nlohmann::json{{"probability", s.probability}, {"right", s.right}};
  };
  nlohmann::json list = nlohmann::json::array();
  for (const auto& s : report.sessions) {
    nlohmann::json steps = nlohmann::json::array();
    for (const auto& st : s.steps) {
      nlohmann::json tracked = nlohmann::json::array();
      for (const auto& t : st.tracked) tracked.push_back(shown(t));
      nlohmann::json listed = nlohmann::json::array();
      for (const auto& h : st.listed) {
        listed.push_back({{"T_map_odom", MatrixToJson(h.T_map_odom)},
                          {"probability", h.probability},
                          {"e_t", h.e_t},
                          {"e_r_deg", h.e_r / kDeg},
                          {"right", h.right}});
      }
      steps.push_back({{"k", st.k},
                       {"submap_points", st.submap_points},
                       {"new_share", st.new_share},
                       {"listed", listed},
                       {"align_ms", st.align_ms},
                       {"single", shown(st.single)},
                       {"tracked", tracked}});
    }
    list.push_back({{"session", s.session}, {"steps", steps}});
  }
  return list;
}

}  // namespace

// `eval --sessions N`: Localize sessions replayed (core/eval/sessions.h) with the protocol's
// parameters (the first configuration's preset, k-step, seed, perturbation, local voxel);
// writes OUT/sessions.json. `progress` is finished before anything is printed.
int SessionsCommand(const EvalRun& run, const EvalParams& e, int sessions,
                    const std::string& manifest, const std::optional<std::string>& out,
                    Progress* progress) {
  SessionParams p;
  if (!e.presets.empty()) {
    auto c = ParseEvalConfig(e.presets.front());
    if (!c.ok()) return ReportFailure(c.status());
    p.preset = c->preset;
  }
  p.overrides = e.overrides;
  p.sessions = sessions;
  p.k_step = e.k_step;
  p.max_scans = e.max_scans;
  p.seed = e.seed;
  p.perturbation_translation = e.perturbation_translation;
  p.perturbation_max_tilt = e.perturbation_max_tilt;
  p.local_map_voxel = e.local_map_voxel;
  p.max_translation_error = e.max_translation_error;
  p.max_rotation_error = e.max_rotation_error;
  p.progress = e.progress;
  const auto t0 = std::chrono::steady_clock::now();
  auto report = RunSessions(run, p);
  progress->Finish();
  if (!report.ok()) return ReportFailure(report.status());
  const nlohmann::json list = SessionsToJson(*report);
  nlohmann::json j = {
      {"format", "mapalign-sessions"},
      {"version", 1},
      {"run", manifest},
      {"scene", report->scene},
      {"machine", {{"cores", std::thread::hardware_concurrency()}}},
      {"params",
       {{"preset", p.preset},
        {"sessions", p.sessions},
        {"k_step", p.k_step},
        {"seed", p.seed},
        {"perturbation_translation", p.perturbation_translation},
        {"perturbation_max_tilt_deg", p.perturbation_max_tilt / kDeg},
        {"local_map_voxel", p.local_map_voxel},
        {"max_translation_error", p.max_translation_error},
        {"max_rotation_error_deg", p.max_rotation_error / kDeg},
        {"match_translation", p.tracker.match_translation},
        {"match_rotation_deg", p.tracker.match_rotation / kDeg}}},
      {"new_data_exponents", report->new_data_exponents},
      {"wall_seconds",
       std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()},
      {"sessions", list}};
  const std::string text = j.dump(1) + "\n";
  if (out) {
    std::error_code ec;
    std::filesystem::create_directories(*out, ec);
    const std::string path = (std::filesystem::path(*out) / "sessions.json").string();
    if (absl::Status s = WriteFileAtomically(path, text); !s.ok()) return ReportFailure(s);
    std::printf("%zu sessions -> %s\n", report->sessions.size(), path.c_str());
  } else {
    std::fputs(text.c_str(), stdout);
  }
  return 0;
}

CommandSpec EvalSpec() {
  return {
      "eval",
      "the paper's protocol on a run: success, errors and time per configuration",
      "Local maps of k = 1..N scans under R random SE(3) perturbations; writes results.json,\n"
      "results.csv and reliability.csv (plots: scripts/plot_eval.py). Configurations:\n"
      "PRESET[+ransac|+fgr|+clique][+gravity][+prior][+grid|+nogrid] (+grid: the cross-view\n"
      "search alone, +nogrid: without it), \"clique\" and \"gravity\" (= default+clique,\n"
      "default+gravity), \"all\" (the 12 presets). Gravity rows get the true gravity tilted by\n"
      "--gravity-tilt, prior rows the robot's position moved --prior-error m with radius\n"
      "--prior-radius. --sessions N: instead, N Localize sessions replayed on the full map (an\n"
      "alignment every --k-step scans of one growing sub-map under one unknown pose), each answer\n"
      "judged alone and as the session's accumulated belief; writes OUT/sessions.json. On a\n"
      "terminal the progress goes to stderr (--quiet: not).",
      "mapalign eval --run runs/site-1/manifest.json --presets default,shot --max-scans 40 "
      "--trials 5 --out out/site-1",
      {{"run", "MANIFEST", "the run's manifest.json (`mapalign simulate`) (required)"},
       {"presets", "LIST", "configurations, comma-separated (default: all presets)"},
       {"max-scans", "N", "largest local map, in scans (default: all)"},
       {"trials", "R", "random perturbations per local map, 1..10000 (default 10)"},
       {"setups", "LIST", "basic, intermediate, complex (default: all three)"},
       {"out", "DIR", "where the results are written (default: eval/ beside the manifest)"},
       {"seed", "N", "seed of the perturbations (default 1)"},
       {"k-step", "S", "local maps of 1, 1+S, 1+2S, ... scans (default 1)"},
       {"voxel-size", "M", "working voxel [m] (default: chosen from the map)"},
       {"descriptor-radius", "M", "descriptor support radius [m] (default: the preset's)"},
       {"jobs", "J", "trials registered in parallel, 0..256 (default 0: all cores)"},
       {"margin", "M", "added around a local map's footprint to crop the map [m] (default 5)"},
       {"perturbation", "M", "translation of the perturbations, per axis [m] (default 20)"},
       {"local-voxel", "M", "voxel of the accumulated local maps [m] (default 0.1)"},
       {"estimator", "NAME", "ransac, fgr or clique, for configurations that name none"},
       {"gravity-tilt", "DEG", "error of the given gravity, in [0, 90) (default 1)"},
       {"prior-radius", "M", "radius of the position prior [m] (default 60)"},
       {"prior-error", "M", "error of the position prior [m] (default 5)"},
       {"max-tilt", "DEG", "perturbations of any yaw and at most this tilt (default 180)"},
       {"all-candidates", "",
        "every grid candidate refined and every hypothesis returned (a study\nof the ranking; "
        "slower than the product)"},
       {"refine-candidates", "N",
        "grid candidates refined in full, 0..256 (default: the preset's)"},
       {"max-hypotheses", "N", "distinct hypotheses recorded per trial (default: the preset's)"},
       {"sessions", "N", "replay N Localize sessions instead (1..1000)"},
       {"quiet", "", "no progress on stderr"}}};
}

namespace {

// The list and candidate flags (--presets, --setups, --all-candidates, --refine-candidates,
// --max-hypotheses) into `p`. Errors: INVALID_ARGUMENT naming the flag.
absl::Status ApplyEvalLists(const Args& a, EvalParams* p) {
  if (auto list = a.Get("presets")) {
    // "all" stands for the 12 presets, and may be followed by more configurations ("all,clique").
    for (const absl::string_view name : absl::StrSplit(*list, ',', absl::SkipEmpty())) {
      if (name == "all") {
        p->presets.insert(p->presets.end(), PresetNames().begin(), PresetNames().end());
      } else {
        auto c = ParseEvalConfig(std::string(name));
        if (!c.ok()) return c.status();
        p->presets.emplace_back(name);
      }
    }
  }
  if (auto list = a.Get("setups")) {
    p->setups.clear();
    for (const absl::string_view name : absl::StrSplit(*list, ',', absl::SkipEmpty())) {
      auto s = ParseEvalSetup(std::string(name));
      if (!s.ok()) return s.status();
      p->setups.push_back(*s);
    }
    if (p->setups.empty()) return absl::InvalidArgumentError("--setups: empty");
  }
  p->all_candidates = a.Has("all-candidates");
  auto refine = a.GetInt("refine-candidates", 0);
  if (!refine.ok()) return refine.status();
  if (*refine < 0 || *refine > 256) {
    return absl::InvalidArgumentError("eval: --refine-candidates in [0, 256]");
  }
  p->refine_candidates = static_cast<int>(*refine);
  auto max_h = a.GetInt("max-hypotheses", 0);
  if (!max_h.ok()) return max_h.status();
  if (*max_h < 0 || *max_h > 100) {
    return absl::InvalidArgumentError("eval: --max-hypotheses in [0, 100]");
  }
  p->max_hypotheses = static_cast<int>(*max_h);
  return absl::OkStatus();
}

// The flags of a run's evaluation (all but --run, --out, --sessions and --quiet) into EvalParams.
// Errors: INVALID_ARGUMENT naming the flag or its range.
absl::StatusOr<EvalParams> EvalParamsFrom(const Args& a) {
  EvalParams p;
  auto max_scans = a.GetInt("max-scans", 0);
  auto trials = a.GetInt("trials", 10);
  auto seed = a.GetInt("seed", 1);
  auto k_step = a.GetInt("k-step", 1);
  auto voxel = a.GetDouble("voxel-size", 0.0);
  auto radius = a.GetDouble("descriptor-radius", 0.0);
  auto jobs = a.GetInt("jobs", 0);
  auto margin = a.GetDouble("margin", p.crop_margin);
  auto perturbation = a.GetDouble("perturbation", p.perturbation_translation);
  auto local_voxel = a.GetDouble("local-voxel", p.local_map_voxel);
  auto tilt = a.GetDouble("gravity-tilt", p.gravity_tilt_error / kDeg);
  auto prior_radius = a.GetDouble("prior-radius", p.prior_radius);
  auto prior_error = a.GetDouble("prior-error", p.prior_error);
  auto max_tilt = a.GetDouble("max-tilt", p.perturbation_max_tilt / kDeg);
  for (const absl::Status& s : {max_scans.status(), trials.status(), seed.status(), k_step.status(),
                                voxel.status(), radius.status(), jobs.status(), margin.status(),
                                perturbation.status(), local_voxel.status(), tilt.status(),
                                prior_radius.status(), prior_error.status(), max_tilt.status()}) {
    if (!s.ok()) return s;
  }
  if (*tilt < 0 || *tilt >= 90 || !(*prior_radius > 0) || *prior_error < 0) {
    return absl::InvalidArgumentError(
        "eval: --gravity-tilt in [0, 90) deg, --prior-radius > 0, --prior-error >= 0");
  }
  if (!(*max_tilt >= 0 && *max_tilt <= 180)) {
    return absl::InvalidArgumentError("eval: --max-tilt in [0, 180] deg");
  }
  p.perturbation_max_tilt = *max_tilt * kDeg;
  p.gravity_tilt_error = *tilt * kDeg;
  p.prior_radius = *prior_radius;
  p.prior_error = *prior_error;
  if (auto e = a.Get("estimator")) {
    auto kind = ParseEstimatorKind(*e);
    if (!kind.ok()) return kind.status();
    p.estimator = *kind;
  }
  if (*max_scans < 0 || *trials < 1 || *trials > 10000 || *seed < 0 || *k_step < 1 || *voxel < 0 ||
      *radius < 0 || *jobs < 0 || *jobs > 256 || *margin < 0 || *perturbation < 0 ||
      *local_voxel < 0) {
    return absl::InvalidArgumentError(
        "eval: --trials >= 1, --k-step >= 1, and the other numbers >= 0");
  }
  p.max_scans = static_cast<int>(*max_scans);
  p.trials = static_cast<int>(*trials);
  p.seed = static_cast<std::uint64_t>(*seed);
  p.k_step = static_cast<int>(*k_step);
  p.overrides.voxel_size = *voxel;
  p.overrides.descriptor_radius = *radius;
  p.jobs = static_cast<int>(*jobs);
  p.crop_margin = *margin;
  p.perturbation_translation = *perturbation;
  p.local_map_voxel = *local_voxel;
  if (absl::Status s = ApplyEvalLists(a, &p); !s.ok()) return s;
  return p;
}

// The summaries (one per configuration and set-up) of results.json.
nlohmann::json SummariesToJson(const EvalReport& report) {
  nlohmann::json summaries = nlohmann::json::array();
  for (const auto& s : report.summaries) {
    summaries.push_back({{"preset", s.preset},
                         {"setup", EvalSetupName(s.setup)},
                         {"min_scans", OptionalInt(s.min_scans)},
                         {"reliable_from", OptionalInt(s.reliable_from)},
                         {"ks", s.ks},
                         {"success_rate", s.success_rate},
                         {"timings_ms",
                          {{"mean", TimingsToJson(s.timings.mean)},
                           {"std", TimingsToJson(s.timings.stddev)},
                           {"samples", s.timings.samples}}},
                         {"index_build_ms", s.index_build_ms}});
  }
  return summaries;
}

// Every trial of results.json, with its hypotheses judged.
nlohmann::json TrialsToJson(const EvalReport& report) {
  nlohmann::json trials = nlohmann::json::array();
  for (const auto& o : report.outcomes) {
    trials.push_back({{"preset", o.preset},
                      {"setup", EvalSetupName(o.setup)},
                      {"k", o.k},
                      {"trial", o.trial},
                      {"answered", o.answered},
                      {"success", o.success},
                      {"e_t", Finite(o.error.translation)},
                      {"e_r_deg", Finite(o.error.rotation / kDeg)},
                      {"confidence", o.confidence},
                      {"inliers", o.inliers},
                      {"fitness", o.fitness},
                      {"correspondences", o.correspondences},
                      {"overlap_distance", o.overlap_distance},
                      {"least_above_top", o.least_above_top},
                      {"clique_size", o.clique_size},
                      {"map_points", o.map_points},
                      {"local_points", o.local_points},
                      {"hypotheses", HypothesesToJson(o.hypotheses)},
                      {"timings_ms", TimingsToJson(o.timings_ms)}});
  }
  return trials;
}

// The acceptance threshold reported (results.json and stdout): the lowest that lets at most this
// share of wrong answers through.
constexpr double kThresholdWrongShare = 0.01;

// Calibration into `j`: of the best hypotheses reported at confidence c, the share that was
// right; and what an acceptance threshold would let through.
void AddReliability(const EvalReport& report, nlohmann::json* j) {
  nlohmann::json reliability = nlohmann::json::array();
  for (const auto& b : report.reliability) {
    reliability.push_back(
        {{"lo", b.lo},
         {"hi", b.hi},
         {"count", b.count},
         {"correct", b.correct},
         {"share_correct", b.count > 0 ? nlohmann::json(static_cast<double>(b.correct) / b.count)
                                       : nlohmann::json()}});
  }
  (*j)["reliability"] = reliability;
  nlohmann::json acceptance = nlohmann::json::array();
  for (const auto& r : report.acceptance) {
    acceptance.push_back(
        {{"threshold", r.threshold},
         {"accepted", r.accepted},
         {"wrong", r.wrong},
         {"wrong_share", r.accepted > 0 ? nlohmann::json(static_cast<double>(r.wrong) / r.accepted)
                                        : nlohmann::json()},
         {"recall", r.correct_total > 0 ? nlohmann::json(static_cast<double>(r.accepted - r.wrong) /
                                                         r.correct_total)
                                        : nlohmann::json()}});
  }
  (*j)["acceptance"] = acceptance;
  const auto pick = PickAcceptanceThreshold(report.acceptance, kThresholdWrongShare);
  (*j)["acceptance_threshold_1pct"] = pick ? nlohmann::json(*pick) : nlohmann::json();
}

// results.json: the run, the parameters, the summaries, every trial and the calibration.
nlohmann::json ReportToJson(const EvalReport& report, const EvalParams& p,
                            const std::string& manifest_path, const std::string& scene) {
  nlohmann::json j;
  j["format"] = "mapalign-eval";
  j["version"] = 1;
  j["run"] = manifest_path;
  j["scene"] = scene;
  j["machine"] = {{"cores", std::thread::hardware_concurrency()}};
  j["params"] = {{"trials", p.trials},
                 {"seed", p.seed},
                 {"k_step", p.k_step},
                 {"max_scans", report.ks.back()},
                 {"perturbation_translation", p.perturbation_translation},
                 {"perturbation_max_tilt_deg", p.perturbation_max_tilt / kDeg},
                 {"perturbation_rotation", "uniform on SO(3)"},
                 {"local_map_voxel", p.local_map_voxel},
                 {"crop_margin", p.crop_margin},
                 {"crop_snap", p.crop_snap},
                 {"max_translation_error", p.max_translation_error},
                 {"max_rotation_error_deg", p.max_rotation_error / kDeg},
                 {"reliable_fraction", p.reliable_fraction},
                 {"voxel_size", p.overrides.voxel_size},
                 {"descriptor_radius", p.overrides.descriptor_radius},
                 {"estimator", p.estimator ? EstimatorKindName(*p.estimator) : "preset"},
                 {"gravity_tilt_error_deg", p.gravity_tilt_error / kDeg},
                 {"prior_radius", p.prior_radius},
                 {"prior_error", p.prior_error}};
  j["ks"] = report.ks;
  j["wall_seconds"] = report.wall_seconds;
  j["index_builds"] = report.index_builds;
  j["voxel_size_used"] = report.voxel_size;  // the override, or chosen from the map [m]
  j["summaries"] = SummariesToJson(report);
  j["trials"] = TrialsToJson(report);
  AddReliability(report, &j);
  return j;
}

// OUT/results.json, results.csv and reliability.csv.
absl::Status WriteReport(const std::filesystem::path& out, const nlohmann::json& j,
                         const EvalReport& report, const std::string& scene) {
  std::error_code ec;
  std::filesystem::create_directories(out, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot create ", out.string()));
  if (absl::Status s = WriteText(out / "results.json", j.dump(1) + "\n"); !s.ok()) return s;
  if (absl::Status s = WriteText(out / "results.csv", ToCsv(report, scene)); !s.ok()) return s;
  std::string rel = "scene,lo,hi,count,correct,share_correct\n";
  for (const auto& b : report.reliability) {
    absl::StrAppend(&rel, scene, ",", absl::StrFormat("%.2f,%.2f", b.lo, b.hi), ",", b.count, ",",
                    b.correct, ",",
                    b.count > 0 ? absl::StrFormat("%.4f", static_cast<double>(b.correct) / b.count)
                                : std::string(),
                    "\n");
  }
  return WriteText(out / "reliability.csv", rel);
}

// The summary on stdout: per configuration the fewest scans, the reliability bins, the threshold.
void PrintReport(const EvalReport& report, const std::filesystem::path& out) {
  const auto pick = PickAcceptanceThreshold(report.acceptance, kThresholdWrongShare);
  std::printf("%-24s %-13s %9s %13s %12s\n", "preset", "setup", "min scans", "reliable from",
              "mean total");
  for (const auto& s : report.summaries) {
    std::printf("%-24s %-13s %9s %13s %9.0f ms\n", s.preset.c_str(), EvalSetupName(s.setup),
                s.min_scans ? std::to_string(*s.min_scans).c_str() : "N/A",
                s.reliable_from ? std::to_string(*s.reliable_from).c_str() : "N/A",
                s.timings.mean.total);
  }
  std::printf(
      "reliability (best hypothesis, all configurations): confidence bin: right/answered\n");
  for (const auto& b : report.reliability) {
    std::printf("  [%.1f, %.1f%s %4d/%-4d\n", b.lo, b.hi, b.hi >= 1.0 ? "]" : ")", b.correct,
                b.count);
  }
  std::printf("acceptance threshold with <= 1%% wrong among accepted: %s\n",
              pick ? absl::StrFormat("%.2f", *pick).c_str() : "none");
  std::printf("%zu registrations, %d map indexes, %.1f s -> %s\n", report.outcomes.size(),
              report.index_builds, report.wall_seconds, (out / "results.json").string().c_str());
}

}  // namespace

int EvalCommand(const Args& a) {
  pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
  if (!a.Has("run")) return ReportFailure(absl::InvalidArgumentError("--run MANIFEST is required"));
  namespace fs = std::filesystem;
  const fs::path manifest_path = *a.Get("run");
  auto manifest = ReadManifest(manifest_path.string());
  if (!manifest.ok()) return ReportFailure(manifest.status());
  const fs::path base = manifest_path.parent_path();
  auto params = EvalParamsFrom(a);
  if (!params.ok()) return ReportFailure(params.status());
  EvalParams& p = *params;
  // On a terminal: the share of steps done and the last one, on one line redrawn in place.
  Progress progress("eval", 0.0, "", !a.Has("quiet"));
  if (progress.enabled()) {
    p.progress = [&progress](const EvalProgress& e) {
      progress.Update(static_cast<double>(e.done), e.total, e.line);
    };
  }

  auto run = LoadEvalRun(*manifest, base, p.max_scans);
  if (!run.ok()) return ReportFailure(run.status());
  if (a.Has("sessions")) {
    auto sessions = a.GetInt("sessions", 3);
    if (!sessions.ok()) return ReportFailure(sessions.status());
    if (*sessions < 1 || *sessions > 1000) {
      return ReportFailure(absl::InvalidArgumentError("eval: --sessions in [1, 1000]"));
    }
    return SessionsCommand(*run, p, static_cast<int>(*sessions), manifest_path.string(),
                           a.Get("out"), &progress);
  }

  auto report = RunEvaluation(*run, p);
  progress.Finish();
  if (!report.ok()) return ReportFailure(report.status());
  const nlohmann::json j = ReportToJson(*report, p, manifest_path.string(), manifest->scene);
  const fs::path out = a.Get("out").value_or((base / "eval").string());
  if (absl::Status s = WriteReport(out, j, *report, manifest->scene); !s.ok()) {
    return ReportFailure(s);
  }
  PrintReport(*report, out);
  return 0;
}

}  // namespace mapalign::tools
