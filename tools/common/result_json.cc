#include "tools/common/result_json.h"

#include <cmath>
#include <cstdio>

namespace mapalign::tools {

nlohmann::json MatrixToJson(const Eigen::Isometry3d& T) {
  nlohmann::json m = nlohmann::json::array();
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) m.push_back(T.matrix()(r, c));
  }
  return m;
}

Eigen::Isometry3d ToFileFrame(const Eigen::Isometry3d& T_map_submap,
                              const Eigen::Vector3d& map_offset,
                              const Eigen::Vector3d& submap_offset) {
  return Eigen::Translation3d(map_offset) * T_map_submap * Eigen::Translation3d(-submap_offset);
}

nlohmann::json CovarianceToJson(const Hypothesis& h) {
  if (!h.has_covariance) return nullptr;
  nlohmann::json out = nlohmann::json::array();
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) out.push_back(h.covariance(r, c));
  }
  return out;
}

std::string StdDevText(const Hypothesis& h) {
  if (!h.has_covariance) return "std unknown";
  const Eigen::Matrix<double, 6, 1> s = h.covariance.diagonal().cwiseMax(0.0).cwiseSqrt();
  const double deg = 180.0 / M_PI;
  char buf[160];
  std::snprintf(buf, sizeof buf, "std x %.3f y %.3f z %.3f m, roll %.2f pitch %.2f yaw %.2f deg",
                s(0), s(1), s(2), s(3) * deg, s(4) * deg, s(5) * deg);
  return buf;
}

std::string HypothesisText(std::size_t rank, const Hypothesis& h, const Eigen::Isometry3d& T) {
  char line[256];
  std::snprintf(line, sizeof line,
                "#%zu probability %.3f (%s; inliers %d, fitness %.3f, agreement %.3f, structure "
                "%.3f, rmse %.3f m)\n",
                rank, h.confidence, h.from_grid ? "grid" : "descriptors", h.inliers, h.fitness,
                h.agreement, h.structure, h.rmse);
  std::string out = line;
  if (h.settled) out += "   settled: its best answer stayed put over the session's alignments\n";
  for (int row = 0; row < 4; ++row) {
    std::snprintf(line, sizeof line, "   %12.6f %12.6f %12.6f %14.6f\n", T(row, 0), T(row, 1),
                  T(row, 2), T(row, 3));
    out += line;
  }
  return out + "   " + StdDevText(h) + "\n";
}

nlohmann::json HypothesisToJson(const Hypothesis& h, const std::string& pose_key,
                                const Eigen::Isometry3d& pose) {
  nlohmann::json j = {{pose_key, MatrixToJson(pose)},
                      {"confidence", h.confidence},
                      {"inliers", h.inliers},
                      {"fitness", h.fitness},
                      {"structure", h.structure},
                      {"agreement", h.agreement},
                      {"rmse", h.rmse},
                      {"source", h.from_grid ? "grid" : "descriptors"},
                      {"grid_score", h.grid_score},
                      {"plane_fitness", h.plane_fitness},
                      {"above_top", h.above_top},
                      {"above_top_support", h.above_top_support},
                      {"covariance", CovarianceToJson(h)}};
  if (h.settled) j["settled"] = true;  // Localize only
  return j;
}

nlohmann::json TimingsToJson(const StageTimings& t) {
  return {{"preprocessing", t.preprocessing},
          {"keypoints", t.keypoints},
          {"descriptors", t.descriptors},
          {"matching", t.matching},
          {"estimation", t.estimation},
          {"refinement", t.refinement},
          {"total", t.total}};
}

nlohmann::json ResultToJson(const AlignResult& result, const std::string& preset,
                            const Eigen::Vector3d& map_offset,
                            const Eigen::Vector3d& submap_offset) {
  nlohmann::json hyps = nlohmann::json::array();
  for (const auto& h : result.hypotheses) {
    hyps.push_back(HypothesisToJson(h, "T_map_submap",
                                    ToFileFrame(h.T_map_submap, map_offset, submap_offset)));
  }
  const AlignDiagnostics& d = result.diagnostics;
  return {{"hypotheses", hyps},
          {"timings_ms", TimingsToJson(result.timings_ms)},
          {"preset", preset},
          {"diagnostics",
           {{"submap_points", d.submap_points},
            {"voxel_points", d.voxel_points},
            {"keypoints", d.keypoints},
            {"descriptors", d.descriptors},
            {"correspondences", d.correspondences},
            {"overlap_distance", d.overlap_distance},
            {"least_above_top", d.least_above_top},
            {"candidates", d.candidates},
            {"duplicate_candidates", d.duplicate_candidates},
            {"grid_candidates", d.grid_candidates},
            {"grid_refined", d.grid_refined},
            {"descriptors_skipped", d.descriptors_skipped},
            {"submap_vertical_share", d.submap_vertical_share},
            {"gravity_estimated", d.gravity_estimated},
            {"gravity_tilt_deg", d.gravity_tilt * 180.0 / M_PI}}}};
}

}  // namespace mapalign::tools
