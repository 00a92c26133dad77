#include "tools/common/eval_run.h"

#include <algorithm>

#include "core/cloud/io.h"

namespace mapalign::tools {

absl::StatusOr<EvalRun> LoadEvalRun(const RunManifest& manifest, const std::filesystem::path& base,
                                    int max_scans) {
  EvalRun run;
  run.scene = manifest.scene;
  run.T_map_odom = manifest.T_map_odom;
  auto map = LoadCloud((base / manifest.map).string());
  if (!map.ok()) return map.status();
  if (map->offset.norm() > 0) {
    return absl::InvalidArgumentError(
        "the run's map file is far from the origin; simulate writes it recentred");
  }
  run.map = map->cloud;
  const std::size_t n_load = max_scans > 0 ? std::min<std::size_t>(max_scans, manifest.scans.size())
                                           : manifest.scans.size();
  for (std::size_t i = 0; i < n_load; ++i) {
    auto scan = LoadCloud((base / manifest.scans[i].file).string());
    if (!scan.ok()) return scan.status();
    if (scan->offset.norm() > 0) {
      return absl::InvalidArgumentError("a scan of the run is far from its sensor origin");
    }
    run.scans.push_back(scan->cloud);
    run.T_odom_scan.push_back(manifest.scans[i].T_odom_scan);
  }
  return run;
}

}  // namespace mapalign::tools
