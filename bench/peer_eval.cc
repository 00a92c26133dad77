// The tuned Open3D peer (bench/peers.h, RunOpen3dTuned) on the sub-maps that `mapalign eval`
// makes of a run: the same local maps (core/eval/protocol.h, AccumulateLocalMap), the same unknown
// poses (TrialKey, TrialPerturbation) and the same success rule, with the full map (the "complex"
// set-up). Writes OUT/results.csv in `mapalign eval`'s columns with preset "open3d-tuned", for
// scripts/crossview_table.py. The peer gives one answer and no confidence: each is written with
// confidence 1, since a robot given it has nothing else to go by.
//
//   mapalign_peer_eval --run DIR/manifest.json --out DIR [--max-scans 40] [--k-step 10]
//                      [--trials 2] [--max-tilt 10] [--seed 1] [--voxel V]
//
// --voxel: the peer's base voxel v [m] (its feature voxel is max(v, 4 x the sub-map's spacing));
// default: ChooseVoxelSize of the map, what `mapalign eval` uses without --voxel-size.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "bench/cloud_points.h"
#include "bench/peers.h"
#include "core/eval/metrics.h"
#include "core/eval/protocol.h"
#include "core/pipeline/presets.h"
#include "core/sim/scene.h"
#include "core/util/file.h"
#include "tools/common/args.h"
#include "tools/common/eval_run.h"
#include "tools/common/run_manifest.h"

namespace mapalign {
namespace {

constexpr double kDeg = M_PI / 180.0;

int Run(int argc, char** argv) {
  using tools::ReportFailure;
  auto a = tools::Args::Parse(
      argc, argv, 1, {"run", "out", "max-scans", "k-step", "trials", "max-tilt", "seed", "voxel"},
      {});
  if (!a.ok()) return ReportFailure(a.status());
  if (!a->Has("run") || !a->Has("out")) {
    return ReportFailure(absl::InvalidArgumentError("--run and --out are required"));
  }
  EvalParams p;
  auto max_scans = a->GetInt("max-scans", 40);
  auto k_step = a->GetInt("k-step", 10);
  auto trials = a->GetInt("trials", 2);
  auto tilt = a->GetDouble("max-tilt", 10.0);
  auto seed = a->GetInt("seed", static_cast<long long>(p.seed));
  auto voxel = a->GetDouble("voxel", 0.0);
  for (const absl::Status& s : {max_scans.status(), k_step.status(), trials.status(), tilt.status(),
                                seed.status(), voxel.status()}) {
    if (!s.ok()) return ReportFailure(s);
  }
  if (*max_scans < 1 || *k_step < 1 || *trials < 1 || *trials > 1000 || *seed < 0 ||
      !(*tilt > 0 && *tilt <= 180) || *voxel < 0) {
    return ReportFailure(absl::InvalidArgumentError(
        "--max-scans, --k-step, --trials >= 1; --seed >= 0; --max-tilt in (0, 180]; --voxel >= 0"));
  }
  p.perturbation_max_tilt = *tilt * kDeg;
  p.seed = static_cast<std::uint64_t>(*seed);
  const std::filesystem::path manifest_path(*a->Get("run"));
  auto manifest = tools::ReadManifest(manifest_path.string());
  if (!manifest.ok()) return ReportFailure(manifest.status());
  auto run =
      tools::LoadEvalRun(*manifest, manifest_path.parent_path(), static_cast<int>(*max_scans));
  if (!run.ok()) return ReportFailure(run.status());
  const int n = static_cast<int>(run->scans.size());
  double v = *voxel;
  if (v == 0.0) {
    auto chosen = ChooseVoxelSize(*run->map);
    if (!chosen.ok()) return ReportFailure(chosen.status());
    v = *chosen;
  }
  std::vector<int> ks;
  for (int k = 1; k <= n; k += static_cast<int>(*k_step)) ks.push_back(k);
  if (ks.back() != n) ks.push_back(n);

  const bench::Points target = bench::ToPoints(*run->map);
  std::string csv =
      "scene,preset,setup,k,trial,answered,success,e_t,e_r_deg,confidence,map_points,"
      "local_points,t_preprocessing,t_keypoints,t_descriptors,t_matching,t_estimation,"
      "t_refinement,t_total\n";
  int right = 0;
  int total = 0;
  for (const int k : ks) {
    auto local = AccumulateLocalMap(*run, k, p.local_map_voxel);
    if (!local.ok()) return ReportFailure(local.status());
    for (int trial = 0; trial < *trials; ++trial) {
      const Eigen::Isometry3d T_sub_odom = TrialPerturbation(
          TrialKey(p.seed, k, trial), p.perturbation_translation, p.perturbation_max_tilt);
      const Eigen::Isometry3d T_map_sub_true = run->T_map_odom * T_sub_odom.inverse();
      const CloudPtr sub = TransformCloud(**local, T_sub_odom);
      const bench::PeerResult r = bench::RunOpen3dTuned(bench::ToPoints(*sub), target, v, 42);
      PoseError e;
      e.translation = e.rotation = std::numeric_limits<double>::infinity();
      if (r.ok) {
        Eigen::Isometry3d T;
        T.matrix() = r.T_target_source;
        e = ComputePoseError(T, T_map_sub_true);
      }
      const bool success = r.ok && IsSuccess(e, p.max_translation_error, p.max_rotation_error);
      right += success ? 1 : 0;
      ++total;
      // The stages as mapalign's: preprocessing (voxels, normals, FPFH of both clouds),
      // estimation (RANSAC), refinement (ICP).
      csv += absl::StrFormat(
          "%s,open3d-tuned,complex,%d,%d,%d,%d,%.4f,%.4f,%.4f,%zu,%zu,%.2f,0.00,0.00,0.00,%.2f,"
          "%.2f,%.2f\n",
          run->scene, k, trial, r.ok ? 1 : 0, success ? 1 : 0, e.translation, e.rotation / kDeg,
          r.ok ? 1.0 : 0.0, run->map->size(), (*local)->size(), r.preprocessing_ms,
          r.registration_ms - r.refinement_ms, r.refinement_ms, r.total_ms);
      std::fprintf(stderr, "k=%d trial %d: %s e_t %.2f m, e_r %.2f deg, %.0f ms\n", k, trial,
                   success ? "right" : "wrong", e.translation, e.rotation / kDeg, r.total_ms);
    }
  }
  std::error_code ec;
  std::filesystem::create_directories(*a->Get("out"), ec);
  const std::string path = (std::filesystem::path(*a->Get("out")) / "results.csv").string();
  if (absl::Status s = WriteFileAtomically(path, csv); !s.ok()) return ReportFailure(s);
  std::printf("open3d-tuned: %d of %d right (voxel %.3f m) -> %s\n", right, total, v, path.c_str());
  return 0;
}

}  // namespace
}  // namespace mapalign

int main(int argc, char** argv) { return mapalign::Run(argc, argv); }
