#include "core/sim/scene.h"

#include <cmath>
#include <limits>
#include <random>
#include <vector>

namespace mapalign {
namespace {

struct Box {
  Eigen::Vector2d centre;
  Eigen::Vector3d size;  // x, y footprint and height
  double yaw;
};

struct Cylinder {
  Eigen::Vector2d centre;
  double radius;
  double height;
};

struct Layout {
  std::vector<Box> boxes;
  std::vector<Cylinder> cylinders;
};

Layout MakeLayout(const SceneParams& p) {
  std::mt19937_64 rng(p.layout_seed);
  std::uniform_real_distribution<double> pos(-p.extent / 2 + 2, p.extent / 2 - 2);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Layout l;
  for (int i = 0; i < p.objects; ++i) {
    const Eigen::Vector2d c(pos(rng), pos(rng));
    if (unit(rng) < 0.7) {
      l.boxes.push_back(
          {c, Eigen::Vector3d(0.8 + 3.5 * unit(rng), 0.8 + 3.5 * unit(rng), 0.6 + 4.0 * unit(rng)),
           M_PI * unit(rng)});
    } else {
      l.cylinders.push_back({c, 0.2 + 0.8 * unit(rng), 1.0 + 5.0 * unit(rng)});
    }
  }
  // Two long walls, as of buildings at the site's edge: large structure that fixes the layout.
  l.boxes.push_back(
      {Eigen::Vector2d(0, p.extent / 2 - 1), Eigen::Vector3d(p.extent * 0.6, 0.4, 6), 0.05});
  l.boxes.push_back(
      {Eigen::Vector2d(-p.extent / 2 + 1, 0), Eigen::Vector3d(0.4, p.extent * 0.5, 4), 0.0});
  return l;
}

// Ground height: a gentle slope and undulation, so that the ground is not a perfect plane.
double GroundZ(double x, double y) { return 0.02 * x + 0.15 * std::sin(0.2 * y); }

// True when `xy` lies in the footprint of one of the layout's boxes or cylinders.
bool InsideObject(const Layout& layout, const Eigen::Vector2d& xy) {
  for (const auto& b : layout.boxes) {
    const Eigen::Rotation2Dd r(-b.yaw);
    const Eigen::Vector2d l = r * (xy - b.centre);
    if (std::abs(l.x()) < b.size.x() / 2 && std::abs(l.y()) < b.size.y() / 2) return true;
  }
  for (const auto& c : layout.cylinders) {
    if ((xy - c.centre).norm() < c.radius) return true;
  }
  return false;
}

// The cloud being sampled: each sample inside the crop gets Gaussian noise on every axis, drawn
// from the generator the caller passes (one for the whole scene, so the draws keep their order).
class SurfaceSampler {
 public:
  SurfaceSampler(const SceneParams& p, Cloud* cloud) : p_(p), noise_(0.0, p.noise), cloud_(cloud) {}

  // Appends `q` plus noise, unless it lies outside the crop.
  void Emit(const Eigen::Vector3d& q, std::mt19937_64& rng) {
    if (p_.crop_radius > 0 && (q.head<2>() - p_.crop_centre).norm() > p_.crop_radius) return;
    cloud_->push_back(PointT(static_cast<float>(q.x() + noise_(rng)),
                             static_cast<float>(q.y() + noise_(rng)),
                             static_cast<float>(q.z() + noise_(rng))));
  }

 private:
  const SceneParams& p_;
  std::normal_distribution<double> noise_;
  Cloud* cloud_;
};

// Samples the ground on a jittered grid, leaving out the objects' footprints.
void SampleGround(const SceneParams& p, const Layout& layout, std::mt19937_64& rng,
                  SurfaceSampler& out) {
  std::uniform_real_distribution<double> jitter(-0.5, 0.5);
  const double h = p.spacing;
  for (double x = -p.extent / 2; x < p.extent / 2; x += h) {
    for (double y = -p.extent / 2; y < p.extent / 2; y += h) {
      const double gx = x + h * jitter(rng), gy = y + h * jitter(rng);
      if (p.crop_radius > 0 && (Eigen::Vector2d(gx, gy) - p.crop_centre).norm() > p.crop_radius) {
        continue;
      }
      if (InsideObject(layout, {gx, gy})) continue;
      out.Emit({gx, gy, GroundZ(gx, gy)}, rng);
    }
  }
}

// Samples a box standing on the ground: its four side faces and, where it is seen, its top.
void SampleBox(const Box& b, const SceneParams& p, std::mt19937_64& rng, SurfaceSampler& out) {
  const double h = p.spacing;
  const Eigen::Rotation2Dd r(b.yaw);
  const double base = GroundZ(b.centre.x(), b.centre.y());
  const Eigen::Vector3d s = b.size;
  // Side faces.
  for (int face = 0; face < 4; ++face) {
    const bool along_x = face < 2;
    const double half_w = (along_x ? s.x() : s.y()) / 2;
    const double off = (along_x ? s.y() : s.x()) / 2 * (face % 2 == 0 ? 1 : -1);
    for (double u = -half_w; u < half_w; u += h) {
      for (double z = 0; z < s.z(); z += h) {
        // Photogrammetry sees little of the lowest part of walls (occluded, shadowed).
        if (p.aerial && z < 0.3) continue;
        const Eigen::Vector2d l = along_x ? Eigen::Vector2d(u, off) : Eigen::Vector2d(off, u);
        const Eigen::Vector2d xy = b.centre + r * l;
        out.Emit({xy.x(), xy.y(), base + z}, rng);
      }
    }
  }
  // Top face: LiDAR on a ground robot does not see the roofs of tall objects.
  if (p.aerial || s.z() < 1.2) {
    for (double u = -s.x() / 2; u < s.x() / 2; u += h) {
      for (double v = -s.y() / 2; v < s.y() / 2; v += h) {
        const Eigen::Vector2d xy = b.centre + r * Eigen::Vector2d(u, v);
        out.Emit({xy.x(), xy.y(), base + s.z()}, rng);
      }
    }
  }
}

// Samples a cylinder standing on the ground: its side and, from the air, its top disc.
void SampleCylinder(const Cylinder& c, const SceneParams& p, std::mt19937_64& rng,
                    SurfaceSampler& out) {
  const double h = p.spacing;
  const double base = GroundZ(c.centre.x(), c.centre.y());
  const double dtheta = h / c.radius;
  for (double t = 0; t < 2 * M_PI; t += dtheta) {
    for (double z = 0; z < c.height; z += h) {
      if (p.aerial && z < 0.3) continue;
      out.Emit(
          {c.centre.x() + c.radius * std::cos(t), c.centre.y() + c.radius * std::sin(t), base + z},
          rng);
    }
  }
  if (p.aerial) {
    for (double rr = 0; rr < c.radius; rr += h) {
      for (double t = 0; t < 2 * M_PI; t += h / std::max(rr, h)) {
        out.Emit(
            {c.centre.x() + rr * std::cos(t), c.centre.y() + rr * std::sin(t), base + c.height},
            rng);
      }
    }
  }
}

}  // namespace

absl::StatusOr<CloudPtr> MakeStructuredScene(const SceneParams& p) {
  if (!(p.extent > 0) || !(p.spacing > 0) || p.noise < 0 || p.objects < 0) {
    return absl::InvalidArgumentError("scene: extent and spacing must be > 0, noise >= 0");
  }
  const Layout layout = MakeLayout(p);
  std::mt19937_64 rng(p.noise_seed);
  auto cloud = std::make_shared<Cloud>();
  SurfaceSampler sampler(p, cloud.get());
  SampleGround(p, layout, rng, sampler);
  for (const auto& b : layout.boxes) SampleBox(b, p, rng, sampler);
  for (const auto& c : layout.cylinders) SampleCylinder(c, p, rng, sampler);
  cloud->width = cloud->size();
  cloud->height = 1;
  return cloud;
}

absl::StatusOr<CrossModalPair> MakeCrossModalPair(const CrossModalPairParams& p) {
  SceneParams map_params;
  map_params.extent = p.extent;
  map_params.objects = p.objects;
  map_params.spacing = p.map_spacing;
  map_params.noise = p.map_noise;
  map_params.aerial = true;
  map_params.layout_seed = p.seed;
  map_params.noise_seed = p.seed + 100;
  SceneParams sub_params = map_params;
  sub_params.aerial = false;
  sub_params.spacing = p.submap_spacing;
  sub_params.noise = p.submap_noise;
  sub_params.crop_centre = p.crop_centre;
  sub_params.crop_radius = p.crop_radius;
  sub_params.noise_seed = p.seed + 200;
  auto map = MakeStructuredScene(map_params);
  if (!map.ok()) return map.status();
  auto sub = MakeStructuredScene(sub_params);
  if (!sub.ok()) return sub.status();
  const Eigen::Isometry3d T_sub_map = RandomTransform(p.seed, p.max_translation);
  CrossModalPair out;
  out.map = *map;
  out.submap = TransformCloud(**sub, T_sub_map);
  out.T_map_submap = T_sub_map.inverse();
  return out;
}

Eigen::Isometry3d RandomTransform(std::uint64_t seed, double max_translation) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(-max_translation, max_translation);
  // A normalised 4D Gaussian is a uniform random unit quaternion.
  Eigen::Quaterniond q(g(rng), g(rng), g(rng), g(rng));
  q.normalize();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = q.toRotationMatrix();
  T.translation() = Eigen::Vector3d(u(rng), u(rng), u(rng));
  return T;
}

CloudPtr TransformCloud(const Cloud& cloud, const Eigen::Isometry3d& T) {
  auto out = std::make_shared<Cloud>();
  out->reserve(cloud.size());
  const Eigen::Isometry3f t = T.cast<float>();
  for (const auto& p : cloud) {
    PointT q;
    q.getVector3fMap() = t * p.getVector3fMap();
    out->push_back(q);
  }
  out->width = out->size();
  out->height = 1;
  return out;
}

XyBounds CloudXyBounds(const Cloud& cloud) {
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector2d hi = -lo;
  for (const auto& q : cloud) {
    lo = lo.cwiseMin(Eigen::Vector2d(q.x, q.y));
    hi = hi.cwiseMax(Eigen::Vector2d(q.x, q.y));
  }
  return {lo, hi};
}

}  // namespace mapalign
