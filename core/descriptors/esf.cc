// PCL's ESF draws its samples from rand() after srand(time(nullptr)), so the precompiled
// libpcl_features version gives other descriptors every second (and with the threads' draws
// interleaved). Compiled here instead, its rand() goes through core's --wrap=rand, and each
// segment draws from a generator seeded by its index: the same descriptors in any run, on any
// number of threads.
#define PCL_NO_PRECOMPILE
#include <pcl/features/esf.h>
#undef PCL_NO_PRECOMPILE

#include <cstdint>

#include "absl/strings/str_cat.h"
#include "core/cloud/seeded_rand.h"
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
      const ScopedSeededRand seeded(0x45534600u + static_cast<std::uint32_t>(s));  // "ESF" + index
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
