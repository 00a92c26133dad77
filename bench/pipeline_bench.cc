// Google Benchmark of the registration pipeline per stage on a synthetic cross-modal pair
// (aerial-like dense noisy map, sparser ground sub-map cropped around a point, random SE(3)).
// Stage timings of the last measured call are averaged per iteration into counters [ms].
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>

#include "core/pipeline/aligner.h"
#include "core/pipeline/map_index.h"
#include "core/pipeline/presets.h"
#include "core/sim/scene.h"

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

AlignOptions Options(const std::string& preset) {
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
  const AlignOptions options = Options("default");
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
  const AlignOptions options = Options(preset);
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
  const AlignOptions options = Options("default");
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

BENCHMARK(BM_MapIndexBuild)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_AlignPrecomputed)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_Align)->DenseRange(0, 3)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(BM_BuildAndAlign)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);

}  // namespace
}  // namespace mapalign::bench

BENCHMARK_MAIN();
