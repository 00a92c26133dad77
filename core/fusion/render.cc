#include "core/fusion/render.h"

#include <octomap/OcTree.h>
#include <png.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <sstream>
#include <unordered_map>

#include "absl/strings/str_cat.h"

namespace mapalign {
namespace {

constexpr std::uint32_t kKeyCentre = 32768;
constexpr int kTreeDepth = 16;

void AppendBytes(png_structp png, png_bytep data, png_size_t size) {
  auto* out = static_cast<std::string*>(png_get_io_ptr(png));
  out->append(reinterpret_cast<const char*>(data), size);
}

void Flush(png_structp) {}

// libpng reports errors by longjmp through its error handler: give it one that keeps the text and
// prints nothing.
struct PngError {
  std::string message;
};

void OnPngError(png_structp png, png_const_charp msg) {
  auto* e = static_cast<PngError*>(png_get_error_ptr(png));
  if (e != nullptr) e->message = msg;
  png_longjmp(png, 1);
}

void OnPngWarning(png_structp, png_const_charp) {}

// Voxel-key range of a source render per axis (clamped to the octree's keys; empty on an axis
// when lo > hi) and the image size in pixels (at least 1 x 1).
struct RenderKeys {
  std::int64_t lo[3], hi[3];
  std::int64_t w, h;
};

// Highest occupied voxel per column of a render, index x + w * y: z key + 1 (0: none) and
// whether a robot hit it.
struct ColumnTops {
  std::vector<std::uint32_t> top;
  std::vector<std::uint8_t> by_robot;
};

// The region a source render covers: `box` (checked), else the tree's bounds.
absl::StatusOr<Eigen::AlignedBox3d> RenderRegion(const octomap::OcTree& tree,
                                                 const std::optional<Eigen::AlignedBox3d>& box) {
  if (box) {
    if (!box->min().allFinite() || !box->max().allFinite() ||
        (box->min().array() > box->max().array()).any()) {
      return absl::InvalidArgumentError("the bounding box is empty or not finite");
    }
    return *box;
  }
  if (tree.getRoot() == nullptr) return absl::FailedPreconditionError("the fused map is empty");
  double x0, y0, z0, x1, y1, z1;
  tree.getMetricMin(x0, y0, z0);
  tree.getMetricMax(x1, y1, z1);
  return Eigen::AlignedBox3d(Eigen::Vector3d(x0, y0, z0), Eigen::Vector3d(x1, y1, z1));
}

// The voxel keys whose centre lies in `region` and the image size they give.
RenderKeys RenderKeyRange(const Eigen::AlignedBox3d& region, double res) {
  RenderKeys k;
  for (int a = 0; a < 3; ++a) {
    k.lo[a] = std::max<std::int64_t>(
        0, static_cast<std::int64_t>(std::ceil(region.min()[a] / res - 0.5)) + kKeyCentre);
    k.hi[a] = std::min<std::int64_t>(
        65535, static_cast<std::int64_t>(std::floor(region.max()[a] / res - 0.5)) + kKeyCentre);
  }
  k.w = std::max<std::int64_t>(1, k.hi[0] - k.lo[0] + 1);
  k.h = std::max<std::int64_t>(1, k.hi[1] - k.lo[1] + 1);
  return k;
}

// The highest occupied voxel of each column within `k`, and whether it is in `robot`.
ColumnTops TopVoxels(const octomap::OcTree& tree, const VoxelKeySet& robot, const RenderKeys& k) {
  const auto& lo = k.lo;
  const auto& hi = k.hi;
  const std::int64_t w = k.w;
  ColumnTops tops;
  tops.top.assign(static_cast<std::size_t>(k.w * k.h), 0);
  tops.by_robot.assign(tops.top.size(), 0);
  if (tree.getRoot() == nullptr || lo[0] > hi[0] || lo[1] > hi[1] || lo[2] > hi[2]) return tops;
  const octomap::OcTreeKey klo(lo[0], lo[1], lo[2]), khi(hi[0], hi[1], hi[2]);
  for (auto it = tree.begin_leafs_bbx(klo, khi), end = tree.end_leafs_bbx(); it != end; ++it) {
    if (!tree.isNodeOccupied(*it)) continue;
    const std::int64_t n = std::int64_t{1} << (kTreeDepth - it.getDepth());
    const octomap::OcTreeKey key = it.getKey();
    std::int64_t f[3], l[3];
    for (int a = 0; a < 3; ++a) {
      const std::int64_t first = n > 1 ? key[a] - n / 2 : key[a];
      f[a] = std::max(first, lo[a]);
      l[a] = std::min(first + n - 1, hi[a]);
    }
    if (f[0] > l[0] || f[1] > l[1] || f[2] > l[2]) continue;
    const std::uint32_t z = static_cast<std::uint32_t>(l[2]) + 1;
    for (std::int64_t x = f[0]; x <= l[0]; ++x) {
      for (std::int64_t y = f[1]; y <= l[1]; ++y) {
        const std::size_t i = static_cast<std::size_t>((x - lo[0]) + w * (y - lo[1]));
        if (z <= tops.top[i]) continue;
        tops.top[i] = z;
        tops.by_robot[i] =
            robot.count(PackVoxelKey(static_cast<std::uint16_t>(x), static_cast<std::uint16_t>(y),
                                     static_cast<std::uint16_t>(z - 1))) != 0;
      }
    }
  }
  return tops;
}

// The w x h image of the column tops, +y up: blue (UAV) or orange (robot), brighter when higher;
// columns with no occupied voxel dark grey.
RgbImage ShadeColumns(const ColumnTops& tops, std::int64_t w, std::int64_t h) {
  const std::vector<std::uint32_t>& top = tops.top;
  std::uint32_t zmin = UINT32_MAX, zmax = 0;
  for (std::uint32_t z : top) {
    if (z == 0) continue;
    zmin = std::min(zmin, z);
    zmax = std::max(zmax, z);
  }
  RgbImage img;
  img.width = static_cast<int>(w);
  img.height = static_cast<int>(h);
  img.rgb.resize(3 * top.size());
  for (std::int64_t row = 0; row < h; ++row) {
    const std::int64_t y = h - 1 - row;  // +y up
    for (std::int64_t x = 0; x < w; ++x) {
      const std::size_t i = static_cast<std::size_t>(x + w * y);
      std::uint8_t* px = &img.rgb[3 * static_cast<std::size_t>(x + w * row)];
      if (top[i] == 0) {
        px[0] = px[1] = px[2] = 40;
        continue;
      }
      const double t = zmax > zmin ? double(top[i] - zmin) / double(zmax - zmin) : 1.0;
      const double shade = 0.45 + 0.55 * t;
      const double base[2][3] = {{60, 130, 255}, {255, 150, 30}};  // UAV blue, robot orange
      for (int c = 0; c < 3; ++c) {
        px[c] = static_cast<std::uint8_t>(std::lround(base[tops.by_robot[i]][c] * shade));
      }
    }
  }
  return img;
}

// RenderSources on one view of the map (under its readers' lock).
absl::StatusOr<RgbImage> RenderView(const FusedMapView& view,
                                    const std::optional<Eigen::AlignedBox3d>& box,
                                    const SourceRenderParams& params) {
  const octomap::OcTree& tree = view.tree;
  absl::StatusOr<Eigen::AlignedBox3d> region = RenderRegion(tree, box);
  if (!region.ok()) return region.status();
  const RenderKeys k = RenderKeyRange(*region, tree.getResolution());
  if (static_cast<double>(k.w) * static_cast<double>(k.h) >
      static_cast<double>(params.max_pixels)) {
    return absl::InvalidArgumentError(absl::StrCat("the render would have ", k.w * k.h,
                                                   " pixels, more than ", params.max_pixels));
  }
  return ShadeColumns(TopVoxels(tree, view.robot, k), k.w, k.h);
}

}  // namespace

absl::StatusOr<std::string> EncodePng(const RgbImage& image) {
  if (image.width <= 0 || image.height <= 0 ||
      image.rgb.size() != 3ull * static_cast<std::size_t>(image.width) * image.height) {
    return absl::InvalidArgumentError("an image needs width x height x 3 bytes and >= 1 pixel");
  }
  PngError err;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &err, OnPngError, OnPngWarning);
  if (png == nullptr) return absl::InternalError("libpng: cannot create a write struct");
  png_infop info = png_create_info_struct(png);
  if (info == nullptr) {
    png_destroy_write_struct(&png, nullptr);
    return absl::InternalError("libpng: cannot create an info struct");
  }
  std::string out;
  std::vector<png_bytep> rows(static_cast<std::size_t>(image.height));
  for (int y = 0; y < image.height; ++y) {
    rows[static_cast<std::size_t>(y)] =
        const_cast<png_bytep>(image.rgb.data() + 3ull * static_cast<std::size_t>(image.width) * y);
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return absl::InternalError(absl::StrCat("libpng: ", err.message));
  }
  png_set_write_fn(png, &out, AppendBytes, Flush);
  png_set_IHDR(png, info, static_cast<png_uint_32>(image.width),
               static_cast<png_uint_32>(image.height), 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  png_write_image(png, rows.data());
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return out;
}

absl::StatusOr<RgbImage> RenderSources(const FusedMap& map,
                                       const std::optional<Eigen::AlignedBox3d>& box,
                                       const SourceRenderParams& params) {
  absl::StatusOr<RgbImage> result = absl::InternalError("not rendered");
  map.Read([&](const FusedMapView& view) { result = RenderView(view, box, params); });
  return result;
}

absl::StatusOr<RgbImage> RenderTraversability(const TraversabilityGrid& grid, int pixels_per_cell) {
  if (grid.width <= 0 || grid.height <= 0) {
    return absl::InvalidArgumentError("the traversability grid is empty");
  }
  if (pixels_per_cell < 1 || pixels_per_cell > 64) {
    return absl::InvalidArgumentError("pixels_per_cell must be 1..64");
  }
  const std::int64_t w = std::int64_t{grid.width} * pixels_per_cell;
  const std::int64_t h = std::int64_t{grid.height} * pixels_per_cell;
  if (w * h > 64'000'000) {
    return absl::InvalidArgumentError("the traversability render would exceed 64 M pixels");
  }
  RgbImage img;
  img.width = static_cast<int>(w);
  img.height = static_cast<int>(h);
  img.rgb.resize(static_cast<std::size_t>(3 * w * h));
  for (std::int64_t row = 0; row < h; ++row) {
    const int iy = grid.height - 1 - static_cast<int>(row / pixels_per_cell);  // +y up
    for (std::int64_t col = 0; col < w; ++col) {
      const int ix = static_cast<int>(col / pixels_per_cell);
      std::uint8_t* px = &img.rgb[static_cast<std::size_t>(3 * (col + w * row))];
      switch (grid.at(ix, iy).cls) {
        case CellClass::kTraversable:
          px[0] = 40, px[1] = 190, px[2] = 60;
          break;
        case CellClass::kNotTraversable:
          px[0] = 220, px[1] = 40, px[2] = 40;
          break;
        case CellClass::kUnknown:
          px[0] = px[1] = px[2] = 128;
          break;
      }
    }
  }
  return img;
}

std::array<std::uint8_t, 3> PlacementColour(std::size_t i) {
  static constexpr std::array<std::array<std::uint8_t, 3>, 6> kColours = {{{230, 60, 40},
                                                                           {40, 200, 230},
                                                                           {250, 210, 40},
                                                                           {120, 220, 80},
                                                                           {220, 80, 220},
                                                                           {255, 150, 60}}};
  return kColours[i % kColours.size()];
}

absl::StatusOr<RgbImage> RenderPlacements(const Cloud& map, const Cloud& submap,
                                          const std::vector<Eigen::Isometry3d>& poses,
                                          const PlacementRenderParams& params) {
  if (map.empty() || submap.empty()) {
    return absl::InvalidArgumentError("nothing to draw: the map or the sub-map is empty");
  }
  if (poses.empty()) return absl::InvalidArgumentError("nothing to draw: no pose");
  for (const auto& T : poses) {
    if (!T.matrix().allFinite()) return absl::InvalidArgumentError("a pose is not finite");
  }
  if (!(params.cell >= 0.0) || !std::isfinite(params.cell) || params.max_side < 1) {
    return absl::InvalidArgumentError("cell must be finite and >= 0, max_side >= 1");
  }
  // Bounds over the map and every placed sub-map (finite points only).
  Eigen::AlignedBox2d box;
  float zmin = std::numeric_limits<float>::infinity(), zmax = -zmin;
  for (const auto& p : map) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    box.extend(Eigen::Vector2d(p.x, p.y));
    zmin = std::min(zmin, p.z);
    zmax = std::max(zmax, p.z);
  }
  std::vector<std::vector<Eigen::Vector2d>> placed(poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    placed[i].reserve(submap.size());
    for (const auto& p : submap) {
      const Eigen::Vector3d q = poses[i] * p.getVector3fMap().cast<double>();
      if (!q.allFinite()) continue;
      placed[i].push_back(q.head<2>());
      box.extend(q.head<2>());
    }
  }
  if (box.isEmpty()) return absl::InvalidArgumentError("no finite point to draw");
  const Eigen::Vector2d size = box.sizes().cwiseMax(1e-3);
  const double cell = params.cell > 0 ? params.cell : size.maxCoeff() / params.max_side;
  const double w = std::ceil(size.x() / cell) + 1, h = std::ceil(size.y() / cell) + 1;
  if (w * h > static_cast<double>(params.max_pixels)) {
    return absl::InvalidArgumentError(
        absl::StrCat("a ", w, " x ", h, " picture is above max_pixels: use a coarser cell"));
  }
  RgbImage img;
  img.width = static_cast<int>(w);
  img.height = static_cast<int>(h);
  img.rgb.assign(static_cast<std::size_t>(img.width) * img.height * 3, 16);
  auto pixel = [&](const Eigen::Vector2d& xy) -> std::uint8_t* {
    const int ix = static_cast<int>((xy.x() - box.min().x()) / cell);
    const int iy = img.height - 1 - static_cast<int>((xy.y() - box.min().y()) / cell);
    if (ix < 0 || iy < 0 || ix >= img.width || iy >= img.height) return nullptr;
    return &img.rgb[(static_cast<std::size_t>(iy) * img.width + ix) * 3];
  };
  // The map: the highest point of each pixel, grey from 60 (lowest) to 230 (highest).
  std::vector<float> top(static_cast<std::size_t>(img.width) * img.height,
                         -std::numeric_limits<float>::infinity());
  const float span = std::max(zmax - zmin, 1e-3f);
  for (const auto& p : map) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    std::uint8_t* px = pixel(Eigen::Vector2d(p.x, p.y));
    if (px == nullptr) continue;
    float& t = top[(px - img.rgb.data()) / 3];
    if (p.z <= t) continue;
    t = p.z;
    const auto g = static_cast<std::uint8_t>(60 + 170 * (p.z - zmin) / span);
    px[0] = px[1] = px[2] = g;
  }
  // The placements, the last first so that the best ends on top.
  for (std::size_t i = poses.size(); i-- > 0;) {
    const auto c = PlacementColour(i);
    for (const auto& xy : placed[i]) {
      if (std::uint8_t* px = pixel(xy)) std::copy(c.begin(), c.end(), px);
    }
  }
  return img;
}

absl::StatusOr<Cloud> OccupiedVoxelCentres(const std::string& bt,
                                           const OccupiedColumnsParams& params) {
  if (bt.empty()) return absl::InvalidArgumentError("empty OctoMap file");
  std::istringstream in(bt);
  octomap::OcTree tree(0.1);  // readBinary takes the file's resolution
  if (!tree.readBinary(in)) return absl::DataLossError("OctoMap cannot read the .bt file");
  const double res = tree.getResolution();
  Cloud out;
  for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it) {
    if (!tree.isNodeOccupied(*it)) continue;
    const double size = it.getSize();
    const int n = std::max(1, static_cast<int>(std::lround(size / res)));
    if (out.size() + static_cast<std::size_t>(n) * n > params.max_points) {
      return absl::ResourceExhaustedError(
          absl::StrCat("more than ", params.max_points, " occupied columns"));
    }
    const double x0 = it.getX() - size / 2 + res / 2, y0 = it.getY() - size / 2 + res / 2;
    const double z = it.getZ() + size / 2 - res / 2;
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) {
        out.push_back(PointT(static_cast<float>(x0 + i * res), static_cast<float>(y0 + j * res),
                             static_cast<float>(z)));
      }
    }
  }
  return out;
}

}  // namespace mapalign
