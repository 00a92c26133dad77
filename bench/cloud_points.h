// Our clouds as the peers' plain points (bench/peers.h keeps PCL types out of the peers' side).
#pragma once

#include "bench/peers.h"
#include "core/cloud/cloud_types.h"

namespace mapalign::bench {

/// Every point of `cloud`, in order.
inline Points ToPoints(const Cloud& cloud) {
  Points out;
  out.reserve(cloud.size());
  for (const PointT& p : cloud.points) out.emplace_back(p.x, p.y, p.z);
  return out;
}

}  // namespace mapalign::bench
