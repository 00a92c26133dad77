// SearchGrid (stages.h): the cross-view search's candidates for the refinement.
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/crossview/gravity.h"
#include "core/pipeline/stages.h"

namespace mapalign {
namespace {

// Gravity estimates closer than this are one orientation to search [rad].
constexpr double kSameGravity = 1.5 * M_PI / 180.0;

}  // namespace

double XyExtent(const Cloud& cloud, const Eigen::Matrix3f& R) {
  Eigen::Vector2f lo(std::numeric_limits<float>::max(), std::numeric_limits<float>::max());
  Eigen::Vector2f hi = -lo;
  for (const PointT& p : cloud.points) {
    const Eigen::Vector3f q = R * p.getVector3fMap();
    if (!q.allFinite()) continue;
    lo = lo.cwiseMin(q.head<2>());
    hi = hi.cwiseMax(q.head<2>());
  }
  return hi.x() >= lo.x() ? static_cast<double>((hi - lo).maxCoeff()) : 0.0;
}

double GridSearch::Score(const MapIndex& map, const Eigen::Isometry3d& T_map_geometry) const {
  double best = 0.0;
  for (const Frame& f : frames) {
    best = std::max(
        best, ScoreBevPose(*map.bev(), f.sub, T_map_geometry * f.T_aligned_geometry.inverse()));
  }
  return best;
}

absl::StatusOr<GridSearch> SearchGrid(const MapIndex& map, const PreparedSubmap& submap,
                                      const GridSearchParams& params) {
  GridSearch out;
  const CrossViewParams& cv = params.crossview;
  const Cloud& geometry = *submap.geometry;
  const int wanted = std::max(cv.refine_candidates, cv.prescore_candidates);
  if (map.bev() == nullptr || geometry.empty() || cv.refine_candidates == 0) return out;
  if (cv.mode == CrossViewMode::kAuto && XyExtent(geometry) < cv.min_extent) return out;
  // The aligned frames (gravity -z) to search. Given gravity has already rotated `geometry`;
  // estimated gravity gives one or two (walls and ground, ground alone) when they disagree.
  std::vector<Eigen::Matrix3d> rotations;
  if (params.gravity_given) {
    rotations.push_back(Eigen::Matrix3d::Identity());
  } else {
    GravityParams gp = cv.gravity;
    if (gp.threads == 0) gp.threads = params.threads;
    auto g = EstimateGravity(geometry, gp);
    if (!g.ok()) {
      if (absl::IsFailedPrecondition(g.status())) return out;  // no ground to go by
      return g.status();
    }
    out.gravity_estimated = true;
    out.gravity_tilt = g->tilt;
    rotations.push_back(
        Eigen::Quaterniond::FromTwoVectors(g->up, Eigen::Vector3d::UnitZ()).toRotationMatrix());
    if (std::acos(std::clamp(g->up.dot(g->up_ground), -1.0, 1.0)) > kSameGravity) {
      rotations.push_back(Eigen::Quaterniond::FromTwoVectors(g->up_ground, Eigen::Vector3d::UnitZ())
                              .toRotationMatrix());
    }
  }
  BevSearchParams sp = cv.search;
  if (sp.threads == 0) sp.threads = params.threads;
  sp.candidates = std::max(sp.candidates, wanted);
  // Each frame's candidates, best first; then taken in turn so that each frame gets its share.
  std::vector<std::vector<BevCandidate>> found;
  for (const Eigen::Matrix3d& R : rotations) {
    const CloudPtr aligned = RotatePoints(geometry, R);
    // The centre: the robot's scan positions when known (the sub-map is densest around them).
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    if (!submap.viewpoints.empty()) {
      for (const Eigen::Vector3d& v : submap.viewpoints) centre += R * v;
      centre /= static_cast<double>(submap.viewpoints.size());
    } else {
      for (const PointT& p : aligned->points) centre += p.getVector3fMap().cast<double>();
      centre /= static_cast<double>(aligned->size());
    }
    auto sub = PrepareBevSubmap(*map.bev(), *aligned, centre);
    if (!sub.ok()) {
      if (absl::IsInvalidArgument(sub.status())) continue;  // nothing near its centre
      return sub.status();
    }
    auto c = SearchBev(*map.bev(), *sub, sp, &out.stats);
    if (!c.ok()) return c.status();
    out.found += c->size();
    GridSearch::Frame f;
    f.sub = std::move(*sub);
    f.T_aligned_geometry.linear() = R;
    out.frames.push_back(std::move(f));
    found.push_back(std::move(*c));
  }
  for (std::size_t rank = 0; static_cast<int>(out.poses.size()) < wanted; ++rank) {
    bool any = false;
    for (std::size_t f = 0; f < found.size(); ++f) {
      if (rank >= found[f].size() || static_cast<int>(out.poses.size()) >= wanted) {
        continue;
      }
      out.poses.push_back(found[f][rank].T_map_aligned * out.frames[f].T_aligned_geometry);
      out.scores.push_back(found[f][rank].score);
      any = true;
    }
    if (!any) break;
  }
  return out;
}

}  // namespace mapalign
