// Feature extraction for one side (map or sub-map): clean, voxelise, normals, key-points,
// descriptors.
#pragma once

#include <cstddef>
#include <functional>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/descriptors/descriptor_set.h"
#include "core/pipeline/options.h"
#include "core/types/alignment.h"

namespace mapalign {

/// The features of one side.
struct SideFeatures {
  CloudPtr cloud;          ///< cleaned, voxelised points (the descriptors' search surface)
  NormalCloudPtr normals;  ///< aligned with cloud
  DescriptorSet descriptors;
  std::size_t input_points = 0;
  std::size_t keypoints = 0;       ///< key-points or segments before descriptor filtering
  std::size_t ground_removed = 0;  ///< voxel points removed as ground (0 when off)
};

/// Runs the feature stages on `raw` (finite points only). `check` (optional) is called between
/// stages and stops with its status. Errors: INVALID_ARGUMENT for an empty or too small cloud.
absl::StatusOr<SideFeatures> ExtractFeatures(const Cloud& raw, const FeatureParams& params,
                                             StageTimings* timings = nullptr,
                                             const std::function<absl::Status()>& check = {});

/// The cleaned, voxelised cloud of ExtractFeatures' first stage. Errors as ExtractFeatures.
absl::StatusOr<CloudPtr> CleanAndVoxelise(const Cloud& raw, const FeatureParams& params);

}  // namespace mapalign
