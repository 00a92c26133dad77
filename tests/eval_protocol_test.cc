// Tests of the evaluation protocol: the fewest-scans computation on hand-made outcomes, timing
// statistics, and a small evaluation end to end (core API and the `mapalign simulate/eval` tool).
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "core/cloud/io.h"
#include "core/eval/metrics.h"
#include "core/eval/protocol.h"
#include "core/eval/sessions.h"
#include "core/sim/scenario.h"
#include "tests/test_paths.h"

namespace mapalign {
namespace {

std::vector<TrialOutcome> Outcomes(const std::vector<std::pair<int, int>>& successes_per_k,
                                   int trials) {
  std::vector<TrialOutcome> out;
  for (const auto& [k, ok] : successes_per_k) {
    for (int t = 0; t < trials; ++t) {
      TrialOutcome o;
      o.k = k;
      o.trial = t;
      o.success = t < ok;
      out.push_back(o);
    }
  }
  return out;
}

TEST(MinScansTest, FirstReliableAndReliableFrom) {
  // k=1: 5/10, k=2: 9/10 (reliable: exactly 90 %), k=3: 8/10, k=4: 10/10, k=5: 9/10.
  const auto o = Outcomes({{1, 5}, {2, 9}, {3, 8}, {4, 10}, {5, 9}}, 10);
  const MinScans m = ComputeMinScans(o, 0.9);
  ASSERT_TRUE(m.first.has_value());
  EXPECT_EQ(*m.first, 2);
  ASSERT_TRUE(m.stable.has_value());
  EXPECT_EQ(*m.stable, 4);
}

TEST(MinScansTest, NeverReliableAndOrderIndependent) {
  auto o = Outcomes({{10, 8}, {1, 0}, {5, 3}}, 10);
  const MinScans never = ComputeMinScans(o, 0.9);
  EXPECT_FALSE(never.first.has_value());
  EXPECT_FALSE(never.stable.has_value());
  EXPECT_FALSE(ComputeMinScans({}, 0.9).first.has_value());
  // Unsorted input, reliable only at the last k.
  o = Outcomes({{20, 10}, {1, 2}, {10, 7}}, 10);
  const MinScans last = ComputeMinScans(o, 0.9);
  ASSERT_TRUE(last.first && last.stable);
  EXPECT_EQ(*last.first, 20);
  EXPECT_EQ(*last.stable, 20);
  // A failing last k leaves no "reliable from".
  o = Outcomes({{1, 10}, {2, 10}, {3, 1}}, 10);
  const MinScans dropped = ComputeMinScans(o, 0.9);
  EXPECT_EQ(*dropped.first, 1);
  EXPECT_FALSE(dropped.stable.has_value());
}

TEST(TimingStatsTest, MeanAndStd) {
  std::vector<TrialOutcome> o(2);
  o[0].timings_ms.matching = 10;
  o[1].timings_ms.matching = 30;
  o[0].timings_ms.total = o[1].timings_ms.total = 50;
  const TimingStats s = ComputeTimingStats(o);
  EXPECT_EQ(s.samples, 2);
  EXPECT_DOUBLE_EQ(s.mean.matching, 20.0);
  EXPECT_DOUBLE_EQ(s.stddev.matching, 10.0);
  EXPECT_DOUBLE_EQ(s.stddev.total, 0.0);
}

TEST(SetupNamesTest, RoundTrip) {
  for (const EvalSetup s : {EvalSetup::kBasic, EvalSetup::kIntermediate, EvalSetup::kComplex}) {
    auto p = ParseEvalSetup(EvalSetupName(s));
    ASSERT_TRUE(p.ok());
    EXPECT_EQ(*p, s);
  }
  EXPECT_FALSE(ParseEvalSetup("hard").ok());
}

EvalRun SmallRun(int scans) {
  auto site = MakeIndoorSite();
  EXPECT_TRUE(site.ok());
  UavMapParams u;
  u.ray_spacing = 0.5;
  u.voxel = 0.2;
  auto map = SimulateUavMap(*site, u);
  EXPECT_TRUE(map.ok());
  UgvRunParams r;
  r.scans = scans;
  r.lidar.azimuth_step = 0.0175;
  auto run = SimulateUgvRun(*site, r);
  EXPECT_TRUE(run.ok());
  EvalRun e;
  e.scene = "indoor";
  e.map = *map;
  e.T_map_odom = run->T_map_odom;
  for (const auto& s : run->scans) {
    e.scans.push_back(s.points);
    e.T_odom_scan.push_back(s.T_odom_scan);
  }
  return e;
}

TEST(EvaluationTest, SmallRunEndToEnd) {
  const EvalRun run = SmallRun(3);
  EvalParams p;
  p.presets = {"default"};
  p.setups = {EvalSetup::kBasic, EvalSetup::kComplex};
  p.trials = 2;
  p.k_step = 2;  // k = 1, 3
  p.overrides.voxel_size = 0.4;
  int lines = 0;
  EvalProgress last;
  p.progress = [&](const EvalProgress& e) {
    ++lines;
    last = e;
  };
  auto report = RunEvaluation(run, p);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->ks, (std::vector<int>{1, 3}));
  EXPECT_EQ(report->outcomes.size(), 2u * 2u * 2u);
  ASSERT_EQ(report->summaries.size(), 2u);
  EXPECT_EQ(report->summaries[0].setup, EvalSetup::kBasic);
  EXPECT_EQ(report->summaries[0].success_rate.size(), 2u);
  // The first report (done 0), then one per (configuration, set-up, k): 1 x 2 x 2.
  EXPECT_EQ(lines, 5);
  EXPECT_EQ(last.done, 4u);
  EXPECT_EQ(last.total, 4u);
  EXPECT_FALSE(last.line.empty());
  int right = 0, with_covariance = 0;
  for (const auto& o : report->outcomes) {
    EXPECT_GT(o.local_points, 0u);
    EXPECT_GT(o.map_points, 0u);
    if (o.setup == EvalSetup::kBasic) {
      EXPECT_LE(o.map_points, run.map->size());
    }
    // Success is the best hypothesis within the thresholds, and nothing else.
    EXPECT_EQ(o.success, o.answered && o.error.translation <= p.max_translation_error &&
                             o.error.rotation <= p.max_rotation_error);
    if (o.answered) {
      EXPECT_TRUE(std::isfinite(o.error.translation));
    }
    // With a covariance, its position spread: the least constrained direction first.
    for (const HypothesisOutcome& h : o.hypotheses) {
      if (!std::isfinite(h.nees)) continue;
      ++with_covariance;
      EXPECT_GT(h.position_sd_min, 0.0);
      EXPECT_GE(h.position_sd_max, h.position_sd_min);
    }
    right += o.success ? 1 : 0;
  }
  // The summaries count the outcomes: the share right per set-up and k.
  for (const ConfigSummary& s : report->summaries) {
    ASSERT_EQ(s.ks, report->ks);
    for (std::size_t i = 0; i < s.ks.size(); ++i) {
      int n = 0, ok = 0;
      for (const auto& o : report->outcomes) {
        if (o.setup != s.setup || o.k != s.ks[i]) continue;
        ++n;
        ok += o.success ? 1 : 0;
      }
      ASSERT_GT(n, 0);
      EXPECT_DOUBLE_EQ(s.success_rate[i], static_cast<double>(ok) / n) << i;
    }
  }
  // Some trials register even on this tiny run at a coarse voxel (measured: the single scan of
  // trial 0 in both set-ups, 0.03 m off; the rest 34-89 m off).
  EXPECT_GE(right, 2);
  EXPECT_GT(with_covariance, 0);
  // Bad parameters are refused.
  p.trials = 0;
  EXPECT_EQ(RunEvaluation(run, p).status().code(), absl::StatusCode::kInvalidArgument);
  p.trials = 1;
  p.presets = {"nope"};
  EXPECT_EQ(RunEvaluation(run, p).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(EvaluationTest, SessionsReplayLocalizeAndTrackTheBelief) {
  const EvalRun run = SmallRun(3);
  SessionParams p;
  p.sessions = 2;
  p.k_step = 1;  // k = 1, 2, 3
  p.overrides.voxel_size = 0.4;
  auto report = RunSessions(run, p);
  ASSERT_TRUE(report.ok()) << report.status();
  ASSERT_EQ(report->sessions.size(), 2u);
  std::size_t listed = 0;
  for (const SessionOutcome& s : report->sessions) {
    ASSERT_EQ(s.steps.size(), 3u);
    for (std::size_t i = 0; i < s.steps.size(); ++i) {
      const SessionStep& st = s.steps[i];
      EXPECT_EQ(st.k, static_cast<int>(i) + 1);
      EXPECT_GT(st.submap_points, 0u);
      // The sub-map grows: the first alignment's data is all new, a later one's partly.
      if (i == 0) {
        EXPECT_EQ(st.new_share, 1.0);
      } else {
        EXPECT_GT(st.new_share, 0.0);
        EXPECT_LT(st.new_share, 1.0);
      }
      // Every listed hypothesis is judged as the best one is, most probable first.
      for (std::size_t j = 0; j < st.listed.size(); ++j) {
        const ListedHypothesis& h = st.listed[j];
        if (j > 0) {
          EXPECT_LE(h.probability, st.listed[j - 1].probability);
        }
        const PoseError e = ComputePoseError(h.T_map_odom, run.T_map_odom);
        EXPECT_EQ(h.e_t, e.translation);
        EXPECT_EQ(h.e_r, e.rotation);
        EXPECT_EQ(h.right, IsSuccess(e, p.max_translation_error, p.max_rotation_error));
      }
      listed += st.listed.size();
      if (!st.listed.empty()) {
        EXPECT_EQ(st.listed[0].probability, st.single.probability);
        EXPECT_EQ(st.listed[0].right, st.single.right);
      }
      ASSERT_EQ(st.tracked.size(), p.new_data_exponents.size());
      for (const ShownAnswer& t : st.tracked) {
        EXPECT_GE(t.probability, 0.0);
        EXPECT_LE(t.probability, 1.0);
      }
    }
    // The first alignment is all the session knows: every setting shows its answer (to the
    // tracker's 1e-6 floor on "none").
    for (const ShownAnswer& t : s.steps[0].tracked) {
      EXPECT_NEAR(t.probability, s.steps[0].single.probability, 1e-5);
      EXPECT_EQ(t.right, s.steps[0].single.right);
    }
  }
  EXPECT_GT(listed, 0u);
  p.new_data_exponents = {2.0};
  EXPECT_EQ(RunSessions(run, p).status().code(), absl::StatusCode::kInvalidArgument);
  p.new_data_exponents = {1.0};
  p.k_step = 0;
  EXPECT_EQ(RunSessions(run, p).status().code(), absl::StatusCode::kInvalidArgument);
}

// --all-candidates: every grid candidate refined and every distinct hypothesis returned, more
// than the 5 that the product returns.
TEST(EvaluationTest, AllCandidatesReturnsEveryHypothesis) {
  const EvalRun run = SmallRun(1);
  EvalParams p;
  p.presets = {"default+grid"};
  p.setups = {EvalSetup::kComplex};
  p.trials = 1;
  p.overrides.voxel_size = 0.4;
  auto product = RunEvaluation(run, p);
  ASSERT_TRUE(product.ok()) << product.status();
  p.all_candidates = true;
  auto study = RunEvaluation(run, p);
  ASSERT_TRUE(study.ok()) << study.status();
  ASSERT_EQ(study->outcomes.size(), product->outcomes.size());
  std::size_t most = 0;
  for (std::size_t i = 0; i < study->outcomes.size(); ++i) {
    EXPECT_LE(product->outcomes[i].hypotheses.size(), 5u);
    EXPECT_GE(study->outcomes[i].hypotheses.size(), product->outcomes[i].hypotheses.size());
    most = std::max(most, study->outcomes[i].hypotheses.size());
  }
  EXPECT_GT(most, 5u);
}

int RunTool(const std::string& args) {
  const int status = std::system((std::string(MAPALIGN_TOOL_PATH) + " " + args).c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST(EvaluationToolTest, SimulateThenEval) {
  const std::string dir =
      ::testing::TempDir() + "/mapalign_eval_test." + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  ASSERT_EQ(RunTool("simulate --scene indoor --out " + dir +
                    " --scans 2 --seed 5 --uav-ray-spacing 0.6"
                    " --map-voxel 0.2 --drift 0.01,0.1 > /dev/null"),
            0);
  std::ifstream mf(dir + "/manifest.json");
  const nlohmann::json m = nlohmann::json::parse(mf);
  EXPECT_EQ(m["format"], "mapalign-run");
  EXPECT_EQ(m["version"], 1);
  EXPECT_EQ(m["scene"], "indoor");
  ASSERT_EQ(m["scans"].size(), 2u);
  EXPECT_EQ(m["scans"][1]["file"], "scans/scan_0001.pcd");
  EXPECT_EQ(m["scans"][1]["T_odom_scan"].size(), 16u);
  EXPECT_EQ(m["T_map_odom"].size(), 16u);
  EXPECT_TRUE(std::filesystem::exists(dir + "/map.pcd"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/scans/scan_0001.pcd"));

  ASSERT_EQ(RunTool("eval --run " + dir +
                    "/manifest.json --presets default --trials 1 --setups "
                    "intermediate,complex --voxel-size 0.4 --out " +
                    dir + "/eval --quiet > /dev/null"),
            0);
  std::ifstream rf(dir + "/eval/results.json");
  const nlohmann::json r = nlohmann::json::parse(rf);
  EXPECT_EQ(r["format"], "mapalign-eval");
  EXPECT_EQ(r["ks"], (std::vector<int>{1, 2}));
  ASSERT_EQ(r["summaries"].size(), 2u);
  EXPECT_EQ(r["summaries"][0]["setup"], "intermediate");
  EXPECT_TRUE(r["summaries"][0].contains("min_scans"));
  EXPECT_EQ(r["trials"].size(), 4u);
  std::ifstream cf(dir + "/eval/results.csv");
  int rows = 0;
  for (std::string line; std::getline(cf, line);) ++rows;
  EXPECT_EQ(rows, 1 + 4);
  for (const auto& t : r["trials"]) {  // every returned hypothesis, judged
    ASSERT_TRUE(t["hypotheses"].is_array());
    EXPECT_EQ(t["hypotheses"].empty(), !t["answered"].get<bool>());
    if (!t["hypotheses"].empty()) {
      EXPECT_EQ(t["hypotheses"][0]["success"], t["success"]);
      EXPECT_GE(t["hypotheses"][0]["fitness"].get<double>(),
                t["hypotheses"][0]["structure"].get<double>());
      EXPECT_TRUE(t["hypotheses"][0].contains("position_sd_max"));
      EXPECT_TRUE(t["hypotheses"][0].contains("position_sd_min"));
    }
  }

  // `mapalign submap`: the run's first scans in the odometry frame, and its truth.
  ASSERT_EQ(RunTool("submap --run " + dir + "/manifest.json --scans 2 --out " + dir +
                    "/sub.pcd --truth-out " + dir + "/truth.json > /dev/null"),
            0);
  auto sub = LoadCloud(dir + "/sub.pcd");
  ASSERT_TRUE(sub.ok()) << sub.status();
  std::size_t scan_points = 0;
  for (int i = 0; i < 2; ++i) {
    auto scan = LoadCloud(dir + "/scans/scan_000" + std::to_string(i) + ".pcd");
    ASSERT_TRUE(scan.ok());
    scan_points += scan->cloud->size();
  }
  EXPECT_EQ(sub->cloud->size(), scan_points);
  std::ifstream tf(dir + "/truth.json");
  const nlohmann::json truth = nlohmann::json::parse(tf);
  EXPECT_EQ(truth["T_map_submap"], m["T_map_odom"]);
  EXPECT_EQ(RunTool("submap --run " + dir + "/manifest.json --scans 3 --out " + dir +
                    "/x.pcd 2> /dev/null"),
            2);
  // Bad input: exit code 2.
  EXPECT_EQ(RunTool("eval --run " + dir + "/missing.json 2> /dev/null"), 2);
  EXPECT_EQ(RunTool("simulate --scene moon --out " + dir + " 2> /dev/null"), 2);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mapalign
