// Google Benchmark of the registration pipeline per stage on a synthetic cross-modal pair
// (aerial-like dense noisy map, sparser ground sub-map cropped around a point, random SE(3)).
// Stage timings of the last measured call are averaged per iteration into counters [ms].
// The JSON output's context also names the build's commit, the CPU model and the RAM
// (scripts/bench_table.py renders docs/benchmarks.md's pipeline tables from it).
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <random>
#include <string>

#include "core/estimation/clique.h"
#include "core/estimation/ransac.h"
#include "core/pipeline/aligner.h"
#include "core/pipeline/map_index.h"
#include "core/pipeline/presets.h"
#include "core/sim/scene.h"
#include "core/util/version.h"

namespace mapalign::bench {
namespace {

struct Scene {
  CloudPtr map;
  CloudPtr submap;
};

// Built once for all benchmarks (what is measured is registration, not scene synthesis).
const Scene& TheScene() {
  static const Scene scene = [] {
    // The cross-modal pair of core/sim with its defaults (40 m site, 0.1 m / 4 cm aerial map,
    // 0.2 m / 2 cm ground sub-map of 12 m radius, seed 7).
    auto pair = MakeCrossModalPair();
    if (!pair.ok()) {
      std::fprintf(stderr, "scene generation failed\n");
      std::abort();
    }
    Scene s;
    s.map = pair->map;
    s.submap = pair->submap;
    return s;
  }();
  return scene;
}

AlignParams Options(const std::string& preset) {
  auto options = MakePreset(preset);
  if (!options.ok()) {
    std::fprintf(stderr, "preset %s: %s\n", preset.c_str(),
                 std::string(options.status().message()).c_str());
    std::abort();
  }
  return *options;
}

// One index per preset, built on first use (outside any timed region).
const MapIndex& IndexFor(const std::string& preset) {
  static std::map<std::string, MapIndex> cache;
  auto it = cache.find(preset);
  if (it == cache.end()) {
    auto index = MapIndex::Build(*TheScene().map, Options(preset));
    if (!index.ok()) {
      std::fprintf(stderr, "build %s: %s\n", preset.c_str(),
                   std::string(index.status().message()).c_str());
      std::abort();
    }
    it = cache.emplace(preset, *index).first;
  }
  return it->second;
}

void AddStageCounters(benchmark::State& state, const StageTimings& sum) {
  const auto avg = benchmark::Counter::kAvgIterations;
  state.counters["preprocessing_ms"] = benchmark::Counter(sum.preprocessing, avg);
  state.counters["keypoints_ms"] = benchmark::Counter(sum.keypoints, avg);
  state.counters["descriptors_ms"] = benchmark::Counter(sum.descriptors, avg);
  state.counters["matching_ms"] = benchmark::Counter(sum.matching, avg);
  state.counters["estimation_ms"] = benchmark::Counter(sum.estimation, avg);
  state.counters["refinement_ms"] = benchmark::Counter(sum.refinement, avg);
  state.counters["total_ms"] = benchmark::Counter(sum.total, avg);
}

void Accumulate(StageTimings& sum, const StageTimings& t) {
  sum.preprocessing += t.preprocessing;
  sum.keypoints += t.keypoints;
  sum.descriptors += t.descriptors;
  sum.matching += t.matching;
  sum.estimation += t.estimation;
  sum.refinement += t.refinement;
  sum.total += t.total;
}

// The map side alone (what a deployment computes once per UAV map).
void BM_MapIndexBuild(benchmark::State& state) {
  const Scene& scene = TheScene();
  const AlignParams options = Options("default");
  StageTimings sum;
  std::size_t descriptors = 0;
  for (auto _ : state) {
    auto index = MapIndex::Build(*scene.map, options);
    if (!index.ok()) {
      state.SkipWithError(std::string(index.status().message()).c_str());
      return;
    }
    Accumulate(sum, index->info().build_timings);
    descriptors = index->info().descriptors;
    benchmark::DoNotOptimize(index);
  }
  AddStageCounters(state, sum);
  state.counters["map_points"] = static_cast<double>(scene.map->size());
  state.counters["descriptors"] = static_cast<double>(descriptors);
}

// Align against a precomputed index with preset state.range(0) of kPresets.
const char* const kPresets[] = {"default", "fpfh", "fpfh-fgr", "shot"};

void AlignWith(benchmark::State& state, const std::string& preset) {
  const Scene& scene = TheScene();
  const AlignParams options = Options(preset);
  const MapIndex& index = IndexFor(preset);
  StageTimings sum;
  std::size_t correspondences = 0;
  for (auto _ : state) {
    auto result = Align(index, *scene.submap, options);
    if (!result.ok()) {
      state.SkipWithError(std::string(result.status().message()).c_str());
      return;
    }
    Accumulate(sum, result->timings_ms);
    correspondences = result->diagnostics.correspondences;
    benchmark::DoNotOptimize(result);
  }
  AddStageCounters(state, sum);
  state.counters["submap_points"] = static_cast<double>(scene.submap->size());
  state.counters["correspondences"] = static_cast<double>(correspondences);
}

void BM_AlignPrecomputed(benchmark::State& state) { AlignWith(state, "default"); }

void BM_Align(benchmark::State& state) {
  const std::string preset = kPresets[state.range(0)];
  state.SetLabel(preset);
  AlignWith(state, preset);
}

// Map side included: Build + Align per iteration (no index reuse).
void BM_BuildAndAlign(benchmark::State& state) {
  const Scene& scene = TheScene();
  const AlignParams options = Options("default");
  for (auto _ : state) {
    auto index = MapIndex::Build(*scene.map, options);
    if (!index.ok()) {
      state.SkipWithError(std::string(index.status().message()).c_str());
      return;
    }
    auto result = Align(*index, *scene.submap, options);
    if (!result.ok()) {
      state.SkipWithError(std::string(result.status().message()).c_str());
      return;
    }
    benchmark::DoNotOptimize(result);
  }
}

// `n` correspondences in a 60 x 60 x 20 m site, 5 % of them under a fixed pose with 2 cm noise,
// the rest uniform (wrong); weights favour nothing.
PointPairs OutlierPairs(int n) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> ux(-30.0, 30.0), uz(0.0, 20.0);
  std::normal_distribution<double> noise(0.0, 0.02);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::AngleAxisd(1.1, Eigen::Vector3d(0.2, -0.3, 1.0).normalized()).matrix();
  pose.translation() = Eigen::Vector3d(12.0, -7.0, 2.5);
  PointPairs pairs;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d s(ux(rng), ux(rng), uz(rng));
    pairs.source.push_back(s);
    if (i % 20 == 0) {
      pairs.target.push_back(pose * s + Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
    } else {
      pairs.target.push_back(Eigen::Vector3d(ux(rng), ux(rng), uz(rng)));
    }
  }
  return pairs;
}

// The estimators alone at the default preset's settings (voxel 0.25 m), 95 % outliers, by the
// number of correspondences (range(1)); range(0): 0 RANSAC, 1 clique. "vertices" is the clique
// graph's size after its cap.
void BM_Estimator(benchmark::State& state) {
  const PointPairs pairs = OutlierPairs(static_cast<int>(state.range(1)));
  const AlignParams o = Options("default");
  int vertices = 0;
  for (auto _ : state) {
    if (state.range(0) == 0) {
      auto c = EstimateRansac(pairs, o.ransac);
      if (!c.ok()) {
        state.SkipWithError(std::string(c.status().message()).c_str());
        return;
      }
      benchmark::DoNotOptimize(c);
    } else {
      auto c = EstimateClique(pairs, o.clique);
      if (!c.ok()) {
        state.SkipWithError(std::string(c.status().message()).c_str());
        return;
      }
      vertices = c->stats.vertices;
      benchmark::DoNotOptimize(c);
    }
  }
  state.SetLabel(state.range(0) == 0 ? "ransac" : "clique");
  state.counters["vertices"] = vertices;
}

BENCHMARK(BM_MapIndexBuild)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_AlignPrecomputed)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_Align)->DenseRange(0, 3)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_BuildAndAlign)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_Estimator)
    ->ArgsProduct({{0, 1}, {1000, 3000, 6000, 40000}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MinTime(1.0);

// The first line of /proc/cpuinfo or /proc/meminfo starting with `key`, without the key.
std::string ProcValue(const char* file, const std::string& key) {
  std::ifstream in(file);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key, 0) == 0) {
      const auto colon = line.find(':');
      if (colon == std::string::npos) return line;
      const auto start = line.find_first_not_of(" \t", colon + 1);
      return start == std::string::npos ? std::string() : line.substr(start);
    }
  }
  return "";
}

}  // namespace
}  // namespace mapalign::bench

int main(int argc, char** argv) {
  using mapalign::bench::ProcValue;
  benchmark::AddCustomContext("mapalign_commit", mapalign::BuildCommit());
  benchmark::AddCustomContext("cpu_model", ProcValue("/proc/cpuinfo", "model name"));
  benchmark::AddCustomContext("mem_total", ProcValue("/proc/meminfo", "MemTotal"));
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
