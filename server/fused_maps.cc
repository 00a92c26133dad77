#include "server/fused_maps.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <vector>

#include "absl/strings/str_format.h"

namespace mapalign::server {

std::string FusedMaps::SnapshotPath(const std::string& cache_dir, const std::string& id,
                                    std::uint64_t hash, double resolution) {
  // Ids are [A-Za-z0-9._-]{1,64} (MapStore::ValidateId): safe in a file name.
  return (std::filesystem::path(cache_dir) /
          absl::StrFormat("fused-%s-%016x-%dmm.fmap", id, hash,
                          static_cast<int>(std::lround(resolution * 1000.0))))
      .string();
}

FusedMaps::FusedMaps(std::string cache_dir, FusionOptions options)
    : cache_dir_(std::move(cache_dir)), options_(std::move(options)) {
  if (!cache_dir_.empty() && options_.snapshot_interval_s > 0) {
    saver_ = std::thread([this] { Loop(); });
  }
}

FusedMaps::~FusedMaps() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (saver_.joinable()) saver_.join();
  if (absl::Status s = SaveChanged(); !s.ok()) {
    spdlog::error("fused maps: final snapshot failed: {}", std::string(s.message()));
  }
}

void FusedMaps::Loop() {
  const auto interval = std::chrono::duration<double>(options_.snapshot_interval_s);
  std::unique_lock<std::mutex> lock(mu_);
  while (!stop_) {
    if (cv_.wait_for(lock, interval, [this] { return stop_; })) break;
    lock.unlock();
    SaveChanged().IgnoreError();  // logged inside; retried next interval
    lock.lock();
  }
}

absl::StatusOr<std::shared_ptr<FusedMap>> FusedMaps::Open(const std::string& id,
                                                          std::uint64_t content_hash,
                                                          const Cloud& uav_map,
                                                          bool* from_snapshot) {
  if (from_snapshot != nullptr) *from_snapshot = false;
  const auto t0 = std::chrono::steady_clock::now();
  std::string path;
  std::shared_ptr<FusedMap> map;
  if (!cache_dir_.empty()) {
    path = SnapshotPath(cache_dir_, id, content_hash, options_.map.resolution);
    std::error_code ec;
    if (std::filesystem::exists(path, ec)) {
      auto loaded = FusedMap::LoadSnapshot(path);
      if (!loaded.ok()) {
        spdlog::warn("map_id={} fused snapshot {} unusable, rebuilding from the UAV map: {}", id,
                     path, std::string(loaded.status().message()));
      } else if ((*loaded)->base_hash() != content_hash) {
        spdlog::warn("map_id={} fused snapshot {} is of other map content, rebuilding", id, path);
      } else {
        map = std::move(*loaded);
        if (from_snapshot != nullptr) *from_snapshot = true;
      }
    }
  }
  if (map == nullptr) {
    auto built = FusedMap::Create(uav_map, options_.map, content_hash);
    if (!built.ok()) return built.status();
    map = std::move(*built);
  }
  const FusedMapStats st = map->Stats();
  spdlog::info(
      "map_id={} fused map ready: from_snapshot={} version={} resolution={} leaves={} "
      "robot_voxels={} ms={:.0f}",
      id, from_snapshot != nullptr && *from_snapshot, st.version, st.resolution, st.leaf_nodes,
      st.robot_voxels,
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  {
    std::lock_guard<std::mutex> lock(mu_);
    // Saved once it changes: an unchanged base is rebuilt in well under a second, and a replica
    // that does not write this map (--fusion-maps) never overwrites the owner's snapshot.
    maps_[id] = Entry{map, path, st.version};
  }
  return map;
}

absl::Status FusedMaps::SaveChanged() {
  std::lock_guard<std::mutex> save_lock(save_mu_);
  std::vector<std::pair<std::string, Entry>> todo;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, e] : maps_) {
      if (!e.path.empty() && e.map->version() != e.saved_version) todo.emplace_back(id, e);
    }
  }
  absl::Status first;
  if (!todo.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(cache_dir_, ec);
  }
  for (auto& [id, e] : todo) {
    const std::uint64_t version = e.map->version();
    const auto t0 = std::chrono::steady_clock::now();
    absl::Status s = e.map->SaveSnapshot(e.path);
    if (!s.ok()) {
      spdlog::error("map_id={} cannot save fused snapshot: {}", id, std::string(s.message()));
      if (first.ok()) first = s;
      continue;
    }
    spdlog::info(
        "map_id={} fused snapshot saved: version={} path={} ms={:.0f}", id, version, e.path,
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    std::lock_guard<std::mutex> lock(mu_);
    auto it = maps_.find(id);
    // The snapshot holds at least `version` (a concurrent update may be in it as well).
    if (it != maps_.end() && it->second.map == e.map) it->second.saved_version = version;
  }
  return first;
}

}  // namespace mapalign::server
