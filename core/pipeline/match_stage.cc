// MatchSubmap (stages.h): descriptor matches as point pairs.
#include <chrono>

#include "core/pipeline/stage_util.h"
#include "core/pipeline/stages.h"

namespace mapalign {

bool InPriorRegion(const PositionPrior& prior, const Eigen::Vector3d& p) {
  return (p.head<2>() - prior.position.head<2>()).squaredNorm() <= prior.radius * prior.radius;
}

absl::StatusOr<MatchStageResult> MatchSubmap(const MapIndex& map, const DescriptorSet& submap,
                                             const MatchStageParams& params) {
  const auto t0 = std::chrono::steady_clock::now();
  MatchStageResult out;
  const DescriptorSet& target = map.features().descriptors;
  std::vector<DescriptorMatch> matches;
  if (submap.size() > 0) {
    auto index = map.descriptor_index();
    if (!index.ok()) return index.status();
    absl::StatusOr<std::vector<DescriptorMatch>> m;
    if (params.prior) {
      std::vector<char> inside(target.size(), 0);
      for (std::size_t i = 0; i < inside.size(); ++i) {
        inside[i] = InPriorRegion(*params.prior, target.positions[i].cast<double>()) ? 1 : 0;
        out.prior_map_descriptors += inside[i];
      }
      m = MatchInRegion(submap, target, **index, inside, params.prior_candidates, params.matching);
    } else {
      m = MatchDescriptors(submap, target, **index, params.matching);
    }
    if (!m.ok()) return m.status();
    matches = std::move(*m);
  }
  PointPairs& pairs = out.pairs;
  pairs.source.reserve(matches.size());
  pairs.target.reserve(matches.size());
  for (const auto& c : matches) {
    pairs.source.push_back(submap.positions[c.source].cast<double>());
    pairs.target.push_back(target.positions[c.target].cast<double>());
  }
  if (params.weights) {
    pairs.weight.reserve(matches.size());
    for (const auto& c : matches) pairs.weight.push_back(1.0 / (1.0 + c.distance));
  }
  out.ms = internal::MsSince(t0);
  return out;
}

}  // namespace mapalign
