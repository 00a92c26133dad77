#include "client/load/payload.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/robot_client.h"
#include "core/cloud/io.h"
#include "core/sim/scene.h"
#include "proto/wire.h"

namespace mapalign::load {
namespace {

// The `n` points of `cloud` nearest (in x, y) to its centroid, in their original order.
absl::StatusOr<CloudPtr> Crop(const Cloud& cloud, std::size_t n) {
  if (n > cloud.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--points ", n, " exceeds the sub-map's ", cloud.size(), " points"));
  }
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  for (const PointT& p : cloud) c += Eigen::Vector2d(p.x, p.y);
  c /= static_cast<double>(cloud.size());
  std::vector<std::pair<double, std::size_t>> d(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    d[i] = {(Eigen::Vector2d(cloud[i].x, cloud[i].y) - c).squaredNorm(), i};
  }
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(n - 1), d.end());
  std::vector<std::size_t> keep(n);
  for (std::size_t i = 0; i < n; ++i) keep[i] = d[i].second;
  std::sort(keep.begin(), keep.end());
  auto out = std::make_shared<Cloud>();
  out->reserve(n);
  for (std::size_t i : keep) out->push_back(cloud[i]);
  out->width = static_cast<std::uint32_t>(n);
  out->height = 1;
  return out;
}

// A structured scene with at least `n` points, cropped to `n` (ground step chosen so that the
// ground alone gives ~2n points on a 40 m site).
absl::StatusOr<CloudPtr> Generate(std::size_t n, std::uint64_t seed) {
  SceneParams p;
  p.extent = 40.0;
  p.objects = 40;
  p.layout_seed = seed;
  p.noise_seed = seed + 1;
  p.spacing = p.extent / std::sqrt(2.0 * static_cast<double>(n));
  auto cloud = MakeStructuredScene(p);
  if (!cloud.ok()) return cloud.status();
  while ((*cloud)->size() < n) {  // rare: thin scenes; halve the step once more
    p.spacing *= 0.7;
    cloud = MakeStructuredScene(p);
    if (!cloud.ok()) return cloud.status();
  }
  return Crop(**cloud, n);
}

Payload MakePayload(const Cloud& cloud, const Eigen::Vector3d& offset, const RunOptions& o) {
  Payload pl;
  pl.points = cloud.size();
  pl.offset = offset;
  pl.params.set_preset(o.preset);
  pl.params.set_voxel_size(o.voxel_size);
  if (auto grid = client::GridModeByName(o.grid_mode)) pl.params.set_grid_mode(*grid);
  v1::AlignRequest header;
  header.mutable_header()->set_map_id(o.map_id);
  *header.mutable_header()->mutable_params() = pl.params;
  *header.mutable_header()->mutable_cloud() = wire::MakeCloudHeader(cloud);
  pl.align.push_back(std::move(header));
  wire::ForEachChunk(cloud, wire::kDefaultChunkPoints, [&](std::string&& bytes) {
    v1::AlignRequest chunk;
    chunk.mutable_chunk()->set_points(std::move(bytes));
    pl.align.push_back(std::move(chunk));
    return true;
  });
  const std::size_t by_bytes =
      (cloud.size() * wire::kBytesPerPoint + kMaxScanBytes - 1) / kMaxScanBytes;
  const std::size_t k = std::min(cloud.size(), std::max<std::size_t>(o.localize_scans, by_bytes));
  for (std::size_t i = 0; i < k; ++i) {
    const std::size_t begin = cloud.size() * i / k, end = cloud.size() * (i + 1) / k;
    Cloud part;
    part.reserve(end - begin);
    for (std::size_t j = begin; j < end; ++j) part.push_back(cloud[j]);
    part.width = static_cast<std::uint32_t>(part.size());
    part.height = 1;
    v1::LocalizeRequest req;
    auto* s = req.mutable_scan();
    s->set_seq(i);
    s->set_stamp(static_cast<double>(i));
    wire::PoseToProto(Eigen::Isometry3d::Identity(), s->mutable_t_odom_scan());
    *s->mutable_cloud() = wire::MakeCloudHeader(part);
    wire::AppendPointBytes(part, 0, part.size(), s->mutable_points());
    pl.scans.push_back(std::move(req));
  }
  return pl;
}

}  // namespace

absl::StatusOr<std::vector<Payload>> MakePayloads(const RunOptions& o) {
  std::vector<Payload> out;
  if (!o.submap.empty()) {
    auto sub = LoadCloud(o.submap);
    if (!sub.ok()) return sub.status();
    if (sub->cloud->size() > kMaxPoints) {
      return absl::InvalidArgumentError(absl::StrCat("the sub-map has ", sub->cloud->size(),
                                                     " points (at most ", kMaxPoints, ")"));
    }
    if (o.points.empty()) out.push_back(MakePayload(*sub->cloud, sub->offset, o));
    for (std::size_t n : o.points) {
      auto crop = Crop(*sub->cloud, n);
      if (!crop.ok()) return crop.status();
      out.push_back(MakePayload(**crop, sub->offset, o));
    }
    return out;
  }
  for (std::size_t i = 0; i < o.points.size(); ++i) {
    auto cloud = Generate(o.points[i], o.seed + 17 * i);
    if (!cloud.ok()) return cloud.status();
    out.push_back(MakePayload(**cloud, Eigen::Vector3d::Zero(), o));
  }
  return out;
}

}  // namespace mapalign::load
