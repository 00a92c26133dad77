#include "core/sim/photogrammetry.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/cloud/filters.h"
#include "core/sim/raycast.h"
#include "core/sim/scene.h"

namespace mapalign {
namespace {

// A pinhole camera: R's columns are the image x (right), image y (down) and the optical axis, in
// the world frame.
struct Camera {
  Eigen::Vector3d centre;
  Eigen::Matrix3d R;
};

Camera MakeCamera(const Eigen::Vector3d& centre, const Eigen::Vector3d& axis) {
  const Eigen::Vector3d a = axis.normalized();
  const Eigen::Vector3d along(1, 0, 0);  // flight lines run along x
  const Eigen::Vector3d y = (along - along.dot(a) * a).normalized();
  Camera c;
  c.centre = centre;
  c.R.col(0) = y.cross(a);
  c.R.col(1) = y;
  c.R.col(2) = a;
  return c;
}

// The accepted samples (with their shaded colour), the image each came from, and the slab the
// scene occupies.
struct PhotoSamples {
  std::vector<ColourSample> samples;
  std::vector<int> image;                // per sample
  std::vector<Eigen::Vector3d> centres;  // per image
  double z_lo = 0, z_top = 0;            // [m]
};

// Images whose footprint may cover each xy bin.
struct FootprintIndex {
  Eigen::Vector2d origin;
  double bin = 8.0;
  int nx = 0, ny = 0;
  std::vector<std::vector<int>> images;
  const std::vector<int>* At(const Eigen::Vector3d& p) const {
    const int ix = static_cast<int>(std::floor((p.x() - origin.x()) / bin));
    const int iy = static_cast<int>(std::floor((p.y() - origin.y()) / bin));
    if (ix < 0 || iy < 0 || ix >= nx || iy >= ny) return nullptr;
    return &images[static_cast<std::size_t>(ix) + nx * iy];
  }
};

double SceneTop(const SceneGeometry& g) {
  double top = g.ground.nx > 0 ? g.ground.MaxHeight() : 0.0;
  for (const auto& b : g.boxes) {
    top = std::max(top, b.T_world_box.translation().z() +
                            (b.T_world_box.linear().cwiseAbs() * b.half_extents).z());
  }
  for (const auto& c : g.cylinders) top = std::max(top, c.base.z() + c.height);
  return top;
}

// Every image's accepted samples (seen twice, not void, not under cover), noisy, not thinned.
absl::StatusOr<PhotoSamples> CastPhotoSamples(const SiteModel& site, const PhotogrammetryParams& p,
                                              PhotogrammetryStats* stats) {
  if (!(p.altitude > 1) || !(p.hfov > 0 && p.hfov < 2.6) || !(p.vfov > 0 && p.vfov < 2.6) ||
      !(p.front_overlap >= 0 && p.front_overlap <= 0.95) ||
      !(p.side_overlap >= 0 && p.side_overlap <= 0.95) || p.margin < 0 ||
      !(p.oblique_tilt >= 0 && p.oblique_tilt < 1.3) || !(p.ray_spacing > 0) ||
      !(p.max_range > 0) || p.max_checks < 1 || p.visibility_tolerance < 0 || p.noise_base < 0 ||
      p.noise_per_m2 < 0 || !(p.outlier_fraction >= 0 && p.outlier_fraction < 0.5) || p.voxel < 0 ||
      !(p.sun_direction.norm() > 0) || !(p.ambient >= 0 && p.ambient <= 1) ||
      !(p.colour_noise >= 0)) {
    return absl::InvalidArgumentError("photogrammetry: bad parameters");
  }
  if (!((site.max_xy - site.min_xy).minCoeff() > 0)) {
    return absl::InvalidArgumentError("photogrammetry: the site has no extent");
  }
  PhotogrammetryStats& st = *stats;
  st = {};
  const SceneGeometry& geo = site.geometry;
  double z_ref = 0.0, z_lo = 0.0;
  if (geo.ground.nx > 0 && !geo.ground.z.empty()) {
    std::vector<float> z = geo.ground.z;
    std::nth_element(z.begin(), z.begin() + z.size() / 2, z.end());
    z_ref = z[z.size() / 2];
    z_lo = *std::min_element(z.begin(), z.end());
  }
  const double z_top = std::max(SceneTop(geo), z_lo);

  // The flight: lines along x, stations along each line, five images per station.
  const double tx = std::tan(0.5 * p.hfov), ty = std::tan(0.5 * p.vfov);
  const double line_gap = std::max(1.0, (1 - p.side_overlap) * 2 * p.altitude * tx);
  const double station_gap = std::max(1.0, (1 - p.front_overlap) * 2 * p.altitude * ty);
  const Eigen::Vector2d lo = site.min_xy - Eigen::Vector2d::Constant(p.margin);
  const Eigen::Vector2d hi = site.max_xy + Eigen::Vector2d::Constant(p.margin);
  const int lines = static_cast<int>(std::ceil((hi.y() - lo.y()) / line_gap)) + 1;
  const int per_line = static_cast<int>(std::ceil((hi.x() - lo.x()) / station_gap)) + 1;
  std::vector<Camera> cams;
  const double st_tilt = std::sin(p.oblique_tilt), ct_tilt = std::cos(p.oblique_tilt);
  for (int l = 0; l < lines; ++l) {
    for (int s = 0; s < per_line; ++s) {
      // Serpentine order, as flown; the order does not change the map.
      const int sx = l % 2 == 0 ? s : per_line - 1 - s;
      const Eigen::Vector3d c(lo.x() + sx * station_gap, lo.y() + l * line_gap, z_ref + p.altitude);
      cams.push_back(MakeCamera(c, Eigen::Vector3d(0, 0, -1)));
      if (!p.obliques) continue;
      for (int k = 0; k < 4; ++k) {
        const double phi = k * M_PI / 2;
        cams.push_back(MakeCamera(
            c, Eigen::Vector3d(st_tilt * std::cos(phi), st_tilt * std::sin(phi), -ct_tilt)));
      }
    }
  }
  st.stations = lines * per_line;
  st.images = static_cast<int>(cams.size());
  const int n_images = st.images;

  // Footprints: where each image's frustum meets the slab [z_lo, z_top], clipped to max_range.
  FootprintIndex index;
  index.origin = lo - Eigen::Vector2d::Constant(p.max_range);
  index.nx = static_cast<int>(std::ceil((hi.x() - lo.x() + 2 * p.max_range) / index.bin)) + 1;
  index.ny = static_cast<int>(std::ceil((hi.y() - lo.y() + 2 * p.max_range) / index.bin)) + 1;
  index.images.resize(static_cast<std::size_t>(index.nx) * index.ny);
  for (int i = 0; i < n_images; ++i) {
    const Camera& c = cams[i];
    Eigen::Vector2d flo = c.centre.head<2>(), fhi = flo;
    for (int a = 0; a <= 6; ++a) {
      for (int b = 0; b <= 6; ++b) {
        const Eigen::Vector3d d =
            (c.R * Eigen::Vector3d(tx * (a / 3.0 - 1), ty * (b / 3.0 - 1), 1)).normalized();
        for (const double zp : {z_lo - 1.0, z_top + 1.0}) {
          double t = p.max_range;
          if (d.z() < -1e-9) t = std::min(t, std::max(0.0, (zp - c.centre.z()) / d.z()));
          const Eigen::Vector2d q = (c.centre + t * d).head<2>();
          flo = flo.cwiseMin(q);
          fhi = fhi.cwiseMax(q);
        }
      }
    }
    const int x0 = std::max(0, static_cast<int>((flo.x() - index.origin.x()) / index.bin) - 1);
    const int y0 = std::max(0, static_cast<int>((flo.y() - index.origin.y()) / index.bin) - 1);
    const int x1 =
        std::min(index.nx - 1, static_cast<int>((fhi.x() - index.origin.x()) / index.bin) + 1);
    const int y1 =
        std::min(index.ny - 1, static_cast<int>((fhi.y() - index.origin.y()) / index.bin) + 1);
    for (int y = y0; y <= y1; ++y) {
      for (int x = x0; x <= x1; ++x)
        index.images[static_cast<std::size_t>(x) + index.nx * y].push_back(i);
    }
  }

  const RayCaster caster(geo);
  const auto sees = [&](int j, const Eigen::Vector3d& q) {
    const Camera& c = cams[j];
    const Eigen::Vector3d v = q - c.centre;
    const double dist = v.norm();
    if (!(dist > 1e-6) || dist > p.max_range) return false;
    const Eigen::Vector3d l = c.R.transpose() * v;
    if (l.z() <= 0 || std::abs(l.x()) > tx * l.z() || std::abs(l.y()) > ty * l.z()) return false;
    return true;
  };
  // Where the source tile had no data (water, outside its outline) nothing is reconstructed.
  const HeightGrid& g = geo.ground;
  const bool has_void = g.nx > 0 && site.ground_void.size() == g.z.size();
  const auto in_void = [&](const Eigen::Vector3d& q) {
    if (!has_void) return false;
    const int ix =
        std::clamp(static_cast<int>(std::lround((q.x() - g.origin.x()) / g.cell)), 0, g.nx - 1);
    const int iy =
        std::clamp(static_cast<int>(std::lround((q.y() - g.origin.y()) / g.cell)), 0, g.ny - 1);
    return site.ground_void[static_cast<std::size_t>(ix) + g.nx * iy] != 0;
  };
  const double du = p.ray_spacing / p.altitude;
  const int nu = std::max(1, static_cast<int>(std::ceil(2 * tx / du)));
  const int nv = std::max(1, static_cast<int>(std::ceil(2 * ty / du)));
  const Eigen::Vector3d sun = p.sun_direction.normalized();
  std::vector<std::vector<ColourSample>> per_image(n_images);
  std::vector<std::size_t> hits(n_images, 0);
#pragma omp parallel for schedule(dynamic)
  for (int i = 0; i < n_images; ++i) {
    const Camera& c = cams[i];
    const std::uint64_t key = SplitMix64(p.seed * 1000003ULL + static_cast<std::uint64_t>(i));
    auto& out = per_image[i];
    for (int v = 0; v < nv; ++v) {
      for (int u = 0; u < nu; ++u) {
        const std::uint64_t k = SplitMix64(key + 8 * (static_cast<std::uint64_t>(v) * nu + u));
        const double iu = -tx + (u + HashUniform(k)) * (2 * tx / nu);
        const double iv = -ty + (v + HashUniform(k + 1)) * (2 * ty / nv);
        const Eigen::Vector3d d = (c.R * Eigen::Vector3d(iu, iv, 1)).normalized();
        const auto hit = caster.Cast(c.centre, d, p.max_range);
        if (!hit) continue;
        ++hits[i];
        // The second view: other images covering the sample, from a hashed start, a few casts.
        const std::vector<int>* cand = index.At(hit->point);
        if (cand == nullptr || cand->empty()) continue;
        const std::size_t n = cand->size();
        const std::size_t start = SplitMix64(k + 2) % n;
        bool seen = false;
        int checks = 0;
        for (std::size_t m = 0; m < n && !seen && checks < p.max_checks; ++m) {
          const int j = (*cand)[(start + m) % n];
          if (j == i || !sees(j, hit->point)) continue;
          ++checks;
          const Eigen::Vector3d w = hit->point - cams[j].centre;
          const double dist = w.norm();
          const auto h2 = caster.Cast(cams[j].centre, w, dist + p.visibility_tolerance);
          seen = h2.has_value() && h2->range >= dist - p.visibility_tolerance;
        }
        if (!seen || in_void(hit->point)) continue;
        if (p.reject_under_cover) {
          // Under a crown or an overhang: shadowed, matching fails there.
          const Eigen::Vector3d up_from = hit->point + 0.05 * hit->normal;
          if (caster.Cast(up_from, Eigen::Vector3d::UnitZ(), z_top - up_from.z() + 1.0, 0.02)) {
            continue;
          }
        }
        const double sigma = p.noise_base + p.noise_per_m2 * hit->range * hit->range;
        const Eigen::Vector3d q = hit->point + d * (sigma * HashGaussian(k + 3));
        // Lambertian shading of the surface's albedo under the sun, plus sensor noise.
        const double light = p.ambient + (1.0 - p.ambient) * std::max(0.0, hit->normal.dot(sun));
        Eigen::Vector3f rgb;
        for (int ch = 0; ch < 3; ++ch) {
          const double c =
              hit->albedo[ch] * light + p.colour_noise * HashGaussian(SplitMix64(k + 4) + ch);
          rgb[ch] = static_cast<float>(std::clamp(c, 0.0, 1.0));
        }
        out.push_back({q.cast<float>(), rgb});
      }
    }
  }
  st.rays = static_cast<std::size_t>(n_images) * nu * nv;
  PhotoSamples out;
  for (int i = 0; i < n_images; ++i) {
    st.hits += hits[i];
    out.centres.push_back(cams[i].centre);
    for (const ColourSample& q : per_image[i]) {
      out.samples.push_back(q);
      out.image.push_back(i);
    }
  }
  st.accepted = out.samples.size();
  if (out.samples.empty())
    return absl::InvalidArgumentError("photogrammetry: no sample seen twice");
  out.z_lo = z_lo;
  out.z_top = z_top;
  return out;
}

// Outliers, so that they make `fraction` of them plus `inliers`: half uniform in the site's box,
// half mismatches along a sample's viewing ray (1-10 m off); random colours.
std::vector<ColourSample> MakeOutliers(const PhotoSamples& r, const SiteModel& site,
                                       const PhotogrammetryParams& p, std::size_t inliers) {
  const auto n_out = static_cast<std::size_t>(
      std::llround(static_cast<double>(inliers) * p.outlier_fraction / (1 - p.outlier_fraction)));
  const std::uint64_t okey = SplitMix64(p.seed ^ 0x0071e5ULL);
  std::vector<ColourSample> out;
  out.reserve(n_out);
  const std::size_t n = r.samples.size();
  for (std::size_t o = 0; o < n_out; ++o) {
    const std::uint64_t k = SplitMix64(okey + 8 * o);
    Eigen::Vector3d q;
    if (o % 2 == 0) {
      q = Eigen::Vector3d(
          site.min_xy.x() + HashUniform(k) * (site.max_xy.x() - site.min_xy.x()),
          site.min_xy.y() + HashUniform(k + 1) * (site.max_xy.y() - site.min_xy.y()),
          r.z_lo - 2.0 + HashUniform(k + 2) * (r.z_top - r.z_lo + 12.0));
    } else {
      const std::size_t i = std::min(n - 1, static_cast<std::size_t>(HashUniform(k) * n));
      const Eigen::Vector3d ps = r.samples[i].p.cast<double>();
      const Eigen::Vector3d d = (ps - r.centres[r.image[i]]).normalized();
      const double shift = (1.0 + 9.0 * HashUniform(k + 1)) * (HashUniform(k + 2) < 0.5 ? -1 : 1);
      q = ps + shift * d;
    }
    const Eigen::Vector3f rgb(static_cast<float>(HashUniform(k + 3)),
                              static_cast<float>(HashUniform(k + 4)),
                              static_cast<float>(HashUniform(k + 5)));
    out.push_back({q.cast<float>(), rgb});
  }
  return out;
}

}  // namespace

absl::StatusOr<CloudPtr> SimulatePhotogrammetryMap(const SiteModel& site,
                                                   const PhotogrammetryParams& p,
                                                   PhotogrammetryStats* stats) {
  PhotogrammetryStats local_stats;
  PhotogrammetryStats& st = stats != nullptr ? *stats : local_stats;
  auto r = CastPhotoSamples(site, p, &st);
  if (!r.ok()) return r.status();
  Cloud inliers;
  inliers.reserve(r->samples.size());
  for (const ColourSample& q : r->samples) inliers.push_back(PointT(q.p.x(), q.p.y(), q.p.z()));
  inliers.width = static_cast<std::uint32_t>(inliers.size());
  inliers.height = 1;
  CloudPtr out;
  if (p.voxel > 0) {
    auto thinned = VoxelDownsample(inliers, p.voxel);
    if (!thinned.ok()) return thinned.status();
    out = *thinned;
  } else {
    out = std::make_shared<Cloud>(inliers);
  }
  st.inliers = out->size();
  const std::vector<ColourSample> outliers = MakeOutliers(*r, site, p, st.inliers);
  for (const ColourSample& q : outliers) out->push_back(PointT(q.p.x(), q.p.y(), q.p.z()));
  st.outliers = outliers.size();
  out->width = static_cast<std::uint32_t>(out->size());
  out->height = 1;
  out->is_dense = true;
  return out;
}

absl::StatusOr<ColourCloudPtr> SimulateColouredPhotogrammetryMap(const SiteModel& site,
                                                                 const PhotogrammetryParams& p,
                                                                 PhotogrammetryStats* stats) {
  PhotogrammetryStats local_stats;
  PhotogrammetryStats& st = stats != nullptr ? *stats : local_stats;
  auto r = CastPhotoSamples(site, p, &st);
  if (!r.ok()) return r.status();
  ColourCloudPtr out;
  if (p.voxel > 0) {
    auto thinned = ColourVoxelDownsample(r->samples, p.voxel);
    if (!thinned.ok()) return thinned.status();
    out = *thinned;
  } else {
    out = std::make_shared<ColourCloud>();
    for (const ColourSample& q : r->samples) {
      out->push_back(MakeColourPoint(q.p, q.rgb.cast<double>()));
    }
  }
  st.inliers = out->size();
  const std::vector<ColourSample> outliers = MakeOutliers(*r, site, p, st.inliers);
  for (const ColourSample& q : outliers) out->push_back(MakeColourPoint(q.p, q.rgb.cast<double>()));
  st.outliers = outliers.size();
  out->width = static_cast<std::uint32_t>(out->size());
  out->height = 1;
  out->is_dense = true;
  return out;
}

}  // namespace mapalign
