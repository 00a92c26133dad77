#include <pcl/features/esf.h>

#include "absl/strings/str_cat.h"
#include "core/descriptors/descriptor_set.h"

namespace mapalign {

absl::StatusOr<DescriptorSet> ComputeEsf(const CloudConstPtr& cloud,
                                         const std::vector<Segment>& segments) {
  if (cloud == nullptr || cloud->empty()) return absl::InvalidArgumentError("ESF: empty cloud");
  DescriptorSet set;
  set.kind = DescriptorKind::kEsf;
  set.dim = 640;
  const int n = static_cast<int>(segments.size());
  std::vector<pcl::ESFSignature640> sigs(segments.size());
  std::vector<char> ok(segments.size(), 0);
  // ESF uses its own random sampling; PCL seeds it per object, so results are reproducible.
#pragma omp parallel for schedule(dynamic)
  for (int s = 0; s < n; ++s) {
    auto seg = std::make_shared<Cloud>();
    seg->reserve(segments[s].indices.size());
    for (int i : segments[s].indices) {
      if (i >= 0 && static_cast<std::size_t>(i) < cloud->size()) seg->push_back((*cloud)[i]);
    }
    if (seg->size() < 3) continue;
    pcl::ESFEstimation<PointT, pcl::ESFSignature640> est;
    est.setInputCloud(seg);
    pcl::PointCloud<pcl::ESFSignature640> out;
    try {
      est.compute(out);
    } catch (const std::exception&) {
      continue;
    }
    if (out.size() == 1) {
      sigs[s] = out[0];
      ok[s] = 1;
    }
  }
  for (int s = 0; s < n; ++s) {
    if (ok[s]) AppendIfFinite(set, sigs[s].histogram, segments[s].centroid, s);
  }
  return set;
}

}  // namespace mapalign
