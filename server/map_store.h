// The server's maps: map_id -> MapIndex, built in the background once per map and persisted in a
// cache directory keyed by the map's content hash and the feature parameters.
#pragma once

#include <Eigen/Core>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/cloud/io.h"
#include "core/pipeline/map_index.h"
#include "core/pipeline/options.h"
#include "core/pipeline/presets.h"
#include "server/fused_maps.h"

namespace mapalign::server {

class Metrics;

enum class MapState { kLoading, kReady, kFailed };

/// What is known of one map at one moment (a copy; the index is shared and immutable).
struct MapSnapshot {
  std::string id;
  std::string source;  ///< server-side path or "upload"
  MapState state = MapState::kLoading;
  double progress = 0.0;    ///< [0,1]
  std::string error;        ///< why kFailed
  bool from_cache = false;  ///< the index was read from the cache instead of computed
  std::string cache_path;   ///< empty without a cache dir
  MapIndexInfo info;        ///< valid when kReady
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  ///< file coordinates = map frame + offset [m]
  double load_ms = 0.0;                              ///< time to become READY [ms]
  std::shared_ptr<const MapIndex> index;             ///< set when kReady
  /// The fused OctoMap (shared, internally synchronised); set when kReady unless fusion is off
  /// or failed (then fusion_error says why).
  std::shared_ptr<FusedMap> fused;
  std::string fusion_error;
  bool fused_from_snapshot = false;  ///< the fused map was reloaded from the cache dir
};

struct MapStoreOptions {
  std::string cache_dir;  ///< empty: no cache
  AlignParams align;      ///< the feature parameters every map is indexed with
  /// Set: each map's working voxel is chosen from its points (MakePresetForMap with these
  /// overrides, whose voxel_size is 0) and `align` gives only the preset's name. Unset: every
  /// map uses `align` as it is.
  std::optional<PresetOverrides> voxel_from_map;
  LoadOptions load;                  ///< how map files are read
  FusionOptions fusion;              ///< fused maps (snapshots in cache_dir)
  std::uint64_t max_file_bytes = 0;  ///< larger map files are refused (RESOURCE_EXHAUSTED); 0: any
  std::size_t max_points = 0;        ///< maps with more points FAIL; 0: any
  double max_abs_coordinate = 0.0;   ///< [m] a farther point (after recentring) FAILs it; 0: any
  /// Called (from the loader thread) before a map's index is looked up or built: a test hook that
  /// can hold a map in LOADING. Empty: none.
  std::function<void(const std::string& id)> before_build;
};

class MapStore {
 public:
  MapStore(MapStoreOptions options, Metrics* metrics);
  /// Cancels the build in progress and joins the loader.
  ~MapStore();
  MapStore(const MapStore&) = delete;
  MapStore& operator=(const MapStore&) = delete;

  /// Queues loading `path` as map `id` (returns at once; the map is LOADING). Errors:
  /// INVALID_ARGUMENT for a bad id, ALREADY_EXISTS for a known id, NOT_FOUND for a missing file,
  /// RESOURCE_EXHAUSTED for a file above max_file_bytes. A file with too many points, an absurd
  /// coordinate or no area makes the map FAILED with the reason.
  absl::Status LoadFile(const std::string& id, const std::string& path);
  /// Queues indexing `cloud` (finite points) as map `id`. Errors as LoadFile.
  absl::Status AddCloud(const std::string& id, CloudPtr cloud, const std::string& source);

  /// Errors: NOT_FOUND for an unknown id.
  absl::StatusOr<MapSnapshot> Get(const std::string& id) const;
  /// All maps, by id.
  std::vector<MapSnapshot> List() const;
  /// Blocks until map `id` is no longer LOADING; NOT_FOUND for an unknown id.
  absl::StatusOr<MapSnapshot> WaitSettled(const std::string& id) const;
  /// `on_change` is called (from the loader thread) after any map changes state.
  void SetListener(std::function<void()> on_change);

  /// Map ids are 1-64 of [A-Za-z0-9._-].
  static absl::Status ValidateId(const std::string& id);

 private:
  struct Job {
    std::string id;
    std::string path;  ///< empty: `cloud`
    CloudPtr cloud;
  };
  absl::Status Enqueue(Job job, const std::string& source);
  void Loop();
  /// Reads or takes the job's points, indexes them (from the cache or built) and settles the map
  /// READY, or FAILED with the first error; runs on the loader thread.
  void Process(const Job& job);
  /// The map's points: job.cloud, or job.path read and checked against max_points and
  /// max_abs_coordinate (its offset into `out`).
  absl::StatusOr<CloudPtr> ReadCloud(const Job& job, std::chrono::steady_clock::time_point t0,
                                     MapSnapshot* out) const;
  /// Sets out->cache_path, and out->index and from_cache when that entry is valid for `hash` and
  /// `key`; counts the hit or the miss.
  void LookUpCache(const std::string& id, std::uint64_t hash, const std::string& key,
                   MapSnapshot* out);
  /// Builds out->index (progress 0.2 to 0.95; CANCELLED at shutdown) and writes it to
  /// out->cache_path when there is one (a failed write is only logged).
  absl::Status BuildIndex(const std::string& id, const Cloud& cloud, const AlignParams& align,
                          MapSnapshot* out);
  /// Opens the map's fused map (a failure is logged and kept in fusion_error), then records and
  /// settles the map READY with its sizes and load time.
  void SettleReady(const std::string& id, std::uint64_t hash, const Cloud& cloud,
                   std::chrono::steady_clock::time_point t0, MapSnapshot out);
  void SetProgress(const std::string& id, double progress);
  void Settle(const std::string& id, MapSnapshot done);

  const MapStoreOptions options_;
  Metrics* const metrics_;
  mutable std::mutex mu_;
  mutable std::condition_variable settled_cv_;
  std::condition_variable jobs_cv_;
  std::map<std::string, MapSnapshot> maps_;
  std::deque<Job> jobs_;
  bool stop_ = false;
  std::function<void()> on_change_;
  std::unique_ptr<FusedMaps> fused_;  ///< created before the loader starts, saved at destruction
  std::thread loader_;
};

/// The cache file of a map of content hash `hash` indexed with feature parameters `params_key`.
std::string CachePath(const std::string& cache_dir, std::uint64_t hash,
                      const std::string& params_key);

}  // namespace mapalign::server
