// The JSON shape of a registration result (a contract: mapalign register and mapalign-client align
// print it, other tools read it; see ../shared/ARCHITECTURE.md).
#pragma once

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <string>

#include "core/pipeline/aligner.h"

namespace mapalign::tools {

/// Row-major 16 numbers of a transform.
nlohmann::json MatrixToJson(const Eigen::Isometry3d& T);

/// A stage's times [ms] by name: preprocessing, keypoints, ..., refinement, total.
nlohmann::json TimingsToJson(const StageTimings& t);

/// Row-major 36 numbers of a hypothesis's covariance (Hypothesis::covariance), or null without one.
nlohmann::json CovarianceToJson(const Hypothesis& h);

/// One hypothesis as in ResultToJson's list, its pose (`pose`, already in the caller's frame)
/// under `pose_key` ("T_map_submap"; Localize updates: "T_map_odom").
nlohmann::json HypothesisToJson(const Hypothesis& h, const std::string& pose_key,
                                const Eigen::Isometry3d& pose);

/// "std x 0.031 y 0.040 z 0.012 m, roll 0.10 pitch 0.12 yaw 0.30 deg" (the square roots of the
/// covariance's diagonal), or "std unknown" without one.
std::string StdDevText(const Hypothesis& h);

/// The text of hypothesis `rank` (1-based) at `pose` (the caller's frame): its probability and
/// evidence, the 4x4 matrix and StdDevText, one line each (mapalign register, mapalign-client).
std::string HypothesisText(std::size_t rank, const Hypothesis& h, const Eigen::Isometry3d& pose);

/// {"hypotheses": [...], "timings_ms": {...}, "preset": ..., "diagnostics": {...}}; transforms are
/// mapped into the files' frames: T_file = Translate(map_offset) * T * Translate(-submap_offset).
nlohmann::json ResultToJson(const AlignResult& result, const std::string& preset,
                            const Eigen::Vector3d& map_offset = Eigen::Vector3d::Zero(),
                            const Eigen::Vector3d& submap_offset = Eigen::Vector3d::Zero());

/// T_file_map_file_submap from a T_map_submap of recentred clouds.
Eigen::Isometry3d ToFileFrame(const Eigen::Isometry3d& T_map_submap,
                              const Eigen::Vector3d& map_offset,
                              const Eigen::Vector3d& submap_offset);

}  // namespace mapalign::tools
