#include "core/pipeline/extract.h"

#include <chrono>
#include <cmath>
#include <optional>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/cloud/filters.h"
#include "core/features/iss.h"
#include "core/features/segmentation.h"
#include "core/pipeline/stage_util.h"

namespace mapalign {
namespace {

using internal::MsSince;

absl::Status Check(const std::function<absl::Status()>& check) {
  return internal::CheckContinue(check);
}

}  // namespace

absl::StatusOr<CloudPtr> CleanAndVoxelise(const Cloud& raw, const FeatureParams& params) {
  if (raw.empty()) return absl::InvalidArgumentError("cloud is empty");
  auto voxel = VoxelDownsample(raw, params.voxel_size);
  if (!voxel.ok()) return voxel.status();
  CloudPtr cloud = *voxel;
  if (params.remove_outliers && cloud->size() > static_cast<std::size_t>(params.outliers.mean_k)) {
    auto cleaned = RemoveStatisticalOutliers(cloud, params.outliers);
    if (!cleaned.ok()) return cleaned.status();
    cloud = *cleaned;
  }
  if (cloud->size() < 10) {
    return absl::InvalidArgumentError(absl::StrCat(
        "cloud has only ", cloud->size(), " points after a ", params.voxel_size,
        " m voxel filter; too few to register (is the voxel size right for this cloud's units?)"));
  }
  return cloud;
}

namespace {

// The first stage: the cleaned, voxelised cloud and its normals into *out; for dense FPFH also
// the neighbourhoods searched for both into *shared_out (their indices only).
absl::Status PrepareSurface(const Cloud& raw, const FeatureParams& params,
                            std::optional<Neighbourhoods>* shared_out, SideFeatures* out) {
  auto cleaned = CleanAndVoxelise(raw, params);
  if (!cleaned.ok()) return cleaned.status();
  CloudPtr cloud = *cleaned;
  // Dense FPFH searches every point's neighbourhood anyway: one search at the descriptor radius
  // serves the normals too (the same normals as EstimateNormals' own search).
  std::optional<Neighbourhoods>& shared = *shared_out;
  if (params.keypoints == KeypointMethod::kVoxel && params.descriptor == DescriptorKind::kFpfh &&
      params.normals.k <= 0 && params.normals.radius <= params.descriptor_params.radius) {
    auto nb = SearchNeighbourhoods(cloud, params.descriptor_params.radius,
                                   params.descriptor_params.threads);
    if (!nb.ok()) return nb.status();
    shared = std::move(*nb);
  }
  auto normals = shared ? EstimateNormalsFrom(cloud, *shared, params.normals)
                        : EstimateNormals(cloud, params.normals);
  if (!normals.ok()) return normals.status();
  if (shared) shared->sq_distances = {};  // FPFH needs the indices only
  out->cloud = cloud;
  out->normals = *normals;
  return absl::OkStatus();
}

// The indices of `cloud` key-points (or segments) may be chosen from: the non-ground points when
// ground removal is on and removed some (their count then in *ground_removed), else all.
absl::StatusOr<std::vector<int>> KeypointCandidates(const CloudPtr& cloud,
                                                    const FeatureParams& params,
                                                    std::size_t* ground_removed) {
  std::vector<int> candidates(cloud->size());
  for (std::size_t i = 0; i < cloud->size(); ++i) candidates[i] = static_cast<int>(i);
  if (params.remove_ground) {
    auto ground = RemoveGround(cloud, params.ground);
    if (!ground.ok()) return ground.status();
    if (ground->removed > 0) {
      const Eigen::Vector4f plane = ground->plane;
      const float norm = plane.head<3>().norm();
      candidates.clear();
      for (std::size_t i = 0; i < cloud->size(); ++i) {
        const float d =
            std::abs(plane.head<3>().dot((*cloud)[i].getVector3fMap()) + plane[3]) / norm;
        if (d > params.ground.distance_threshold) candidates.push_back(static_cast<int>(i));
      }
      *ground_removed = cloud->size() - candidates.size();
    }
  }
  return candidates;
}

// The key-points (voxel or ISS) or segments among the candidates, as indices of the whole cloud
// (`candidate_cloud`: the candidates' points, in order).
absl::Status ChooseKeypoints(const FeatureParams& params, const std::vector<int>& candidates,
                             const CloudPtr& candidate_cloud, std::vector<int>* keypoints,
                             std::vector<Segment>* segments) {
  switch (params.keypoints) {
    case KeypointMethod::kVoxel:
      *keypoints = candidates;
      break;
    case KeypointMethod::kIss: {
      auto iss = DetectIssKeypoints(candidate_cloud, params.iss);
      if (!iss.ok()) return iss.status();
      keypoints->reserve(iss->size());
      for (int k : *iss) keypoints->push_back(candidates[k]);
      break;
    }
    case KeypointMethod::kSegments: {
      auto seg = SegmentEuclidean(candidate_cloud, params.segmentation);
      if (!seg.ok()) return seg.status();
      *segments = std::move(*seg);
      for (auto& s : *segments) {
        for (int& i : s.indices) i = candidates[i];
      }
      break;
    }
  }
  return absl::OkStatus();
}

// The descriptors of the segments or key-points, with the whole cloud as their support (`shared`:
// the neighbourhoods of PrepareSurface, if any).
absl::StatusOr<DescriptorSet> Describe(const FeatureParams& params, const CloudPtr& cloud,
                                       const NormalCloudPtr& normals,
                                       const std::vector<int>& keypoints,
                                       const std::vector<Segment>& segments,
                                       const std::optional<Neighbourhoods>& shared) {
  if (params.keypoints == KeypointMethod::kSegments) {
    return params.descriptor == DescriptorKind::kEsf
               ? ComputeEsf(cloud, segments)
               : ComputeSegmentDescriptors(params.descriptor, cloud, normals, segments,
                                           params.descriptor_params);
  }
  if (params.descriptor == DescriptorKind::kEsf) {
    return absl::InvalidArgumentError("ESF describes segments: use key-points = segments");
  }
  if (keypoints.empty()) {
    return DescriptorSet{params.descriptor, DescriptorDim(params.descriptor), {}, {}, {}};
  }
  return params.descriptor == DescriptorKind::kFpfh
             ? ComputeFpfh(cloud, normals, keypoints, params.descriptor_params,
                           shared ? &*shared : nullptr)
             : ComputeShot(cloud, normals, keypoints, params.descriptor_params);
}

}  // namespace

absl::StatusOr<SideFeatures> ExtractFeatures(const Cloud& raw, const FeatureParams& params,
                                             StageTimings* timings,
                                             const std::function<absl::Status()>& check) {
  StageTimings local;
  StageTimings& t = timings != nullptr ? *timings : local;
  SideFeatures out;
  out.input_points = raw.size();
  if (raw.empty()) return absl::InvalidArgumentError("cloud is empty");

  auto t0 = std::chrono::steady_clock::now();
  std::optional<Neighbourhoods> shared;
  if (absl::Status s = PrepareSurface(raw, params, &shared, &out); !s.ok()) return s;
  const CloudPtr& cloud = out.cloud;
  // Key-points (or segments) are chosen among non-ground points; the descriptors still see the
  // whole cloud, ground included, as their support.
  absl::StatusOr<std::vector<int>> candidates =
      KeypointCandidates(cloud, params, &out.ground_removed);
  if (!candidates.ok()) return candidates.status();
  t.preprocessing += MsSince(t0);
  if (absl::Status s = Check(check); !s.ok()) return s;
  if (candidates->size() < 3) {
    return absl::InvalidArgumentError("no points left after ground removal");
  }
  auto candidate_cloud = std::make_shared<Cloud>();
  candidate_cloud->reserve(candidates->size());
  for (int i : *candidates) candidate_cloud->push_back((*cloud)[i]);

  t0 = std::chrono::steady_clock::now();
  std::vector<int> keypoints;
  std::vector<Segment> segments;
  if (absl::Status s = ChooseKeypoints(params, *candidates, candidate_cloud, &keypoints, &segments);
      !s.ok()) {
    return s;
  }
  out.keypoints =
      params.keypoints == KeypointMethod::kSegments ? segments.size() : keypoints.size();
  t.keypoints += MsSince(t0);
  if (absl::Status s = Check(check); !s.ok()) return s;

  t0 = std::chrono::steady_clock::now();
  absl::StatusOr<DescriptorSet> desc =
      Describe(params, cloud, out.normals, keypoints, segments, shared);
  if (!desc.ok()) return desc.status();
  out.descriptors = std::move(*desc);
  t.descriptors += MsSince(t0);
  return out;
}

}  // namespace mapalign
