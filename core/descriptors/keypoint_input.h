// Input checks shared by the key-point descriptors (internal to core/descriptors).
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/cloud/cloud_types.h"

namespace mapalign::internal {

/// OK when surface and normals are non-empty and aligned, keypoints index into surface, radius > 0.
inline absl::Status CheckKeypointInput(std::string_view what, const CloudConstPtr& surface,
                                       const NormalCloudConstPtr& normals,
                                       const std::vector<int>& keypoints, double radius) {
  if (surface == nullptr || surface->empty()) {
    return absl::InvalidArgumentError(absl::StrCat(std::string(what), ": empty surface"));
  }
  if (normals == nullptr || normals->size() != surface->size()) {
    return absl::InvalidArgumentError(
        absl::StrCat(std::string(what), ": normals do not match the surface"));
  }
  if (!(radius > 0))
    return absl::InvalidArgumentError(absl::StrCat(std::string(what), ": radius must be > 0"));
  for (int k : keypoints) {
    if (k < 0 || static_cast<std::size_t>(k) >= surface->size()) {
      return absl::InvalidArgumentError(
          absl::StrCat(std::string(what), ": key-point index out of range"));
    }
  }
  return absl::OkStatus();
}

}  // namespace mapalign::internal
