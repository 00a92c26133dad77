#include "core/pipeline/presets.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/cloud/filters.h"

namespace mapalign {
namespace {

// The default working voxel: the sub-metre scale of the paper's outdoor maps, fine enough for
// rubble.
constexpr double kDefaultVoxel = 0.25;

struct PresetShape {
  const char* name;
  DescriptorKind descriptor;
  KeypointMethod keypoints;
  EstimatorKind estimator;
  bool ground_removal;
};

// Table I of Gawel et al.: "gr" = ground removal before key-points; "seg" = segments (ground is
// always removed first, since segmentation needs separated objects).
constexpr PresetShape kShapes[] = {
    {"default", DescriptorKind::kFpfh, KeypointMethod::kVoxel, EstimatorKind::kRansac, false},
    {"fpfh", DescriptorKind::kFpfh, KeypointMethod::kIss, EstimatorKind::kRansac, false},
    {"fpfh-gr", DescriptorKind::kFpfh, KeypointMethod::kIss, EstimatorKind::kRansac, true},
    {"fpfh-fgr", DescriptorKind::kFpfh, KeypointMethod::kIss, EstimatorKind::kFgr, false},
    {"fpfh-fgr-gr", DescriptorKind::kFpfh, KeypointMethod::kIss, EstimatorKind::kFgr, true},
    {"shot", DescriptorKind::kShot, KeypointMethod::kIss, EstimatorKind::kRansac, false},
    {"shot-gr", DescriptorKind::kShot, KeypointMethod::kIss, EstimatorKind::kRansac, true},
    {"shot-fgr", DescriptorKind::kShot, KeypointMethod::kIss, EstimatorKind::kFgr, false},
    {"shot-fgr-gr", DescriptorKind::kShot, KeypointMethod::kIss, EstimatorKind::kFgr, true},
    {"fpfh-seg", DescriptorKind::kFpfh, KeypointMethod::kSegments, EstimatorKind::kRansac, true},
    {"shot-seg", DescriptorKind::kShot, KeypointMethod::kSegments, EstimatorKind::kRansac, true},
    {"esf-seg", DescriptorKind::kEsf, KeypointMethod::kSegments, EstimatorKind::kRansac, true},
};

}  // namespace

const std::vector<std::string>& PresetNames() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const auto& s : kShapes) n.emplace_back(s.name);
    return n;
  }();
  return names;
}

AlignParams WithCommonSettings(AlignParams o) {
  o.features.normals.threads = o.threads;
  o.features.outliers.threads = o.threads;
  o.features.iss.threads = o.threads;
  o.features.descriptor_params.threads = o.threads;
  o.matching.threads = o.threads;
  o.ransac.threads = o.threads;
  o.clique.threads = o.threads;
  o.crossview.search.threads = o.threads;
  o.crossview.gravity.threads = o.threads;
  o.ransac.seed = o.seed;
  o.fgr.seed = o.seed;
  return o;
}

absl::StatusOr<AlignParams> MakePreset(std::string_view name, const PresetOverrides& ov) {
  const PresetShape* shape = nullptr;
  for (const auto& s : kShapes) {
    if (name == s.name) shape = &s;
  }
  if (shape == nullptr) {
    return absl::InvalidArgumentError(absl::StrCat("unknown preset '", std::string(name), "'"));
  }
  if (ov.voxel_size < 0 || !std::isfinite(ov.voxel_size)) {
    return absl::InvalidArgumentError("voxel size must be > 0 (0: the preset's default)");
  }
  const double v = ov.voxel_size > 0 ? ov.voxel_size : kDefaultVoxel;
  if (ov.descriptor_radius < 0) return absl::InvalidArgumentError("descriptor radius must be >= 0");

  AlignParams o;
  o.preset = std::string(name);
  o.threads = ov.threads;
  o.seed = ov.seed;
  FeatureParams& f = o.features;
  f.voxel_size = v;
  f.normals.radius = 2.5 * v;
  f.outliers.mean_k = 16;
  f.outliers.stddev_mul = 3.0;
  f.remove_ground = shape->ground_removal;
  f.ground.distance_threshold = 1.0 * v;
  f.keypoints = shape->keypoints;
  // ISS radii as is usual for voxelised clouds (salient ~6 voxels, non-max ~4 voxels).
  f.iss.salient_radius = 6.0 * v;
  f.iss.non_max_radius = 2.0 * v;
  f.iss.min_neighbors = 5;
  f.segmentation.cluster_tolerance = 2.5 * v;
  f.segmentation.min_points = 20;
  f.descriptor = shape->descriptor;
  f.descriptor_params.radius = ov.descriptor_radius > 0 ? ov.descriptor_radius : 5.0 * v;

  o.matching.k = 1;
  o.matching.mutual = shape->keypoints != KeypointMethod::kSegments;
  // The dense map side has one descriptor per voxel: 16 checks keep 94-95 % of the mutual matches
  // of 1024 (32: 96-98 %) at 1/7 of the time (32: 1/5 to 1/6), and registered as often on the
  // simulated full maps (docs/evaluation.md). Sparse key-points (ISS, segments) leave a few hundred
  // to a few thousand map descriptors, where 256 checks are close to exact search at little cost,
  // and the answers do not depend on the shape of the k-means tree (with 32 the SHOT presets'
  // synthetic recoveries came and went with the tree's seed).
  o.matching.checks = shape->keypoints == KeypointMethod::kVoxel ? 16 : 256;
  if (shape->keypoints == KeypointMethod::kSegments) {
    // Few segments: keep several candidates each and let RANSAC sort them out.
    o.matching.k = 3;
  }
  o.estimator = shape->estimator;
  o.ransac.inlier_threshold = 1.5 * v;
  o.ransac.max_iterations = 200000;
  o.ransac.confidence = 0.9999;
  o.ransac.edge_similarity = 0.9;
  o.ransac.min_sample_edge = 2.0 * v;
  o.ransac.max_candidates = 8;
  o.fgr.max_correspondence_distance = 1.0 * v;
  o.fgr.inlier_threshold = 1.5 * v;
  // Pairwise consistency 2 beta = 2 v: two dense key-points each sit within ~v of their true
  // counterpart (voxel grids on both sides); inliers are counted at RANSAC's threshold so that the
  // hypotheses of either estimator are scored alike.
  o.clique.noise_bound = 1.0 * v;
  o.clique.inlier_threshold = 1.5 * v;
  o.clique.max_candidates = 8;
  if (shape->keypoints == KeypointMethod::kSegments) {
    // Segment centroids move with what each side saw of an object: be lenient.
    o.ransac.inlier_threshold = 4.0 * v;
    o.fgr.inlier_threshold = 4.0 * v;
    o.clique.noise_bound = 2.5 * v;
    o.clique.inlier_threshold = 4.0 * v;
  }
  o.icp.max_correspondence_distance = 3.0 * v;
  o.icp.max_iterations = 30;
  o.icp.fine_correspondence_distance = 1.0 * v;
  o.hypotheses.overlap_distance = 2.0 * v;
  // The cross-view grid search is the product default's; the paper's configurations keep their
  // definitions.
  o.crossview.mode = name == "default" ? CrossViewMode::kAuto : CrossViewMode::kOff;
  return WithCommonSettings(std::move(o));
}

absl::StatusOr<double> ChooseVoxelSize(const Cloud& map, const VoxelChoiceParams& params) {
  if (!(params.min_voxel > 0) || !(params.max_voxel >= params.min_voxel) ||
      !(params.spacing_factor > 0) || !(params.extent_cells > 0) ||
      !std::isfinite(params.max_voxel) || !std::isfinite(params.spacing_factor) ||
      !std::isfinite(params.extent_cells)) {
    return absl::InvalidArgumentError(
        "voxel choice: need 0 < min_voxel <= max_voxel, factor > 0, extent_cells > 0");
  }
  // A non-owning pointer (the aliasing constructor): the search only reads `map` in this call.
  auto spacing = MedianPointSpacing(CloudConstPtr(CloudConstPtr(), &map));
  if (!spacing.ok()) return spacing.status();
  // The extent: each axis's 5-95 % range over an even subset of the finite points.
  constexpr std::size_t kSample = 20000;
  const std::size_t step = std::max<std::size_t>(1, map.size() / kSample);
  std::array<std::vector<float>, 3> axes;
  for (std::size_t i = 0; i < map.size(); i += step) {
    const PointT& p = map[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    axes[0].push_back(p.x);
    axes[1].push_back(p.y);
    axes[2].push_back(p.z);
  }
  double extent = 0.0;
  for (auto& a : axes) {
    if (a.size() < 2) continue;
    const auto at = [&a](double q) {
      auto it = a.begin() + static_cast<std::ptrdiff_t>(q * static_cast<double>(a.size() - 1));
      std::nth_element(a.begin(), it, a.end());
      return static_cast<double>(*it);
    };
    const double lo = at(0.05);
    extent = std::max(extent, at(0.95) - lo);
  }
  const double floor = std::min(params.min_voxel, std::max(1e-3, extent / params.extent_cells));
  return std::clamp(params.spacing_factor * *spacing, floor, params.max_voxel);
}

absl::StatusOr<AlignParams> MakePresetForMap(std::string_view name, const Cloud& map,
                                             PresetOverrides overrides,
                                             const VoxelChoiceParams& choice) {
  if (overrides.voxel_size == 0.0) {
    auto v = ChooseVoxelSize(map, choice);
    if (!v.ok()) return v.status();
    overrides.voxel_size = *v;
  }
  return MakePreset(name, overrides);
}

std::string FeatureParamsKey(const FeatureParams& f) {
  return absl::StrFormat(
      "v=%.6g;out=%d,%d,%.6g;n=%.6g,%d;gr=%d,%.6g,%d,%.6g,%.6g,%.6g,%.6g,%.6g;kp=%d;"
      "iss=%.6g,%.6g,%.6g,%.6g,%d;seg=%.6g,%d,%d;d=%s,%.6g,%.6g;mn=%d",
      f.voxel_size, f.remove_outliers, f.outliers.mean_k, f.outliers.stddev_mul, f.normals.radius,
      f.normals.k, f.remove_ground, f.ground.distance_threshold, f.ground.max_iterations,
      f.ground.axis.x(), f.ground.axis.y(), f.ground.axis.z(), f.ground.max_angle,
      f.ground.min_inlier_fraction, static_cast<int>(f.keypoints), f.iss.salient_radius,
      f.iss.non_max_radius, f.iss.gamma_21, f.iss.gamma_32, f.iss.min_neighbors,
      f.segmentation.cluster_tolerance, f.segmentation.min_points, f.segmentation.max_points,
      DescriptorKindName(f.descriptor), f.descriptor_params.radius, f.descriptor_params.lrf_radius,
      static_cast<int>(f.map_normals));
}

}  // namespace mapalign
