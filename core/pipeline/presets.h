// The paper's 11 realizations (Gawel et al., Table I) and the product default, as named presets.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/pipeline/options.h"

namespace mapalign {

/// Parameters that override what a preset derives from the voxel size (0 or negative: derived).
struct PresetOverrides {
  double voxel_size = 0.0;         ///< [m]; 0: the preset's default voxel
  double descriptor_radius = 0.0;  ///< [m]; 0: 5 x voxel
  int threads = 0;
  std::uint64_t seed = 42;
};

/// Names of all presets: "default", then the paper's 11 in the paper's order.
const std::vector<std::string>& PresetNames();

/// Options of preset `name` with every radius derived from the working voxel size.
/// Errors: INVALID_ARGUMENT for an unknown name or a non-positive voxel size.
absl::StatusOr<AlignParams> MakePreset(std::string_view name,
                                       const PresetOverrides& overrides = {});

/// How the working voxel is chosen from a map when none is given: the map's median point spacing
/// times spacing_factor, within [min(min_voxel, extent / extent_cells), max_voxel], where extent
/// is the map's largest 5-95 % percentile range over x, y, z. A working voxel finer than the
/// map's own sampling leaves the sub-map denser than the map, so their descriptors and ICP
/// residuals disagree; one much coarser than a small scene (a room) leaves too few points. Every
/// radius of a preset derives from the voxel, so the descriptors' support scales with it.
struct VoxelChoiceParams {
  double min_voxel = 0.25;      ///< the presets' default voxel; the finest chosen on large maps [m]
  double spacing_factor = 1.0;  ///< voxel = factor x the map's median point spacing
  double extent_cells = 64.0;   ///< small maps: at least this many voxels across
  double max_voxel = 2.0;       ///< [m]
};

/// The working voxel for `map` (VoxelChoiceParams). Errors: INVALID_ARGUMENT for a map with
/// fewer than two distinct finite points or bad params.
absl::StatusOr<double> ChooseVoxelSize(const Cloud& map, const VoxelChoiceParams& params = {});

/// MakePreset for `map`: when overrides.voxel_size is 0 the voxel is chosen from the map
/// (ChooseVoxelSize), else it is the one given. Errors: as MakePreset and ChooseVoxelSize.
absl::StatusOr<AlignParams> MakePresetForMap(std::string_view name, const Cloud& map,
                                             PresetOverrides overrides = {},
                                             const VoxelChoiceParams& choice = {});

/// `params` with its threads and seed in every stage's parameters: what Align and MapIndex::Build
/// run with (so a caller sets them once, at the top), and what a caller who runs the stages of
/// core/pipeline/stages.h by hand should pass them.
AlignParams WithCommonSettings(AlignParams params);

/// A short canonical text of the feature parameters (what a MapIndex depends on).
std::string FeatureParamsKey(const FeatureParams& params);

}  // namespace mapalign
