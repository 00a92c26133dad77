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

// CastPhotoSamples' parameter checks: true when any is out of range.
bool BadPhotoParams(const PhotogrammetryParams& p) {
  return !(p.altitude > 1) || !(p.hfov > 0 && p.hfov < 2.6) || !(p.vfov > 0 && p.vfov < 2.6) ||
         !(p.front_overlap >= 0 && p.front_overlap <= 0.95) ||
         !(p.side_overlap >= 0 && p.side_overlap <= 0.95) || p.margin < 0 ||
         !(p.oblique_tilt >= 0 && p.oblique_tilt < 1.3) || !(p.ray_spacing > 0) ||
         !(p.max_range > 0) || p.max_checks < 1 || p.visibility_tolerance < 0 || p.noise_base < 0 ||
         p.noise_per_m2 < 0 || !(p.outlier_fraction >= 0 && p.outlier_fraction < 0.5) ||
         p.voxel < 0 || !(p.sun_direction.norm() > 0) || !(p.ambient >= 0 && p.ambient <= 1) ||
         !(p.colour_noise >= 0);
}

// Heights of the scene: the terrain's median (the flight's reference) and lowest, and the top of
// everything; [z_lo, z_top] is the slab the scene occupies.
struct SceneSlab {
  double z_ref = 0.0, z_lo = 0.0, z_top = 0.0;  // [m]
};

// The slab of `geo` (z_ref and z_lo 0 without a terrain grid).
SceneSlab MeasureSlab(const SceneGeometry& geo) {
  SceneSlab s;
  if (geo.ground.nx > 0 && !geo.ground.z.empty()) {
    std::vector<float> z = geo.ground.z;
    std::nth_element(z.begin(), z.begin() + z.size() / 2, z.end());
    s.z_ref = z[z.size() / 2];
    s.z_lo = *std::min_element(z.begin(), z.end());
  }
  s.z_top = std::max(SceneTop(geo), s.z_lo);
  return s;
}

// The flight's images, and what they were planned from.
struct Flight {
  std::vector<Camera> cams;
  int stations = 0;
  double tx = 0, ty = 0;   // tangents of the half fields of view (across, along track)
  Eigen::Vector2d lo, hi;  // the site's extent plus the margin [m]
};

// The flight: lines along x, stations along each line, five images per station (a nadir one
// and, with obliques, four tilted ones), at `altitude` above z_ref.
Flight PlanFlight(const SiteModel& site, const PhotogrammetryParams& p, double z_ref) {
  Flight f;
  f.tx = std::tan(0.5 * p.hfov);
  f.ty = std::tan(0.5 * p.vfov);
  const double line_gap = std::max(1.0, (1 - p.side_overlap) * 2 * p.altitude * f.tx);
  const double station_gap = std::max(1.0, (1 - p.front_overlap) * 2 * p.altitude * f.ty);
  f.lo = site.min_xy - Eigen::Vector2d::Constant(p.margin);
  f.hi = site.max_xy + Eigen::Vector2d::Constant(p.margin);
  const Eigen::Vector2d lo = f.lo, hi = f.hi;
  const int lines = static_cast<int>(std::ceil((hi.y() - lo.y()) / line_gap)) + 1;
  const int per_line = static_cast<int>(std::ceil((hi.x() - lo.x()) / station_gap)) + 1;
  const double st_tilt = std::sin(p.oblique_tilt), ct_tilt = std::cos(p.oblique_tilt);
  for (int l = 0; l < lines; ++l) {
    for (int s = 0; s < per_line; ++s) {
      // Serpentine order, as flown; the order does not change the map.
      const int sx = l % 2 == 0 ? s : per_line - 1 - s;
      const Eigen::Vector3d c(lo.x() + sx * station_gap, lo.y() + l * line_gap, z_ref + p.altitude);
      f.cams.push_back(MakeCamera(c, Eigen::Vector3d(0, 0, -1)));
      if (!p.obliques) continue;
      for (int k = 0; k < 4; ++k) {
        const double phi = k * M_PI / 2;
        f.cams.push_back(MakeCamera(
            c, Eigen::Vector3d(st_tilt * std::cos(phi), st_tilt * std::sin(phi), -ct_tilt)));
      }
    }
  }
  f.stations = lines * per_line;
  return f;
}

// Footprints: where each image's frustum meets the slab [z_lo, z_top], clipped to max_range,
// indexed per xy bin.
FootprintIndex IndexFootprints(const Flight& f, const SceneSlab& slab,
                               const PhotogrammetryParams& p) {
  const double tx = f.tx, ty = f.ty;
  const Eigen::Vector2d lo = f.lo, hi = f.hi;
  const int n_images = static_cast<int>(f.cams.size());
  FootprintIndex index;
  index.origin = lo - Eigen::Vector2d::Constant(p.max_range);
  index.nx = static_cast<int>(std::ceil((hi.x() - lo.x() + 2 * p.max_range) / index.bin)) + 1;
  index.ny = static_cast<int>(std::ceil((hi.y() - lo.y() + 2 * p.max_range) / index.bin)) + 1;
  index.images.resize(static_cast<std::size_t>(index.nx) * index.ny);
  for (int i = 0; i < n_images; ++i) {
    const Camera& c = f.cams[i];
    Eigen::Vector2d flo = c.centre.head<2>(), fhi = flo;
    for (int a = 0; a <= 6; ++a) {
      for (int b = 0; b <= 6; ++b) {
        const Eigen::Vector3d d =
            (c.R * Eigen::Vector3d(tx * (a / 3.0 - 1), ty * (b / 3.0 - 1), 1)).normalized();
        for (const double zp : {slab.z_lo - 1.0, slab.z_top + 1.0}) {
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
  return index;
}

// Whether `q` is in the field of view of camera `c` (half-angle tangents tx, ty) within
// max_range.
bool Sees(const Camera& c, const Eigen::Vector3d& q, double tx, double ty, double max_range) {
  const Eigen::Vector3d v = q - c.centre;
  const double dist = v.norm();
  if (!(dist > 1e-6) || dist > max_range) return false;
  const Eigen::Vector3d l = c.R.transpose() * v;
  if (l.z() <= 0 || std::abs(l.x()) > tx * l.z() || std::abs(l.y()) > ty * l.z()) return false;
  return true;
}

// Where the source tile had no data (water, outside its outline): nothing is reconstructed
// there. Never true when the site has no void mask matching its terrain grid.
struct VoidTest {
  const HeightGrid& g;
  const std::vector<std::uint8_t>& ground_void;
  bool has_void;

  bool operator()(const Eigen::Vector3d& q) const {
    if (!has_void) return false;
    const int ix =
        std::clamp(static_cast<int>(std::lround((q.x() - g.origin.x()) / g.cell)), 0, g.nx - 1);
    const int iy =
        std::clamp(static_cast<int>(std::lround((q.y() - g.origin.y()) / g.cell)), 0, g.ny - 1);
    return ground_void[static_cast<std::size_t>(ix) + g.nx * iy] != 0;
  }
};

// What every image's casts read: the flight, its footprints, the scene, the void mask.
struct PhotoCast {
  const Flight& flight;
  const FootprintIndex& index;
  const RayCaster& caster;
  const VoidTest& in_void;
  const PhotogrammetryParams& p;
  double z_top;         // the scene's top [m]
  Eigen::Vector3d sun;  // unit, towards the sun
};

// The second view of image i's sample at `point` (ray key k): other images covering it, from a
// hashed start, at most max_checks casts; true when one of them sees it unoccluded.
bool SeenTwice(const PhotoCast& pc, int i, const Eigen::Vector3d& point, std::uint64_t k) {
  const std::vector<Camera>& cams = pc.flight.cams;
  const PhotogrammetryParams& p = pc.p;
  const std::vector<int>* cand = pc.index.At(point);
  if (cand == nullptr || cand->empty()) return false;
  const std::size_t n = cand->size();
  const std::size_t start = SplitMix64(k + 2) % n;
  bool seen = false;
  int checks = 0;
  for (std::size_t m = 0; m < n && !seen && checks < p.max_checks; ++m) {
    const int j = (*cand)[(start + m) % n];
    if (j == i || !Sees(cams[j], point, pc.flight.tx, pc.flight.ty, p.max_range)) continue;
    ++checks;
    const Eigen::Vector3d w = point - cams[j].centre;
    const double dist = w.norm();
    const auto h2 = pc.caster.Cast(cams[j].centre, w, dist + p.visibility_tolerance);
    seen = h2.has_value() && h2->range >= dist - p.visibility_tolerance;
  }
  return seen;
}

// Whether anything is straight above a hit: under a crown or an overhang it is shadowed, and
// matching fails there.
bool UnderCover(const RayCaster& caster, const RayHit& hit, double z_top) {
  const Eigen::Vector3d up_from = hit.point + 0.05 * hit.normal;
  return caster.Cast(up_from, Eigen::Vector3d::UnitZ(), z_top - up_from.z() + 1.0, 0.02)
      .has_value();
}

// The sample of a hit along unit ray d (ray key k): moved along the ray by depth noise growing
// with range, coloured by Lambertian shading of its albedo under the sun plus sensor noise.
ColourSample NoisySample(const RayHit& hit, const Eigen::Vector3d& d, std::uint64_t k,
                         const PhotogrammetryParams& p, const Eigen::Vector3d& sun) {
  const double sigma = p.noise_base + p.noise_per_m2 * hit.range * hit.range;
  const Eigen::Vector3d q = hit.point + d * (sigma * HashGaussian(k + 3));
  const double light = p.ambient + (1.0 - p.ambient) * std::max(0.0, hit.normal.dot(sun));
  Eigen::Vector3f rgb;
  for (int ch = 0; ch < 3; ++ch) {
    const double c = hit.albedo[ch] * light + p.colour_noise * HashGaussian(SplitMix64(k + 4) + ch);
    rgb[ch] = static_cast<float>(std::clamp(c, 0.0, 1.0));
  }
  return {q.cast<float>(), rgb};
}

// The rays cast per image: nu x nv, about ray_spacing apart on the ground at the nadir distance.
struct RayGrid {
  int nu = 1, nv = 1;
};

// The ray grid of the flight's images.
RayGrid RaysPerImage(const Flight& f, const PhotogrammetryParams& p) {
  const double du = p.ray_spacing / p.altitude;
  RayGrid r;
  r.nu = std::max(1, static_cast<int>(std::ceil(2 * f.tx / du)));
  r.nv = std::max(1, static_cast<int>(std::ceil(2 * f.ty / du)));
  return r;
}

// Per image: its accepted samples, and how many of its rays met a surface.
struct ImageSamples {
  std::vector<std::vector<ColourSample>> per_image;
  std::vector<std::size_t> hits;
};

// Casts every image's jittered rays (images in parallel; hashed per image and ray, so the same on
// any thread count) and keeps the hits seen twice, not void, not under cover (when rejected).
ImageSamples CastImages(const PhotoCast& pc, const RayGrid& rays) {
  const std::vector<Camera>& cams = pc.flight.cams;
  const PhotogrammetryParams& p = pc.p;
  const double tx = pc.flight.tx, ty = pc.flight.ty;
  const int nu = rays.nu, nv = rays.nv;
  const int n_images = static_cast<int>(cams.size());
  ImageSamples r;
  r.per_image.resize(n_images);
  r.hits.assign(n_images, 0);
#pragma omp parallel for schedule(dynamic)
  for (int i = 0; i < n_images; ++i) {
    const Camera& c = cams[i];
    const std::uint64_t key = SplitMix64(p.seed * 1000003ULL + static_cast<std::uint64_t>(i));
    auto& out = r.per_image[i];
    for (int v = 0; v < nv; ++v) {
      for (int u = 0; u < nu; ++u) {
        const std::uint64_t k = SplitMix64(key + 8 * (static_cast<std::uint64_t>(v) * nu + u));
        const double iu = -tx + (u + HashUniform(k)) * (2 * tx / nu);
        const double iv = -ty + (v + HashUniform(k + 1)) * (2 * ty / nv);
        const Eigen::Vector3d d = (c.R * Eigen::Vector3d(iu, iv, 1)).normalized();
        const auto hit = pc.caster.Cast(c.centre, d, p.max_range);
        if (!hit) continue;
        ++r.hits[i];
        if (!SeenTwice(pc, i, hit->point, k) || pc.in_void(hit->point)) continue;
        if (p.reject_under_cover && UnderCover(pc.caster, *hit, pc.z_top)) continue;
        out.push_back(NoisySample(*hit, d, k, p, pc.sun));
      }
    }
  }
  return r;
}

// Every image's samples in image order, each with its image, and the images' centres; adds the
// hits to `st`.
PhotoSamples GatherSamples(const ImageSamples& cast, const std::vector<Camera>& cams,
                           PhotogrammetryStats* st) {
  PhotoSamples out;
  for (std::size_t i = 0; i < cams.size(); ++i) {
    st->hits += cast.hits[i];
    out.centres.push_back(cams[i].centre);
    for (const ColourSample& q : cast.per_image[i]) {
      out.samples.push_back(q);
      out.image.push_back(static_cast<int>(i));
    }
  }
  return out;
}

// Every image's accepted samples (seen twice, not void, not under cover), noisy, not thinned.
absl::StatusOr<PhotoSamples> CastPhotoSamples(const SiteModel& site, const PhotogrammetryParams& p,
                                              PhotogrammetryStats* stats) {
  if (BadPhotoParams(p)) return absl::InvalidArgumentError("photogrammetry: bad parameters");
  if (!((site.max_xy - site.min_xy).minCoeff() > 0)) {
    return absl::InvalidArgumentError("photogrammetry: the site has no extent");
  }
  PhotogrammetryStats& st = *stats;
  st = {};
  const SceneGeometry& geo = site.geometry;
  const SceneSlab slab = MeasureSlab(geo);
  const Flight flight = PlanFlight(site, p, slab.z_ref);
  st.stations = flight.stations;
  st.images = static_cast<int>(flight.cams.size());
  const FootprintIndex index = IndexFootprints(flight, slab, p);

  const RayCaster caster(geo);
  const HeightGrid& g = geo.ground;
  const VoidTest in_void{g, site.ground_void, g.nx > 0 && site.ground_void.size() == g.z.size()};
  const PhotoCast cast{flight, index, caster, in_void, p, slab.z_top, p.sun_direction.normalized()};
  const RayGrid rays = RaysPerImage(flight, p);
  const ImageSamples per_image = CastImages(cast, rays);
  st.rays = static_cast<std::size_t>(st.images) * rays.nu * rays.nv;
  PhotoSamples out = GatherSamples(per_image, flight.cams, &st);
  st.accepted = out.samples.size();
  if (out.samples.empty())
    return absl::InvalidArgumentError("photogrammetry: no sample seen twice");
  out.z_lo = slab.z_lo;
  out.z_top = slab.z_top;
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
