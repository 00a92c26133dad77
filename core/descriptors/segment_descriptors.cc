#include <algorithm>
#include <limits>

#include "absl/strings/str_cat.h"
#include "core/descriptors/descriptor_set.h"

namespace mapalign {

absl::StatusOr<DescriptorSet> ComputeSegmentDescriptors(DescriptorKind kind,
                                                        const CloudConstPtr& cloud,
                                                        const NormalCloudConstPtr& normals,
                                                        const std::vector<Segment>& segments,
                                                        const DescriptorParams& params) {
  if (kind == DescriptorKind::kEsf) {
    return absl::InvalidArgumentError("segment descriptors: use ComputeEsf for ESF");
  }
  if (cloud == nullptr || cloud->empty() || normals == nullptr ||
      normals->size() != cloud->size()) {
    return absl::InvalidArgumentError("segment descriptors: empty or mismatched input");
  }
  DescriptorSet set;
  set.kind = kind;
  set.dim = DescriptorDim(kind);
  for (std::size_t s = 0; s < segments.size(); ++s) {
    const Segment& seg = segments[s];
    auto pts = std::make_shared<Cloud>();
    auto nrm = std::make_shared<NormalCloud>();
    int centre = -1;
    float best = std::numeric_limits<float>::max();
    float extent = 0.0f;
    for (int i : seg.indices) {
      if (i < 0 || static_cast<std::size_t>(i) >= cloud->size()) continue;
      const float d = ((*cloud)[i].getVector3fMap() - seg.centroid).norm();
      if (d < best) {
        best = d;
        centre = static_cast<int>(pts->size());
      }
      extent = std::max(extent, d);
      pts->push_back((*cloud)[i]);
      nrm->push_back((*normals)[i]);
    }
    if (centre < 0 || pts->size() < 5) continue;
    DescriptorParams p = params;
    // The whole segment is the support: the descriptor describes the segment's shape.
    p.radius = std::max(params.radius, static_cast<double>(extent) * 1.05);
    p.lrf_radius = p.radius;
    p.threads = 1;
    auto d = kind == DescriptorKind::kFpfh ? ComputeFpfh(pts, nrm, {centre}, p)
                                           : ComputeShot(pts, nrm, {centre}, p);
    if (!d.ok()) return d.status();
    if (d->size() == 1) AppendIfFinite(set, d->row(0), seg.centroid, static_cast<int>(s));
  }
  return set;
}

}  // namespace mapalign
