// The map side of registration, computed once per UAV map and reused for any number of sub-maps.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "core/descriptors/descriptor_set.h"
#include "core/matching/matcher.h"
#include "core/pipeline/extract.h"
#include "core/pipeline/options.h"
#include "core/refine/icp.h"

namespace mapalign {

/// Facts about a built index.
struct MapIndexInfo {
  std::string preset;              ///< preset whose feature parameters built it
  std::string params_key;          ///< FeatureParamsKey of those parameters
  double voxel_size = 0.0;         ///< working voxel size it was built with [m]
  double descriptor_radius = 0.0;  ///< descriptor support radius it was built with [m]
  std::uint64_t content_hash = 0;  ///< FNV-1a of the input points (what the map was)
  std::size_t input_points = 0;
  std::size_t voxel_points = 0;
  std::size_t keypoints = 0;
  std::size_t descriptors = 0;
  StageTimings build_timings;  ///< how long the map side took to compute [ms]
  double bev_cell = 0.0;       ///< the cross-view grid's cell [m]; 0: the index has no grid
  /// Share of the map's finite normals within 30 deg of horizontal (walls, trunks, fronts), from
  /// the index's normals (computed on build and on load, not stored): low for a map seen from
  /// above (CrossViewParams::top_down_vertical_share).
  double vertical_share = 0.0;
};

/// Map points, normals, descriptors, their FLANN index and the ICP surface. Immutable once built
/// (a loaded index builds its descriptor index on first use); copies share state and are safe to
/// use from several threads.
class MapIndex {
 public:
  /// Computes the map side of `params` for `map` (finite points; threads and seed as
  /// WithCommonSettings). `check_continue` (optional) is called between stages and stops the
  /// build with its status. Errors as ExtractFeatures, and INVALID_ARGUMENT when the map yields no
  /// descriptor.
  static absl::StatusOr<MapIndex> Build(const Cloud& map, const AlignParams& params,
                                        const std::function<absl::Status()>& check_continue = {});

  /// Writes the index to `path` atomically (temporary file, flush, rename) with a checksum.
  /// Errors: INTERNAL when it cannot be written.
  absl::Status Save(const std::string& path) const;

  /// Reads an index written by Save; its descriptor index is built on first use (WarmUp builds it
  /// now). Errors: NOT_FOUND when missing; DATA_LOSS when the file is
  /// truncated, corrupt or of another format version.
  static absl::StatusOr<MapIndex> Load(const std::string& path);

  const MapIndexInfo& info() const;
  const SideFeatures& features() const;
  /// FLANN's index over the descriptors; of a loaded index, built on the first call (the k-means
  /// tree: seconds on a large map; the same tree whichever thread builds it, and concurrent
  /// callers wait for the one build). Errors: DescriptorIndex::Build's, FAILED_PRECONDITION for an
  /// empty MapIndex.
  absl::StatusOr<const DescriptorIndex*> descriptor_index() const;
  /// Builds now what is otherwise built on first use (the descriptor index). Errors: as
  /// descriptor_index.
  absl::Status WarmUp() const;
  const MapSurface& surface() const;
  /// The cross-view grid (CrossViewParams), or null when built with CrossViewMode::kOff.
  const BevMap* bev() const;

  /// FNV-1a 64-bit hash of a cloud's coordinates (the cache key of a map's content).
  static std::uint64_t HashCloud(const Cloud& cloud);

 private:
  struct State;
  static absl::StatusOr<MapIndex> FromFeatures(SideFeatures features, MapIndexInfo info,
                                               std::optional<BevMap> bev);
  std::shared_ptr<const State> state_;
};

}  // namespace mapalign
