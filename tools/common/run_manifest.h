// The run manifest written by `mapalign simulate` and read by `mapalign eval` (and by
// `mapalign-client localize --run`): one JSON file beside map.pcd and scans/. Shape in
// docs/evaluation.md; keep it stable.
#pragma once

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace mapalign::tools {

inline constexpr char kRunFormat[] = "mapalign-run";
inline constexpr int kRunVersion = 1;

/// One scan entry: file (relative to the manifest's folder) and poses.
struct ManifestScan {
  std::string file;
  Eigen::Isometry3d T_odom_scan = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d T_map_scan = Eigen::Isometry3d::Identity();  ///< ground truth
};

/// Everything a manifest says. Paths are as written (relative to the manifest's folder).
struct RunManifest {
  std::string scene;
  std::uint64_t seed = 0;
  std::string map = "map.pcd";
  Eigen::Vector3d map_offset = Eigen::Vector3d::Zero();  ///< file frame = map frame + offset [m]
  double scan_spacing = 0.8;                             ///< [m]
  Eigen::Isometry3d T_map_odom = Eigen::Isometry3d::Identity();
  std::vector<ManifestScan> scans;
  nlohmann::json extra = nlohmann::json::object();  ///< sensor and simulation parameters
};

/// The manifest as JSON.
nlohmann::json ManifestToJson(const RunManifest& m);

/// Writes the manifest to `path` (temporary file, then rename). Errors: INTERNAL.
absl::Status WriteManifest(const std::string& path, const RunManifest& m);

/// Reads and validates a manifest. Errors: NOT_FOUND, INVALID_ARGUMENT (not JSON, wrong format or
/// version, missing fields, a transform that is not 16 finite numbers of a rigid motion).
absl::StatusOr<RunManifest> ReadManifest(const std::string& path);

/// Parses 16 row-major numbers as a rigid transform. Errors: INVALID_ARGUMENT.
absl::StatusOr<Eigen::Isometry3d> IsometryFromJson(const nlohmann::json& j,
                                                   const std::string& what);

/// Exit code of the tool for a failed status (2: bad input, 1: internal), after one line on stderr.
int ReportFailure(const absl::Status& status);

}  // namespace mapalign::tools
