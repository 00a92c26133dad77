// Local and segment descriptors: FPFH (Rusu 2009), SHOT (Tombari 2010), ESF (Wohlkinger 2011).
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/cloud/filters.h"
#include "core/features/segmentation.h"

namespace mapalign {

enum class DescriptorKind { kFpfh, kShot, kEsf };

/// "fpfh", "shot" or "esf".
std::string_view DescriptorKindName(DescriptorKind kind);
/// Parses "fpfh", "shot" or "esf". Errors: INVALID_ARGUMENT for other names.
absl::StatusOr<DescriptorKind> ParseDescriptorKind(std::string_view name);
/// Histogram length: FPFH 33, SHOT 352, ESF 640.
int DescriptorDim(DescriptorKind kind);

/// n descriptors of one kind, as n x dim float rows, each anchored at a 3D position.
struct DescriptorSet {
  DescriptorKind kind = DescriptorKind::kFpfh;
  int dim = 33;
  std::vector<float> data;                 ///< row-major, size() * dim values
  std::vector<Eigen::Vector3f> positions;  ///< key-point or segment centroid [m]
  std::vector<int> anchors;                ///< key-point index or segment index of each row
  std::size_t size() const { return positions.size(); }
  const float* row(std::size_t i) const { return data.data() + i * static_cast<std::size_t>(dim); }
};

/// Parameters of FPFH/SHOT computation.
struct DescriptorParams {
  double radius = 1.0;      ///< support radius [m] (the paper used 2.0 m outdoors)
  double lrf_radius = 0.0;  ///< SHOT local reference frame radius [m]; 0: same as radius
  int threads = 0;          ///< 0: all cores
};

/// FPFH at `keypoints` (indices into `surface`), with the whole `surface` (and its normals) as the
/// search surface. Rows that come out non-finite are dropped. `neighbourhoods`, if given, are
/// `surface`'s searched at params.radius (SearchNeighbourhoods) and replace FPFH's own search, with
/// the same result. Errors: INVALID_ARGUMENT on empty or mismatched input.
absl::StatusOr<DescriptorSet> ComputeFpfh(const CloudConstPtr& surface,
                                          const NormalCloudConstPtr& normals,
                                          const std::vector<int>& keypoints,
                                          const DescriptorParams& params,
                                          const Neighbourhoods* neighbourhoods = nullptr);

/// SHOT (352) at `keypoints`, as ComputeFpfh.
absl::StatusOr<DescriptorSet> ComputeShot(const CloudConstPtr& surface,
                                          const NormalCloudConstPtr& normals,
                                          const std::vector<int>& keypoints,
                                          const DescriptorParams& params);

/// FPFH or SHOT of each segment: one descriptor at the segment point nearest its centroid, with the
/// segment's points as search surface and the segment's bounding radius (at least params.radius) as
/// support. Errors: INVALID_ARGUMENT on empty input or kind ESF (use ComputeEsf).
absl::StatusOr<DescriptorSet> ComputeSegmentDescriptors(DescriptorKind kind,
                                                        const CloudConstPtr& cloud,
                                                        const NormalCloudConstPtr& normals,
                                                        const std::vector<Segment>& segments,
                                                        const DescriptorParams& params);

/// ESF (640) of each segment of `cloud`. Errors: INVALID_ARGUMENT on empty input.
absl::StatusOr<DescriptorSet> ComputeEsf(const CloudConstPtr& cloud,
                                         const std::vector<Segment>& segments);

/// Appends row `values` (dim floats) anchored at `position` if every value is finite.
void AppendIfFinite(DescriptorSet& set, const float* values, const Eigen::Vector3f& position,
                    int anchor);

}  // namespace mapalign
