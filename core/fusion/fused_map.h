// The fused map: an OctoMap occupancy octree per UAV map (Hornung et al., "OctoMap: an efficient
// probabilistic 3D mapping framework based on octrees", Auton. Robots 2013), initialised from the
// UAV map as a static prior and extended by the scans of robots whose localisation is accepted
// (Gawel et al., Sec. III-D: the UAV map is the base of a unified OctoMap that the UGV's LiDAR
// extends). Robot scans are ray cast from their sensor origins, so free space is carved and
// changes (an obstacle that moved) show.
//
// Sources: every voxel a robot scan hit (an endpoint) is remembered in a key set; an occupied voxel
// outside that set holds UAV evidence only. A voxel carved free leaves the set.
//
// Frames: the octree lives in the map frame of the MapIndex (the recentred frame of the map file:
// p_file = p_map + offset). Thread-safety: any number of readers, one writer at a time
// (std::shared_mutex); listeners are called after each update, outside the map's lock.
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <string>
#include <unordered_set>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"

namespace octomap {
class OcTree;
class KeyRay;
}  // namespace octomap

namespace mapalign {

/// Parameters of a fused map. Occupancy values are probabilities in (0,1), stored as log-odds.
struct FusedMapParams {
  double resolution = 0.2;    ///< voxel edge [m]
  double prob_hit = 0.7;      ///< occupancy after one endpoint in a voxel (OctoMap's default)
  double prob_miss = 0.4;     ///< occupancy after one ray through a voxel (OctoMap's default)
  double clamp_min = 0.1192;  ///< lower clamp of a voxel's occupancy (OctoMap's default)
  double clamp_max = 0.971;   ///< upper clamp (OctoMap's default)
  /// Prior occupancy of a voxel holding UAV map points. 0.8 (log-odds 1.39) needs four robot
  /// rays through a voxel, with no robot endpoint in it, to turn it free: one stray ray does not
  /// erase the base map, a robot that drove past a moved obstacle does.
  double uav_prior = 0.8;
  /// Rays are cast at most this far from the sensor; farther endpoints only carve free space up
  /// to this range [m]. <= 0: unlimited.
  double max_range = 40.0;
  /// Free space is carved up to this distance before each endpoint [m]. OctoMap carves the whole
  /// ray, and rays that graze the ground they end on then erode it (a ray ending 3 m away from a
  /// sensor 0.8 m up crosses the ground's voxel layer for ~0.4 m); obstacles are still carved by
  /// rays that end farther behind them. 0: OctoMap's behaviour.
  double free_margin = 0.5;
  /// Merge a scan's endpoints per voxel before casting (as OctoMap's discretised update): one ray
  /// per occupied voxel instead of one per point, much faster for dense scans.
  bool discretize = true;
  std::size_t history = 1024;  ///< updates kept for UpdatesSince
};

/// One update of a fused map.
struct FusionUpdate {
  std::uint64_t version = 0;  ///< the map's version after the update
  /// Every voxel whose occupancy may have changed lies in this box (map frame) [m]; empty for an
  /// update that changed nothing.
  Eigen::AlignedBox3d changed;
  std::size_t points = 0;          ///< scan points inserted
  std::size_t free_cells = 0;      ///< voxels a ray passed through
  std::size_t occupied_cells = 0;  ///< voxels with an endpoint
  double insert_ms = 0.0;          ///< time spent inserting [ms]
};

/// Sizes and identity of a fused map at one version.
struct FusedMapStats {
  std::uint64_t version = 0;  ///< grows by one with every update
  std::uint64_t uid = 0;      ///< random id of this map's history: versions compare within one uid
  std::uint64_t base_hash = 0;  ///< content hash of the UAV map it was built from
  double resolution = 0.0;      ///< [m]
  std::size_t leaf_nodes = 0;   ///< leaves of the octree (occupied and free)
  std::size_t occupied_leaves = 0;
  std::size_t robot_voxels = 0;  ///< occupied or not, voxels a robot scan hit and not carved since
  std::size_t uav_points = 0;    ///< UAV map points the base was built from
  Eigen::AlignedBox3d bounds;    ///< metric extent of the octree (map frame) [m]; empty if empty
};

/// One serialised OctoMap (.bt) and what it holds.
struct BtBlob {
  std::string bytes;          ///< OctoMap binary (.bt) file contents
  std::uint64_t version = 0;  ///< of the map it was cut from
  std::uint64_t uid = 0;
  std::size_t leaf_nodes = 0;  ///< leaves of the serialised tree (octomap::OcTree::readBinary gives
                               ///< the same count)
  Eigen::AlignedBox3d box;     ///< the requested box, or the map's bounds [m]
  std::size_t robot_voxels = 0;  ///< of the whole map (see FusedMapStats)
};

/// Voxel keys as a 64-bit number: x | y << 16 | z << 32 (OctoMap keys, 16 bits per axis).
using VoxelKeySet = std::unordered_set<std::uint64_t>;

/// What a reader sees, valid during FusedMap::Read only.
struct FusedMapView {
  const octomap::OcTree& tree;
  const VoxelKeySet& robot;  ///< voxels hit by robot scans
  std::uint64_t version;
};

class FusedMap {
 public:
  /// Builds the base from the UAV map's points (map frame): every voxel holding a point gets
  /// occupancy `params.uav_prior` (no ray casting: an aerial map has no sensor origin per point).
  /// `base_hash` identifies the UAV map (kept in snapshots). Errors: INVALID_ARGUMENT for bad
  /// parameters, an empty map or a map beyond the octree's range (+-32768 voxels from the origin).
  static absl::StatusOr<std::unique_ptr<FusedMap>> Create(const Cloud& uav_map,
                                                          const FusedMapParams& params = {},
                                                          std::uint64_t base_hash = 0);
  /// Reads a snapshot written by SaveSnapshot. Errors: NOT_FOUND (no file), DATA_LOSS (checksum
  /// mismatch, truncated or malformed file), INVALID_ARGUMENT (not a fused-map snapshot).
  static absl::StatusOr<std::unique_ptr<FusedMap>> LoadSnapshot(const std::string& path);
  ~FusedMap();
  FusedMap(const FusedMap&) = delete;
  FusedMap& operator=(const FusedMap&) = delete;

  /// Inserts one scan (points in the sensor frame) seen from pose T_map_sensor: rays from the
  /// sensor origin carve free space, endpoints become occupied and robot-sourced. The version
  /// grows by one. Errors: INVALID_ARGUMENT for no finite point or a sensor origin beyond the
  /// octree's range (points beyond it are skipped).
  absl::StatusOr<FusionUpdate> InsertScan(const Cloud& points_sensor,
                                          const Eigen::Isometry3d& T_map_sensor);

  /// Writes the whole state (log-odds tree, robot voxels, version, uid, parameters) to `path`
  /// atomically (temporary file, fsync, rename), with an FNV-1a 64 checksum. Errors: INTERNAL when
  /// the file cannot be written.
  absl::Status SaveSnapshot(const std::string& path) const;

  /// The map, or the voxels of `box` (map frame; voxels whose centre is inside), as an OctoMap
  /// .bt file. Errors: INVALID_ARGUMENT for an empty or non-finite box.
  absl::StatusOr<BtBlob> SerializeBt(const std::optional<Eigen::AlignedBox3d>& box = {}) const;

  /// A new tree holding the voxels of `box` whose centre lies inside (coarse leaves entirely
  /// inside are kept whole). Errors: INVALID_ARGUMENT for an empty or non-finite box.
  absl::StatusOr<std::unique_ptr<octomap::OcTree>> ExtractBox(const Eigen::AlignedBox3d& box) const;

  /// Calls `fn` with the tree, the robot voxels and the version under the readers' lock (`fn`
  /// must not call this map).
  void Read(const std::function<void(const FusedMapView& view)>& fn) const;

  /// Sizes and identity now.
  FusedMapStats Stats() const;
  std::uint64_t version() const;
  std::uint64_t uid() const { return uid_; }
  std::uint64_t base_hash() const { return base_hash_; }
  const FusedMapParams& params() const { return params_; }

  /// Updates after `version` that are still in the history, oldest first.
  std::vector<FusionUpdate> UpdatesSince(std::uint64_t version) const;

  /// Registers `fn`, called after every update (from the updating thread). Returns its id.
  int AddListener(std::function<void(const FusionUpdate&)> fn);
  /// Unregisters a listener; once it returns, `fn` is not running and will not be called again.
  /// Must not be called from a listener.
  void RemoveListener(int id);

 private:
  FusedMap(const FusedMapParams& params, std::uint64_t base_hash);

  const FusedMapParams params_;
  const std::uint64_t base_hash_;
  std::uint64_t uid_ = 0;
  mutable std::shared_mutex mu_;
  std::unique_ptr<octomap::OcTree> tree_;    // guarded by mu_
  std::unique_ptr<octomap::KeyRay> keyray_;  // ray scratch, guarded by mu_ (writer)
  VoxelKeySet robot_;                        // guarded by mu_
  std::uint64_t version_ = 1;                // guarded by mu_
  std::size_t uav_points_ = 0;
  std::vector<FusionUpdate> history_;  // guarded by mu_ (ring, oldest first after rotation)
  mutable std::mutex listeners_mu_;
  std::map<int, std::function<void(const FusionUpdate&)>> listeners_;
  int next_listener_ = 1;
};

/// The voxel key number of an OctoMap key (see VoxelKeySet).
std::uint64_t PackVoxelKey(std::uint16_t x, std::uint16_t y, std::uint16_t z);

}  // namespace mapalign
