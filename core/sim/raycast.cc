#include "core/sim/raycast.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace mapalign {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kTiny = 1e-12;

// Slab test of the ray o + t d against [lo, hi] on the xy plane; false when it misses.
bool ClipXy(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector2d& lo,
            const Eigen::Vector2d& hi, double* t0, double* t1) {
  for (int i = 0; i < 2; ++i) {
    if (std::abs(d[i]) < kTiny) {
      if (o[i] < lo[i] || o[i] > hi[i]) return false;
      continue;
    }
    double a = (lo[i] - o[i]) / d[i], b = (hi[i] - o[i]) / d[i];
    if (a > b) std::swap(a, b);
    *t0 = std::max(*t0, a);
    *t1 = std::min(*t1, b);
  }
  return *t0 <= *t1;
}

// Nearest entry of the ray into a box, in (t_min, t_max); rays starting inside it never hit it.
bool HitBox(const SceneBox& box, const Eigen::Isometry3d& T_box_world, const Eigen::Vector3d& o,
            const Eigen::Vector3d& d, double t_min, double t_max, RayHit* hit) {
  const Eigen::Vector3d ol = T_box_world * o;
  const Eigen::Vector3d dl = T_box_world.linear() * d;
  const Eigen::Vector3d& h = box.half_extents;
  double t_near = -kInf, t_far = kInf;
  int axis = -1;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(dl[i]) < kTiny) {
      if (std::abs(ol[i]) > h[i]) return false;
      continue;
    }
    double a = (-h[i] - ol[i]) / dl[i], b = (h[i] - ol[i]) / dl[i];
    if (a > b) std::swap(a, b);
    if (a > t_near) {
      t_near = a;
      axis = i;
    }
    t_far = std::min(t_far, b);
  }
  if (axis < 0 || t_near > t_far || t_near <= t_min || t_near >= t_max) return false;
  Eigen::Vector3d n_local = Eigen::Vector3d::Zero();
  n_local[axis] = dl[axis] > 0 ? -1.0 : 1.0;
  hit->range = t_near;
  hit->point = o + t_near * d;
  hit->normal = box.T_world_box.linear() * n_local;
  hit->albedo = box.albedo;
  return true;
}

bool HitCylinder(const SceneCylinder& c, const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                 double t_min, double t_max, RayHit* hit) {
  const double ox = o.x() - c.base.x(), oy = o.y() - c.base.y();
  const double z0 = c.base.z(), z1 = c.base.z() + c.height;
  const double cc = ox * ox + oy * oy - c.radius * c.radius;
  if (cc <= 0 && o.z() >= z0 && o.z() <= z1) return false;  // starts inside
  double best = t_max;
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  const double a = d.x() * d.x() + d.y() * d.y();
  if (a > kTiny) {
    const double b = 2 * (ox * d.x() + oy * d.y());
    const double disc = b * b - 4 * a * cc;
    if (disc >= 0) {
      const double t = (-b - std::sqrt(disc)) / (2 * a);
      const double z = o.z() + t * d.z();
      if (t > t_min && t < best && z >= z0 && z <= z1) {
        best = t;
        normal = Eigen::Vector3d(ox + t * d.x(), oy + t * d.y(), 0).normalized();
      }
    }
  }
  if (std::abs(d.z()) > kTiny) {
    for (const double zc : {z1, z0}) {
      const double t = (zc - o.z()) / d.z();
      const double x = ox + t * d.x(), y = oy + t * d.y();
      if (t > t_min && t < best && x * x + y * y <= c.radius * c.radius) {
        best = t;
        normal = Eigen::Vector3d(0, 0, d.z() < 0 ? 1.0 : -1.0);
      }
    }
  }
  if (best >= t_max) return false;
  hit->range = best;
  hit->point = o + best * d;
  hit->normal = normal;
  hit->albedo = c.albedo;
  return true;
}

// Bilinear weights of (x, y) over a grid's samples, clamped to the border.
struct GridCorners {
  int ix, iy, jx, jy;
  double u, v;
};
GridCorners Corners(const HeightGrid& g, double x, double y) {
  const double fx = std::clamp((x - g.origin.x()) / g.cell, 0.0, static_cast<double>(g.nx - 1));
  const double fy = std::clamp((y - g.origin.y()) / g.cell, 0.0, static_cast<double>(g.ny - 1));
  const int ix = std::min(static_cast<int>(fx), std::max(g.nx - 2, 0));
  const int iy = std::min(static_cast<int>(fy), std::max(g.ny - 2, 0));
  return {ix, iy, std::min(ix + 1, g.nx - 1), std::min(iy + 1, g.ny - 1), fx - ix, fy - iy};
}

}  // namespace

bool HeightGrid::Contains(double x, double y) const {
  if (nx < 1 || ny < 1) return false;
  const double fx = (x - origin.x()) / cell, fy = (y - origin.y()) / cell;
  return fx >= 0 && fy >= 0 && fx <= nx - 1 && fy <= ny - 1;
}

double HeightGrid::HeightAt(double x, double y) const {
  if (nx < 1 || ny < 1) return 0.0;
  const GridCorners c = Corners(*this, x, y);
  const int ix = c.ix, iy = c.iy, jx = c.jx, jy = c.jy;
  const double u = c.u, v = c.v;
  const auto at = [&](int i, int j) { return static_cast<double>(z[i + nx * j]); };
  return (1 - u) * (1 - v) * at(ix, iy) + u * (1 - v) * at(jx, iy) + (1 - u) * v * at(ix, jy) +
         u * v * at(jx, jy);
}

Eigen::Vector3f HeightGrid::AlbedoAt(double x, double y) const {
  if (nx < 1 || ny < 1 || albedo.size() != z.size()) return kDefaultAlbedo;
  const GridCorners c = Corners(*this, x, y);
  const int ix = c.ix, iy = c.iy, jx = c.jx, jy = c.jy;
  const double u = c.u, v = c.v;
  const auto at = [&](int i, int j) -> Eigen::Vector3d {
    return albedo[i + nx * j].cast<double>();
  };
  const Eigen::Vector3d a = (1 - u) * (1 - v) * at(ix, iy) + u * (1 - v) * at(jx, iy) +
                            (1 - u) * v * at(ix, jy) + u * v * at(jx, jy);
  return a.cast<float>();
}

double HeightGrid::MaxHeight() const {
  if (z.empty()) return -kInf;
  return *std::max_element(z.begin(), z.end());
}

RayCaster::RayCaster(SceneGeometry geometry, double bin_size)
    : geometry_(std::move(geometry)), bin_(bin_size > 0 ? bin_size : 2.0) {
  ground_max_ = geometry_.ground.MaxHeight();
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(kInf), hi = Eigen::Vector2d::Constant(-kInf);
  std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> extents;
  for (const auto& b : geometry_.boxes) {
    box_inverse_.push_back(b.T_world_box.inverse());
    const Eigen::Vector3d r = b.T_world_box.linear().cwiseAbs() * b.half_extents;
    const Eigen::Vector2d c = b.T_world_box.translation().head<2>();
    extents.emplace_back(c - r.head<2>(), c + r.head<2>());
  }
  for (const auto& c : geometry_.cylinders) {
    const Eigen::Vector2d r = Eigen::Vector2d::Constant(c.radius);
    extents.emplace_back(c.base.head<2>() - r, c.base.head<2>() + r);
  }
  for (const auto& [a, b] : extents) {
    lo = lo.cwiseMin(a);
    hi = hi.cwiseMax(b);
  }
  if (extents.empty()) return;
  bin_origin_ = lo;
  bins_x_ = std::max(1, static_cast<int>(std::ceil((hi.x() - lo.x()) / bin_)) + 1);
  bins_y_ = std::max(1, static_cast<int>(std::ceil((hi.y() - lo.y()) / bin_)) + 1);
  bins_.assign(static_cast<std::size_t>(bins_x_) * bins_y_, {});
  for (std::size_t k = 0; k < extents.size(); ++k) {
    const int id = k < geometry_.boxes.size() ? static_cast<int>(k)
                                              : -static_cast<int>(k - geometry_.boxes.size()) - 1;
    const int x0 = static_cast<int>((extents[k].first.x() - lo.x()) / bin_);
    const int y0 = static_cast<int>((extents[k].first.y() - lo.y()) / bin_);
    const int x1 = std::min(bins_x_ - 1, static_cast<int>((extents[k].second.x() - lo.x()) / bin_));
    const int y1 = std::min(bins_y_ - 1, static_cast<int>((extents[k].second.y() - lo.y()) / bin_));
    for (int y = y0; y <= y1; ++y) {
      for (int x = x0; x <= x1; ++x) bins_[x + bins_x_ * y].push_back(id);
    }
  }
}

std::optional<RayHit> RayCaster::CastGround(const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                                            double t_min, double t_max) const {
  const HeightGrid& g = geometry_.ground;
  if (g.nx < 2 || g.ny < 2) return std::nullopt;
  double t0 = t_min, t1 = t_max;
  const Eigen::Vector2d hi = g.origin + g.cell * Eigen::Vector2d(g.nx - 1, g.ny - 1);
  if (!ClipXy(o, d, g.origin, hi, &t0, &t1)) return std::nullopt;
  // Above the highest sample a ray can only reach the ground after descending to it.
  if (o.z() + t0 * d.z() > ground_max_) {
    if (d.z() >= 0) return std::nullopt;
    t0 = std::max(t0, (o.z() - ground_max_) / -d.z());
  }
  if (t0 > t1) return std::nullopt;
  const auto f = [&](double t) {
    const Eigen::Vector3d p = o + t * d;
    return p.z() - g.HeightAt(p.x(), p.y());
  };
  // A step of half a cell cannot jump over a bilinear patch's sign change except at grazing angles,
  // where the missed sliver is smaller than the sensor noise.
  const double step = 0.5 * g.cell;
  double ta = t0, fa = f(ta);
  if (fa < 0) return std::nullopt;  // starts below the surface
  while (ta < t1) {
    const double tb = std::min(ta + step, t1);
    const double fb = f(tb);
    if (fb <= 0) {
      double lo = ta, hi_t = tb;
      for (int i = 0; i < 30; ++i) {
        const double mid = 0.5 * (lo + hi_t);
        (f(mid) > 0 ? lo : hi_t) = mid;
      }
      if (hi_t <= t_min) return std::nullopt;
      RayHit hit;
      hit.range = hi_t;
      hit.point = o + hi_t * d;
      const double e = 0.25 * g.cell;
      const double gx = (g.HeightAt(hit.point.x() + e, hit.point.y()) -
                         g.HeightAt(hit.point.x() - e, hit.point.y())) /
                        (2 * e);
      const double gy = (g.HeightAt(hit.point.x(), hit.point.y() + e) -
                         g.HeightAt(hit.point.x(), hit.point.y() - e)) /
                        (2 * e);
      hit.normal = Eigen::Vector3d(-gx, -gy, 1.0).normalized();
      hit.albedo = g.AlbedoAt(hit.point.x(), hit.point.y());
      return hit;
    }
    ta = tb;
    fa = fb;
  }
  return std::nullopt;
}

std::optional<RayHit> RayCaster::Cast(const Eigen::Vector3d& origin,
                                      const Eigen::Vector3d& direction, double max_range,
                                      double min_range) const {
  const double norm = direction.norm();
  if (!(norm > kTiny) || !(max_range > min_range)) return std::nullopt;
  const Eigen::Vector3d d = direction / norm;
  double best_t = max_range;
  std::optional<RayHit> best;
  RayHit hit;
  const auto test = [&](int id) {
    const bool got =
        id >= 0 ? HitBox(geometry_.boxes[id], box_inverse_[id], origin, d, min_range, best_t, &hit)
                : HitCylinder(geometry_.cylinders[-id - 1], origin, d, min_range, best_t, &hit);
    if (got) {
      best_t = hit.range;
      best = hit;
    }
  };
  if (!bins_.empty()) {
    // 2D DDA over the bins (Amanatides & Woo 1987), stopping once a hit is nearer than the bin
    // exit.
    double t0 = min_range, t1 = max_range;
    const Eigen::Vector2d hi = bin_origin_ + bin_ * Eigen::Vector2d(bins_x_, bins_y_);
    if (ClipXy(origin, d, bin_origin_, hi, &t0, &t1)) {
      const Eigen::Vector3d p = origin + t0 * d;
      int ix = std::clamp(static_cast<int>((p.x() - bin_origin_.x()) / bin_), 0, bins_x_ - 1);
      int iy = std::clamp(static_cast<int>((p.y() - bin_origin_.y()) / bin_), 0, bins_y_ - 1);
      const int sx = d.x() > 0 ? 1 : -1, sy = d.y() > 0 ? 1 : -1;
      const auto next_boundary = [&](int i, int s, double o, double di, double org) {
        if (std::abs(di) < kTiny) return kInf;
        const double edge = org + bin_ * (i + (s > 0 ? 1 : 0));
        return (edge - o) / di;
      };
      double tx = next_boundary(ix, sx, origin.x(), d.x(), bin_origin_.x());
      double ty = next_boundary(iy, sy, origin.y(), d.y(), bin_origin_.y());
      const double dtx = std::abs(d.x()) < kTiny ? kInf : bin_ / std::abs(d.x());
      const double dty = std::abs(d.y()) < kTiny ? kInf : bin_ / std::abs(d.y());
      while (true) {
        for (const int id : bins_[ix + bins_x_ * iy]) test(id);
        const double t_exit = std::min(tx, ty);
        if (best_t <= t_exit || t_exit >= t1) break;
        if (tx < ty) {
          ix += sx;
          tx += dtx;
        } else {
          iy += sy;
          ty += dty;
        }
        if (ix < 0 || iy < 0 || ix >= bins_x_ || iy >= bins_y_) break;
      }
    }
  }
  if (auto g = CastGround(origin, d, min_range, best_t)) best = g;
  return best;
}

}  // namespace mapalign
