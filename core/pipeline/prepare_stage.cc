// PrepareSubmap (stages.h): gravity pre-rotation, the sub-map's features and its geometry.
#include <chrono>
#include <memory>

#include "core/pipeline/stage_util.h"
#include "core/pipeline/stages.h"

namespace mapalign {

CloudPtr RotatePoints(const Cloud& cloud, const Eigen::Matrix3d& rotation) {
  auto out = std::make_shared<Cloud>(cloud);
  const Eigen::Matrix3f r = rotation.cast<float>();
  for (auto& p : out->points) p.getVector3fMap() = r * p.getVector3fMap();
  return out;
}

absl::StatusOr<Eigen::Matrix3d> GravityAlignment(const Eigen::Vector3d& gravity) {
  if (!gravity.allFinite()) return absl::InvalidArgumentError("gravity: non-finite vector");
  const double norm = gravity.norm();
  if (!(norm > 1e-9)) return absl::InvalidArgumentError("gravity: zero-length vector");
  return Eigen::Quaterniond::FromTwoVectors(gravity / norm, -Eigen::Vector3d::UnitZ())
      .toRotationMatrix();
}

absl::StatusOr<PreparedSubmap> PrepareSubmap(const Cloud& submap, const PrepareParams& params) {
  if (submap.empty()) return absl::InvalidArgumentError("sub-map is empty");
  PreparedSubmap out;
  // Gravity-aware: work in a sub-map frame whose gravity is -z (as the map's), so that the
  // estimators need only yaw and translation; T_map_submap = T_map_aligned * R_aligned_submap.
  CloudPtr aligned;
  if (params.gravity) {
    auto r = GravityAlignment(*params.gravity);
    if (!r.ok()) return r.status();
    out.R_aligned_submap = *r;
    aligned = RotatePoints(submap, out.R_aligned_submap);
    out.gravity_aligned = true;
  }
  const Cloud& input = aligned ? *aligned : submap;
  for (const Eigen::Vector3f& v : params.viewpoints) {
    out.viewpoints.push_back(out.R_aligned_submap * v.cast<double>());
  }

  FeatureParams sub_params = params.features;
  sub_params.normals.orientation = NormalOrientation::kViewpoint;
  sub_params.normals.viewpoints.clear();
  for (const Eigen::Vector3f& v : params.viewpoints) {
    sub_params.normals.viewpoints.push_back(out.R_aligned_submap.cast<float>() * v);
  }
  const double voxel = params.features.voxel_size;
  const bool coarse = params.descriptor_voxel > 0 && params.descriptor_voxel != voxel;
  if (coarse) {
    sub_params.normals.radius *= params.descriptor_voxel / voxel;
    sub_params.voxel_size = params.descriptor_voxel;
  }
  if (params.descriptors) {
    auto f = ExtractFeatures(input, sub_params, &out.timings, params.check_continue);
    if (!f.ok()) return f.status();
    out.features = std::move(*f);
  }
  // ICP and scoring work on the sub-map at the map's voxel size.
  out.geometry = out.features.cloud;
  if (coarse || !params.descriptors) {
    const auto t0 = std::chrono::steady_clock::now();
    auto g = CleanAndVoxelise(input, params.features);
    if (!g.ok()) return g.status();
    out.geometry = *g;
    out.timings.preprocessing += internal::MsSince(t0);
  }
  // Where a pose puts the sub-map is judged at its centroid, not at its frame's origin (which may
  // lie far from the points, where a small turn moves it far).
  for (const PointT& p : out.geometry->points) out.centroid += p.getVector3fMap().cast<double>();
  if (!out.geometry->empty()) out.centroid /= static_cast<double>(out.geometry->size());
  return out;
}

}  // namespace mapalign
