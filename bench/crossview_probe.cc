// Cross-view diagnostics for one sub-map with a known pose: how the grid search and the 3-D
// pre-score rank the right pose among the search's candidates, and how the grids agree at it.
// It repeats the steps of Align's grid path (default preset: gravity from the sub-map, the search,
// ICP's first and wide passes, the 3-D pre-score) outside Align, so that each score can be printed
// per candidate. Every candidate gets both passes here (Align gives the wide pass only to the best
// CrossViewParams::wide_candidates after the first), without Align's trust region and early stops:
// it ranks every candidate as the wide pass would leave it. A diagnostic for docs/evaluation.md,
// not a benchmark of speed.
//
// usage: mapalign_crossview_probe MAP_INDEX SUBMAP.pcd TRUTH.json
//   MAP_INDEX: from `mapalign index --map M --out FILE` (default preset, grid on);
//   SUBMAP, TRUTH: from `mapalign submap --run R --scans K --out S --truth-out T`.
// Prints one line per candidate (grid rank, grid score, error of the pose at the sub-map's
// centroid, 3-D pre-score after ICP's first and wide passes and its rank), then the grid agreement
// at the true pose.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numeric>
#include <string>
#include <vector>

#include "core/cloud/io.h"
#include "core/crossview/bev.h"
#include "core/crossview/gravity.h"
#include "core/eval/metrics.h"
#include "core/pipeline/extract.h"
#include "core/pipeline/map_index.h"
#include "core/pipeline/presets.h"
#include "core/refine/icp.h"

namespace {

using mapalign::Cloud;

constexpr double kDeg = 180.0 / M_PI;

// Every n-th point, about `count` in all.
Cloud Thin(const Cloud& c, std::size_t count) {
  Cloud out;
  const std::size_t step = std::max<std::size_t>(1, c.size() / count);
  for (std::size_t i = 0; i < c.size(); i += step) out.push_back(c[i]);
  return out;
}

int Run(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s MAP_INDEX SUBMAP TRUTH.json\n", argv[0]);
    return 2;
  }
  auto index = mapalign::MapIndex::Load(argv[1]);
  if (!index.ok() || index->bev() == nullptr) {
    std::fprintf(
        stderr, "map index: %s\n",
        index.ok() ? "no grid (index it with the grid on)" : index.status().ToString().c_str());
    return 2;
  }
  auto sub = mapalign::LoadCloud(argv[2]);
  if (!sub.ok()) {
    std::fprintf(stderr, "sub-map: %s\n", sub.status().ToString().c_str());
    return 2;
  }
  std::ifstream tf(argv[3]);
  const nlohmann::json truth_json = nlohmann::json::parse(tf, nullptr, false);
  if (truth_json.is_discarded() || !truth_json.contains("T_map_submap") ||
      truth_json["T_map_submap"].size() != 16) {
    std::fprintf(stderr, "truth: expected {\"T_map_submap\": [16 numbers]}\n");
    return 2;
  }
  Eigen::Matrix4d M;
  for (int i = 0; i < 16; ++i) M(i / 4, i % 4) = truth_json["T_map_submap"][i].get<double>();
  const Eigen::Isometry3d truth(M);

  auto options = mapalign::MakePreset("default");
  if (!options.ok()) return 1;
  auto geometry = mapalign::CleanAndVoxelise(*sub->cloud, options->features);
  if (!geometry.ok()) return 1;
  const Cloud& geo = **geometry;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& p : geo.points) centroid += p.getVector3fMap().cast<double>();
  centroid /= static_cast<double>(geo.size());

  auto gravity = mapalign::EstimateGravity(geo, options->crossview.gravity);
  if (!gravity.ok()) {
    std::fprintf(stderr, "gravity: %s\n", gravity.status().ToString().c_str());
    return 1;
  }
  const Eigen::Vector3d true_up = truth.linear().transpose() * Eigen::Vector3d::UnitZ();
  std::printf("gravity error %.2f deg (ground only %.2f deg)\n",
              std::acos(std::clamp(gravity->up.dot(true_up), -1.0, 1.0)) * kDeg,
              std::acos(std::clamp(gravity->up_ground.dot(true_up), -1.0, 1.0)) * kDeg);

  const Eigen::Matrix3d R =
      Eigen::Quaterniond::FromTwoVectors(gravity->up, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  Cloud aligned;
  for (const auto& p : geo.points) {
    auto q = p;
    q.getVector3fMap() = (R * p.getVector3fMap().cast<double>()).cast<float>();
    aligned.push_back(q);
  }
  const Eigen::Vector3d centre = R * centroid;
  auto bev_sub = mapalign::PrepareBevSubmap(*index->bev(), aligned, centre);
  if (!bev_sub.ok()) {
    std::fprintf(stderr, "grid: %s\n", bev_sub.status().ToString().c_str());
    return 1;
  }
  mapalign::BevSearchParams sp = options->crossview.search;
  sp.candidates = std::max(sp.candidates, options->crossview.prescore_candidates);
  auto candidates = mapalign::SearchBev(*index->bev(), *bev_sub, sp);
  if (!candidates.ok()) return 1;

  // The product's first and wide ICP passes and the 3-D pre-score of each candidate.
  const double cell = index->info().bev_cell;
  const Cloud probe = Thin(geo, 500);
  mapalign::IcpParams pre = options->icp;
  pre.max_correspondence_distance =
      std::max(pre.max_correspondence_distance, options->crossview.icp_distance_cells * cell);
  pre.fine_correspondence_distance = 0.0;
  pre.point_to_plane = false;
  const auto& hp = options->hypotheses;
  struct Row {
    int grid_rank;
    double grid_score, e_t, e_r, prescore;
    bool right;
  };
  std::vector<Row> rows;
  Eigen::Isometry3d R_iso = Eigen::Isometry3d::Identity();
  R_iso.linear() = R;
  for (std::size_t i = 0; i < candidates->size(); ++i) {
    const Eigen::Isometry3d T = (*candidates)[i].T_map_aligned * R_iso;
    auto refined = index->surface().Refine(probe, T, pre);
    Eigen::Isometry3d Tr = refined.ok() ? refined->T_target_source : T;
    mapalign::IcpParams wide = options->icp;
    wide.fine_correspondence_distance = 0.0;
    if (auto w = index->surface().Refine(probe, Tr, wide); w.ok()) Tr = w->T_target_source;
    const auto o = index->surface().Score(probe, Tr, hp.overlap_distance, hp.near_factor);
    const mapalign::PoseError e = mapalign::ComputePoseErrorAt(T, truth, centroid);
    rows.push_back({static_cast<int>(i) + 1, (*candidates)[i].score, e.translation,
                    e.rotation * kDeg, o.plane_overlap, mapalign::IsSuccess(e, 3.0, 5.0 / kDeg)});
  }
  std::vector<int> by_prescore(rows.size());
  std::iota(by_prescore.begin(), by_prescore.end(), 0);
  std::stable_sort(by_prescore.begin(), by_prescore.end(),
                   [&](int a, int b) { return rows[a].prescore > rows[b].prescore; });
  std::vector<int> prescore_rank(rows.size());
  for (std::size_t r = 0; r < by_prescore.size(); ++r) prescore_rank[by_prescore[r]] = r + 1;
  std::printf("candidates %zu (grid cell %.2f m); right: within 3 m at the centroid and 5 deg\n",
              rows.size(), cell);
  std::printf("grid_rank grid_score e_t_centroid_m e_r_deg prescore prescore_rank right\n");
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const Row& r = rows[i];
    std::printf("%d %.3f %.2f %.2f %.3f %d %d\n", r.grid_rank, r.grid_score, r.e_t, r.e_r,
                r.prescore, prescore_rank[i], r.right ? 1 : 0);
  }

  // At the true pose: grid score, 3-D fit, and how the two grids' heights agree.
  const Eigen::Isometry3d T_true_aligned = truth * R_iso.inverse();
  double overlap = 0.0;
  const double true_score =
      mapalign::ScoreBevPose(*index->bev(), *bev_sub, T_true_aligned, &overlap);
  const Cloud probe2k = Thin(geo, 2000);
  const auto fit = index->surface().Score(probe2k, truth, hp.overlap_distance, hp.near_factor);
  std::printf("truth: grid score %.3f (overlap %.3f), fitness %.3f, plane fitness %.3f\n",
              true_score, overlap, fit.overlap, fit.plane_overlap);
  const mapalign::BevGrid& g = index->bev()->grid();
  const auto bucket = [](float h) { return h < 0.3f ? 0 : h < 0.8f ? 1 : h < 1.5f ? 2 : 3; };
  int table[4][5] = {};
  for (std::size_t i = 0; i < bev_sub->points.size(); ++i) {
    const Eigen::Vector3d q(bev_sub->points[i].x() + bev_sub->centre.x(),
                            bev_sub->points[i].y() + bev_sub->centre.y(), 0.0);
    const Eigen::Vector3d m = T_true_aligned * q;
    const int ix = static_cast<int>(std::floor((m.x() - g.origin.x()) / g.cell));
    const int iy = static_cast<int>(std::floor((m.y() - g.origin.y()) / g.cell));
    int col = 4;
    if (ix >= 0 && iy >= 0 && ix < g.nx && iy < g.ny) {
      const float h = g.height[ix + static_cast<std::size_t>(g.nx) * iy];
      if (std::isfinite(h)) col = bucket(h);
    }
    ++table[bucket(bev_sub->height[i])][col];
  }
  std::printf(
      "height above terrain at the true pose, sub-map columns (rows) on map cells (cols)\n");
  std::printf("sub\\map <0.3 <0.8 <1.5 >=1.5 none\n");
  const char* names[4] = {"<0.3", "<0.8", "<1.5", ">=1.5"};
  for (int a = 0; a < 4; ++a) {
    std::printf("%s %d %d %d %d %d\n", names[a], table[a][0], table[a][1], table[a][2], table[a][3],
                table[a][4]);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return Run(argc, argv); }
