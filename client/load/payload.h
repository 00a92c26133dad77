// mapalign-load's payloads: every message a call sends, built once and shared read-only between
// calls (from the --submap file, cropped to each --points, or a generated scene).
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <vector>

#include "absl/status/statusor.h"
#include "client/load/flags.h"
#include "mapalign/v1/mapalign.pb.h"

namespace mapalign::load {

/// The messages of one sub-map.
struct Payload {
  std::size_t points = 0;                            ///< in the sub-map
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // LoadCloud's recentring of the file
  v1::AlignParams params;  ///< every call's (Align and Localize): --preset, --voxel-size, --grid
  std::vector<v1::AlignRequest> align;     // header, then chunks
  std::vector<v1::LocalizeRequest> scans;  // one message per scan (identity odometry)
};

/// One payload per --points size (or the whole --submap). Errors: those of LoadCloud;
/// INVALID_ARGUMENT for a sub-map over kMaxPoints or a --points size larger than it.
absl::StatusOr<std::vector<Payload>> MakePayloads(const RunOptions& o);

}  // namespace mapalign::load
