// The paper's 11 realizations (Gawel et al., Table I) and the product default, as named presets.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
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
absl::StatusOr<AlignOptions> MakePreset(std::string_view name, const PresetOverrides& overrides = {});

/// Copies threads and seed into every stage's parameters (call after editing them by hand).
void PropagateCommon(AlignOptions& options);

/// A short canonical text of the feature parameters (what a MapIndex depends on).
std::string FeatureParamsKey(const FeatureParams& params);

}  // namespace mapalign
