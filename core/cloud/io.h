// Reading point clouds from PCD, PLY and uncompressed LAS files, with validation.
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <string>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"

namespace mapalign {

/// Length unit of a LAS file's coordinates (LAS carries no unit field).
enum class LengthUnit { kMetres, kFeet };

/// Options for LoadCloud.
struct LoadOptions {
  LengthUnit las_units =
      LengthUnit::kMetres;  ///< unit of LAS coordinates; feet are scaled by 0.3048
  /// Coordinates whose bounding-box centre is farther than this from the origin are recentred in
  /// double precision before conversion to float. [m]
  double recentre_threshold = 1000.0;
};

/// A cloud loaded from a file: p_file = p_cloud + offset (offset in metres, in double precision).
struct LoadedCloud {
  CloudPtr cloud;                                    ///< finite points only, in metres
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  ///< added back to get file coordinates [m]
  std::size_t points_read = 0;                       ///< points in the file
  std::size_t dropped_nonfinite = 0;                 ///< NaN/Inf points removed
};

/// Loads a .pcd, .ply or .las file (by extension, case-insensitive); drops non-finite points.
/// Errors: NOT_FOUND (missing), INVALID_ARGUMENT (unknown extension, corrupt, or no finite point).
absl::StatusOr<LoadedCloud> LoadCloud(const std::string& path, const LoadOptions& options = {});

/// Returns a copy of `cloud` without NaN/Inf points; `dropped` (optional) receives the count
/// removed.
CloudPtr RemoveNonFinite(const Cloud& cloud, std::size_t* dropped = nullptr);

/// Writes `cloud` as a binary PCD file. Errors: INTERNAL when the file cannot be written.
absl::Status SavePcd(const std::string& path, const Cloud& cloud);

}  // namespace mapalign
