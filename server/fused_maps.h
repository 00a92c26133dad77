// The server's fused maps: one FusedMap per READY map, built from the UAV map or reloaded from its
// snapshot in the cache dir, and saved back there periodically and at shutdown.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/fusion/fused_map.h"

namespace mapalign::server {

struct FusionOptions {
  bool enabled = true;  ///< false: maps get no fused map (fusion RPCs: FAILED_PRECONDITION)
  FusedMapParams map;   ///< resolution, sensor model, UAV prior
  double snapshot_interval_s =
      60.0;  ///< changed maps are saved this often [s]; 0: at shutdown only
};

class FusedMaps {
 public:
  /// Snapshots go to `cache_dir` (empty: none are written or read).
  FusedMaps(std::string cache_dir, FusionOptions options);
  /// Stops the saver and saves every map changed since its last save.
  ~FusedMaps();
  FusedMaps(const FusedMaps&) = delete;
  FusedMaps& operator=(const FusedMaps&) = delete;

  /// The fused map of map `id` whose points hash to `content_hash`: its snapshot when one exists
  /// for this content and resolution (a corrupt or stale one is logged and replaced), else built
  /// from `uav_map`. `from_snapshot` (optional) tells which. Errors: those of FusedMap::Create.
  absl::StatusOr<std::shared_ptr<FusedMap>> Open(const std::string& id, std::uint64_t content_hash,
                                                 const Cloud& uav_map,
                                                 bool* from_snapshot = nullptr);

  /// Saves every map changed since its last save; the first error (others are logged).
  absl::Status SaveChanged();

  /// Where the snapshot of map `id` with content `hash` at `resolution` [m] lives.
  static std::string SnapshotPath(const std::string& cache_dir, const std::string& id,
                                  std::uint64_t hash, double resolution);

  const FusionOptions& options() const { return options_; }

 private:
  struct Entry {
    std::shared_ptr<FusedMap> map;
    std::string path;
    std::uint64_t saved_version = 0;
  };
  void Loop();

  const std::string cache_dir_;
  const FusionOptions options_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::map<std::string, Entry> maps_;
  bool stop_ = false;
  std::mutex save_mu_;  // one save pass at a time
  std::thread saver_;
};

}  // namespace mapalign::server
