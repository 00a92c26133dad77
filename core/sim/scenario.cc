#include "core/sim/scenario.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <limits>
#include <random>
#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "core/cloud/filters.h"
#include "core/sim/scene.h"

namespace mapalign {
namespace {

// Counter-based noise: the same key gives the same value on any thread count (splitmix64).
std::uint64_t Mix(std::uint64_t x) { return SplitMix64(x); }

// Seeded value noise in [0, 1], smooth at the scale of `cell` [m]: hashed lattice values,
// interpolated with a smoothstep so the ground's colour varies in patches, not per sample.
double ValueNoise(std::uint64_t seed, double x, double y, double cell) {
  const double fx = x / cell, fy = y / cell;
  const double ix = std::floor(fx), iy = std::floor(fy);
  const auto lattice = [seed](double i, double j) {
    const auto ki = static_cast<std::uint64_t>(static_cast<std::int64_t>(i));
    const auto kj = static_cast<std::uint64_t>(static_cast<std::int64_t>(j));
    return HashUniform(Mix(seed) ^ Mix(ki * 0x9e3779b97f4a7c15ULL + kj));
  };
  const auto smooth = [](double t) { return t * t * (3 - 2 * t); };
  const double u = smooth(fx - ix), v = smooth(fy - iy);
  return (1 - u) * (1 - v) * lattice(ix, iy) + u * (1 - v) * lattice(ix + 1, iy) +
         (1 - u) * v * lattice(ix, iy + 1) + u * v * lattice(ix + 1, iy + 1);
}

// Colours drawn from a hash, not from the layout's generator, so painting a site leaves its
// geometry exactly as it was.
class Painter {
 public:
  explicit Painter(std::uint64_t seed) : key_(Mix(seed ^ 0xa1bed0c0105ULL)) {}
  // One colour of `palette` (linear RGB), its brightness varied by +-`spread` (relative).
  Eigen::Vector3f Pick(std::initializer_list<Eigen::Vector3f> palette, double spread = 0.08) {
    const std::uint64_t k = Mix(key_ + 2 * count_++);
    const std::size_t n = palette.size();
    const std::size_t i = std::min(n - 1, static_cast<std::size_t>(HashUniform(k) * n));
    const float f = static_cast<float>(1.0 + spread * (2.0 * HashUniform(k + 1) - 1.0));
    return (palette.begin()[i] * f).cwiseMin(1.0f);
  }
  // The base key, for textures hashed from position (the ground's value noise).
  std::uint64_t key() const { return key_; }

 private:
  std::uint64_t key_;
  std::uint64_t count_ = 0;
};

// Fills the ground's albedo grid from `colour(x, y)` at every sample.
void PaintGround(HeightGrid* g, const std::function<Eigen::Vector3f(double, double)>& colour) {
  g->albedo.resize(g->z.size());
  for (int iy = 0; iy < g->ny; ++iy) {
    for (int ix = 0; ix < g->nx; ++ix) {
      g->albedo[ix + g->nx * iy] =
          colour(g->origin.x() + ix * g->cell, g->origin.y() + iy * g->cell);
    }
  }
}

void PaintBoxes(std::vector<SceneBox>* boxes, std::size_t from, const Eigen::Vector3f& albedo) {
  for (std::size_t i = from; i < boxes->size(); ++i) (*boxes)[i].albedo = albedo;
}

Eigen::Isometry3d Pose(const Eigen::Vector3d& t, double yaw, double pitch = 0.0,
                       double roll = 0.0) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = t;
  T.linear() = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  return T;
}

SceneBox Box(const Eigen::Vector3d& centre, const Eigen::Vector3d& size, double yaw = 0.0,
             double pitch = 0.0, double roll = 0.0) {
  return {Pose(centre, yaw, pitch, roll), size / 2};
}

double DistanceToPath(const std::vector<Eigen::Vector2d>& path, const Eigen::Vector2d& p) {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i + 1 < path.size(); ++i) {
    const Eigen::Vector2d a = path[i], ab = path[i + 1] - path[i];
    const double t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-12), 0.0, 1.0);
    best = std::min(best, (a + t * ab - p).norm());
  }
  return best;
}

HeightGrid SampleGround(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, double cell,
                        const std::function<double(double, double)>& f) {
  HeightGrid g;
  g.origin = lo;
  g.cell = cell;
  g.nx = static_cast<int>(std::ceil((hi.x() - lo.x()) / cell)) + 1;
  g.ny = static_cast<int>(std::ceil((hi.y() - lo.y()) / cell)) + 1;
  g.z.resize(static_cast<std::size_t>(g.nx) * g.ny);
  for (int iy = 0; iy < g.ny; ++iy) {
    for (int ix = 0; ix < g.nx; ++ix) {
      g.z[ix + g.nx * iy] = static_cast<float>(f(lo.x() + ix * cell, lo.y() + iy * cell));
    }
  }
  return g;
}

// Places objects at random where they keep `clearance` from the path and from other footprints.
class Placer {
 public:
  Placer(std::mt19937_64* rng, const std::vector<Eigen::Vector2d>& path, Eigen::Vector2d lo,
         Eigen::Vector2d hi)
      : rng_(rng), path_(path), lo_(lo), hi_(hi) {}
  void Reserve(const Eigen::Vector2d& c, double r) { taken_.push_back({c, r}); }
  // A free centre for a footprint of radius r, or false after many tries.
  bool Find(double r, double path_clearance, Eigen::Vector2d* out, bool allow_overlap = false) {
    std::uniform_real_distribution<double> ux(lo_.x() + r, hi_.x() - r),
        uy(lo_.y() + r, hi_.y() - r);
    for (int attempt = 0; attempt < 500; ++attempt) {
      const Eigen::Vector2d c(ux(*rng_), uy(*rng_));
      if (DistanceToPath(path_, c) < r + path_clearance) continue;
      bool ok = true;
      for (const auto& [tc, tr] : taken_) {
        if (!allow_overlap && (tc - c).norm() < tr + r + 0.5) ok = false;
      }
      if (!ok) continue;
      *out = c;
      return true;
    }
    return false;
  }
  bool Clear(const Eigen::Vector2d& c, double r, double path_clearance) const {
    if (DistanceToPath(path_, c) < r + path_clearance) return false;
    for (const auto& [tc, tr] : taken_) {
      if ((tc - c).norm() < tr + r + 0.3) return false;
    }
    return true;
  }

 private:
  std::mt19937_64* rng_;
  const std::vector<Eigen::Vector2d>& path_;
  Eigen::Vector2d lo_, hi_;
  std::vector<std::pair<Eigen::Vector2d, double>> taken_;
};

std::vector<Eigen::Vector3d> CameraGrid(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi,
                                        double spacing, double z) {
  std::vector<Eigen::Vector3d> out;
  for (double y = lo.y(); y <= hi.y() + 1e-9; y += spacing) {
    for (double x = lo.x(); x <= hi.x() + 1e-9; x += spacing) out.emplace_back(x, y, z);
  }
  return out;
}

}  // namespace

bool InsideBox(const SceneBox& box, const Eigen::Vector3d& p) {
  const Eigen::Vector3d l = box.T_world_box.inverse() * p;
  return (l.cwiseAbs().array() <= box.half_extents.array()).all();
}

namespace {

// A seeded hill of the outdoor ground: a Gaussian bump of height `a` and width `s` at `c` [m].
struct Hill {
  Eigen::Vector2d c;
  double a, s;
};

// The outdoor site's ground height [m]: two long waves, a slope and the seeded hills.
struct OutdoorGround {
  std::vector<Hill> hills;

  double operator()(double x, double y) const {
    double z = 0.4 * std::sin(0.07 * x + 0.5) + 0.3 * std::cos(0.09 * y) + 0.008 * x;
    for (const auto& h : hills) {
      z += h.a * std::exp(-(Eigen::Vector2d(x, y) - h.c).squaredNorm() / (2 * h.s * h.s));
    }
    return z;
  }
};

// What a site's placement steps share: the geometry they add to, the colours (picked in the order
// of placement) and the free space left.
struct SiteBuild {
  std::vector<SceneBox>& boxes;
  std::vector<SceneCylinder>& cylinders;
  Painter& paint;
  Placer& placer;
};

// Draws the six hills of the outdoor ground (the site generator's first draws).
OutdoorGround DrawOutdoorGround(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  OutdoorGround ground;
  for (int i = 0; i < 6; ++i) {
    ground.hills.push_back({Eigen::Vector2d(-35 + 70 * unit(rng), -35 + 70 * unit(rng)),
                            -0.5 + 1.0 * unit(rng), 6 + 6 * unit(rng)});
  }
  return ground;
}

// Earth: dark and dry soil in patches of ~10 m with 3 m detail, olive where grass grows.
void PaintEarth(std::uint64_t k, HeightGrid* ground) {
  PaintGround(ground, [k](double x, double y) {
    const double t = 0.65 * ValueNoise(k, x, y, 11.0) + 0.35 * ValueNoise(k + 1, x, y, 3.5);
    const double grass = std::clamp((ValueNoise(k + 2, x, y, 17.0) - 0.55) / 0.25, 0.0, 1.0);
    const Eigen::Vector3f dry(0.45f, 0.36f, 0.25f), dark(0.26f, 0.19f, 0.13f);
    const Eigen::Vector3f olive(0.27f, 0.32f, 0.14f);
    const Eigen::Vector3f soil = dark + static_cast<float>(t) * (dry - dark);
    return Eigen::Vector3f(soil + static_cast<float>(0.8 * grass) * (olive - soil));
  });
}

// Tunnel along x (x in [-10, 10], y = -15): two walls and a roof; inside 6 m wide, 4.5 m high. Its
// interior, beyond the camera cone's reach from the portals, is hidden from the UAV.
void AddTunnel(const OutdoorGround& ground, double camera_half_angle, SiteBuild& build,
               std::vector<SceneBox>& hidden_from_uav) {
  auto& boxes = build.boxes;
  const double x0 = -10, x1 = 10, yc = -15, half_in = 3.0, wall = 0.5, height = 4.5;
  double base = std::numeric_limits<double>::infinity(), top = -base;
  for (double x = x0; x <= x1; x += 0.5) {
    for (double y = yc - half_in - wall; y <= yc + half_in + wall; y += 0.5) {
      base = std::min(base, ground(x, y));
      top = std::max(top, ground(x, y));
    }
  }
  base -= 0.5;
  top += height;
  const double len = x1 - x0, xm = (x0 + x1) / 2;
  const std::size_t first = boxes.size();
  for (const double s : {-1.0, 1.0}) {
    boxes.push_back(
        Box({xm, yc + s * (half_in + wall / 2), (base + top) / 2}, {len, wall, top - base}));
  }
  boxes.push_back(Box({xm, yc, top + 0.3}, {len, 2 * (half_in + wall) + 0.4, 0.6}));
  PaintBoxes(&boxes, first, build.paint.Pick({{0.44f, 0.43f, 0.40f}}, 0.03));  // weathered concrete
  // A camera ray within the cone reaches at most height * tan(half angle) past a portal.
  const double reach = (top - base) * std::tan(camera_half_angle) + 0.5;
  hidden_from_uav.push_back(
      Box({xm, yc, (base + top) / 2}, {len - 2 * reach, 2 * half_in, top - base}));
  build.placer.Reserve({xm, yc}, 0.0);
  for (double x = x0; x <= x1; x += 2.0) build.placer.Reserve({x, yc}, half_in + wall + 0.5);
}

// Buildings: four at the edges (the north-east one gets a canopy) and one inside the loop, each
// sunk 0.5 m into the ground.
void AddBuildings(const OutdoorGround& ground, SiteBuild& build) {
  struct Building {
    Eigen::Vector2d c;
    Eigen::Vector3d size;
    double yaw;
  };
  const Building buildings[] = {{{-29, -31}, {14, 8, 9}, 0.1},
                                {{30, -30}, {10, 12, 7}, -0.05},
                                {{31, 31}, {12, 10, 12}, 0.0},
                                {{-30, 33}, {16, 7, 6}, 0.02},
                                {{3, 7}, {12, 8, 5}, 0.3}};
  auto& boxes = build.boxes;
  for (const auto& b : buildings) {
    const double g = ground(b.c.x(), b.c.y()) - 0.5;
    boxes.push_back(Box({b.c.x(), b.c.y(), g + (b.size.z() + 0.5) / 2},
                        {b.size.x(), b.size.y(), b.size.z() + 0.5}, b.yaw));
    // Brick, concrete, plaster, grey render, white paint.
    boxes.back().albedo = build.paint.Pick({{0.50f, 0.24f, 0.16f},
                                            {0.62f, 0.60f, 0.56f},
                                            {0.72f, 0.64f, 0.50f},
                                            {0.45f, 0.46f, 0.48f},
                                            {0.80f, 0.79f, 0.76f}});
    build.placer.Reserve(b.c, 0.5 * std::hypot(b.size.x(), b.size.y()));
  }
}

// The overhangs: a canopy on the north-east building and a shelter roof on four posts.
void AddOverhangs(const OutdoorGround& ground, SiteBuild& build) {
  auto& boxes = build.boxes;
  // Canopy on the north-east building: 3 m deep, at 4 m.
  const double g = ground(31, 24.5);
  boxes.push_back(Box({31, 24.0, g + 4.0}, {8, 3.0, 0.25}));
  boxes.back().albedo = build.paint.Pick({{0.55f, 0.58f, 0.60f}}, 0.03);  // sheet metal
  // A shelter roof on four posts (an overhang in the open).
  const Eigen::Vector2d c(-6, 32);
  const double gs = ground(c.x(), c.y());
  boxes.push_back(Box({c.x(), c.y(), gs + 3.6}, {9, 5, 0.25}, 0.05));
  boxes.back().albedo = build.paint.Pick({{0.48f, 0.30f, 0.18f}}, 0.05);  // rusty corrugated roof
  for (const double sx : {-4.0, 4.0}) {
    for (const double sy : {-2.0, 2.0}) {
      const Eigen::Vector2d q = c + Eigen::Rotation2Dd(0.05) * Eigen::Vector2d(sx, sy);
      build.cylinders.push_back({{q.x(), q.y(), ground(q.x(), q.y()) - 0.2}, 0.12, 3.7});
      build.cylinders.back().albedo = Eigen::Vector3f(0.35f, 0.35f, 0.36f);
    }
  }
  build.placer.Reserve(c, 5.3);
}

// Crashed cars: body and cabin, at random yaw, tilted, some on their side or roof.
void AddCars(int cars, const OutdoorGround& ground, std::mt19937_64& rng, SiteBuild& build) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int i = 0; i < cars; ++i) {
    Eigen::Vector2d c;
    if (!build.placer.Find(2.4, 1.5, &c)) break;
    build.placer.Reserve(c, 2.4);
    const double yaw = 2 * M_PI * unit(rng);
    const double kind = unit(rng);
    double roll = (unit(rng) - 0.5) * 0.5, pitch = (unit(rng) - 0.5) * 0.4, lift = 0.0;
    if (kind < 0.15) {
      roll = M_PI;  // on its roof
      lift = 2.2;
    } else if (kind < 0.3) {
      roll = M_PI / 2;  // on its side
      lift = 0.2;
    }
    const Eigen::Isometry3d T_world_car =
        Pose({c.x(), c.y(), ground(c.x(), c.y()) + lift}, yaw, pitch, roll);
    // Paint: red, blue, white, silver, black, yellow, green; the cabin (glass, roof) darker.
    const Eigen::Vector3f car = build.paint.Pick({{0.60f, 0.06f, 0.05f},
                                                  {0.08f, 0.16f, 0.45f},
                                                  {0.82f, 0.82f, 0.80f},
                                                  {0.55f, 0.56f, 0.58f},
                                                  {0.06f, 0.06f, 0.07f},
                                                  {0.75f, 0.60f, 0.08f},
                                                  {0.10f, 0.30f, 0.15f}});
    build.boxes.push_back(
        {T_world_car * Pose({0, 0, 0.75}, 0), Eigen::Vector3d(2.15, 0.9, 0.45), car});
    build.boxes.push_back(
        {T_world_car * Pose({-0.2, 0, 1.5}, 0), Eigen::Vector3d(1.1, 0.8, 0.3), 0.7f * car});
  }
}

// Rubble piles: many small boxes at random orientations, heaped around a centre, and a slab.
void AddRubblePiles(int piles, int per_pile, const OutdoorGround& ground, std::mt19937_64& rng,
                    SiteBuild& build) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  auto& boxes = build.boxes;
  for (int pile = 0; pile < piles; ++pile) {
    Eigen::Vector2d c;
    if (!build.placer.Find(3.5, 1.0, &c)) break;
    build.placer.Reserve(c, 3.5);
    std::normal_distribution<double> spread(0.0, 1.3);
    for (int i = 0; i < per_pile; ++i) {
      const Eigen::Vector2d q = c + Eigen::Vector2d(spread(rng), spread(rng));
      const double heap = 1.5 * std::exp(-(q - c).squaredNorm() / 4.0);
      const Eigen::Vector3d size(0.2 + 0.9 * unit(rng), 0.2 + 0.9 * unit(rng),
                                 0.15 + 0.6 * unit(rng));
      boxes.push_back(Box({q.x(), q.y(), ground(q.x(), q.y()) + heap * unit(rng)}, size,
                          2 * M_PI * unit(rng), (unit(rng) - 0.5) * 1.2, (unit(rng) - 0.5) * 1.2));
      // Broken concrete, dark debris, brick, dust.
      boxes.back().albedo = build.paint.Pick({{0.55f, 0.54f, 0.51f},
                                              {0.35f, 0.34f, 0.32f},
                                              {0.50f, 0.27f, 0.18f},
                                              {0.60f, 0.55f, 0.45f}},
                                             0.15);
    }
    // A slab leaning on the pile.
    boxes.push_back(Box({c.x(), c.y(), ground(c.x(), c.y()) + 1.0}, {3.0, 2.0, 0.2},
                        2 * M_PI * unit(rng), 0.5 * unit(rng), 0.3));
    boxes.back().albedo = build.paint.Pick({{0.58f, 0.57f, 0.54f}}, 0.05);  // concrete slab
  }
}

// Barrels and posts.
void AddBarrelsAndPosts(int barrels, const OutdoorGround& ground, std::mt19937_64& rng,
                        SiteBuild& build) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int i = 0; i < barrels; ++i) {
    Eigen::Vector2d c;
    if (!build.placer.Find(0.4, 0.8, &c)) break;
    const bool post = unit(rng) < 0.3;
    const double r = post ? 0.12 + 0.05 * unit(rng) : 0.28 + 0.1 * unit(rng);
    const double h = post ? 3 + 4 * unit(rng) : 0.8 + 0.4 * unit(rng);
    build.placer.Reserve(c, r);
    build.cylinders.push_back({{c.x(), c.y(), ground(c.x(), c.y()) - 0.1}, r, h + 0.1});
    // Barrels orange, blue or rusty; posts grey.
    build.cylinders.back().albedo =
        post ? build.paint.Pick({{0.40f, 0.40f, 0.40f}})
             : build.paint.Pick(
                   {{0.75f, 0.30f, 0.05f}, {0.10f, 0.22f, 0.55f}, {0.40f, 0.22f, 0.12f}});
  }
}

// Trees: trunk and a crown (a box) the UAV sees from above but not under.
void AddTrees(int trees, const OutdoorGround& ground, std::mt19937_64& rng, SiteBuild& build) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int i = 0; i < trees; ++i) {
    Eigen::Vector2d c;
    if (!build.placer.Find(1.8, 0.6, &c)) break;
    build.placer.Reserve(c, 1.8);
    const double h = 4 + 3 * unit(rng);
    const double g = ground(c.x(), c.y());
    build.cylinders.push_back({{c.x(), c.y(), g - 0.1}, 0.2 + 0.1 * unit(rng), h + 0.1});
    build.cylinders.back().albedo = build.paint.Pick({{0.28f, 0.19f, 0.11f}});  // bark
    build.boxes.push_back(Box({c.x(), c.y(), g + h + 0.6}, {3.2, 3.2, 2.4}, unit(rng) * M_PI));
    build.boxes.back().albedo = build.paint.Pick(
        {{0.13f, 0.30f, 0.09f}, {0.18f, 0.36f, 0.12f}, {0.22f, 0.30f, 0.10f}}, 0.15);
  }
}

}  // namespace

absl::StatusOr<SiteModel> MakeOutdoorSite(const OutdoorSiteParams& p) {
  if (p.cars < 0 || p.rubble_piles < 0 || p.rubble_per_pile < 0 || p.barrels < 0 || p.trees < 0 ||
      !(p.camera_altitude > 5) || !(p.camera_spacing > 1) || !(p.camera_half_angle > 0) ||
      !(p.camera_half_angle < 1.4)) {
    return absl::InvalidArgumentError("outdoor site: bad parameters");
  }
  // One generator for the whole layout: each step draws from it in turn.
  std::mt19937_64 rng(p.seed);
  SiteModel site;
  site.name = "outdoor";
  site.min_xy = Eigen::Vector2d(-40, -40);
  site.max_xy = Eigen::Vector2d(40, 40);
  const OutdoorGround ground = DrawOutdoorGround(rng);
  site.geometry.ground = SampleGround(site.min_xy, site.max_xy, 0.5, ground);
  Painter paint(p.seed);
  PaintEarth(paint.key(), &site.geometry.ground);
  // The UGV enters the tunnel from the west after ~8 m, leaves it east and loops round the site.
  site.path = {{-18, -15}, {14, -15}, {24, -6}, {25, 12}, {6, 24}, {-20, 23}, {-30, 6}, {-26, -4}};
  Placer placer(&rng, site.path, site.min_xy + Eigen::Vector2d(2, 2),
                site.max_xy - Eigen::Vector2d(2, 2));
  SiteBuild build{site.geometry.boxes, site.geometry.cylinders, paint, placer};
  AddTunnel(ground, p.camera_half_angle, build, site.hidden_from_uav);
  AddBuildings(ground, build);
  AddOverhangs(ground, build);
  AddCars(p.cars, ground, rng, build);
  AddRubblePiles(p.rubble_piles, p.rubble_per_pile, ground, rng, build);
  AddBarrelsAndPosts(p.barrels, ground, rng, build);
  AddTrees(p.trees, ground, rng, build);
  site.camera_positions =
      CameraGrid(site.min_xy + Eigen::Vector2d(4, 4), site.max_xy - Eigen::Vector2d(4, 4),
                 p.camera_spacing, p.camera_altitude);
  site.camera_half_angle = p.camera_half_angle;
  return site;
}

namespace {

// The machine hall's size [m]: half extents along x and y, and the roof's height.
struct Hall {
  double hx, hy, roof;
};

// Concrete floor with darker stains of a few metres.
void PaintConcreteFloor(std::uint64_t k, HeightGrid* ground) {
  PaintGround(ground, [k](double x, double y) {
    const double t = 0.7 * ValueNoise(k, x, y, 6.0) + 0.3 * ValueNoise(k + 1, x, y, 1.5);
    return Eigen::Vector3f(Eigen::Vector3f(0.52f, 0.52f, 0.49f) *
                           static_cast<float>(0.8 + 0.3 * t));
  });
}

// The hall's four walls (painted block) and its roof.
void AddWallsAndRoof(const Hall& hall, std::vector<SceneBox>& boxes) {
  const double hx = hall.hx, hy = hall.hy, roof = hall.roof;
  const std::size_t first = boxes.size();
  boxes.push_back(Box({0, hy + 0.2, roof / 2}, {2 * hx + 0.8, 0.4, roof + 1}));
  boxes.push_back(Box({0, -hy - 0.2, roof / 2}, {2 * hx + 0.8, 0.4, roof + 1}));
  boxes.push_back(Box({hx + 0.2, 0, roof / 2}, {0.4, 2 * hy, roof + 1}));
  boxes.push_back(Box({-hx - 0.2, 0, roof / 2}, {0.4, 2 * hy, roof + 1}));
  PaintBoxes(&boxes, first, Eigen::Vector3f(0.70f, 0.70f, 0.66f));  // painted block walls
  boxes.push_back(Box({0, 0, roof + 0.25}, {2 * hx + 0.8, 2 * hy + 0.8, 0.5}));
  boxes.back().albedo = Eigen::Vector3f(0.60f, 0.60f, 0.60f);
}

// Two rows of square concrete pillars, every 8 m.
void AddPillars(const Hall& hall, SiteBuild& build) {
  for (double x = -44; x <= 44; x += 8) {
    for (const double y : {-7.0, 7.0}) {
      build.boxes.push_back(Box({x, y, hall.roof / 2}, {0.6, 0.6, hall.roof}));
      build.boxes.back().albedo = build.paint.Pick({{0.62f, 0.61f, 0.58f}}, 0.04);
      build.placer.Reserve({x, y}, 0.5);
    }
  }
}

// A mezzanine along the south wall (an overhang) on posts, and a crane beam across the hall.
void AddMezzanineAndCraneBeam(const Hall& hall, SiteBuild& build) {
  auto& boxes = build.boxes;
  const Eigen::Vector3f safety_yellow(0.85f, 0.65f, 0.05f);
  boxes.push_back(Box({27, -7.5, 4.15}, {14, 5, 0.3}));
  boxes.back().albedo = Eigen::Vector3f(0.35f, 0.36f, 0.38f);  // steel grating
  for (const double x : {21.0, 27.0, 33.0}) {
    build.cylinders.push_back({{x, -5.2, 0}, 0.15, 4.0, safety_yellow});
    build.placer.Reserve({x, -5.2}, 0.3);
  }
  build.placer.Reserve({27, -7.5}, 0.0);
  boxes.push_back(Box({-12, 0, 8.2}, {0.8, 2 * hall.hy - 0.2, 1.0}));
  boxes.back().albedo = safety_yellow;  // crane beam
}

// Machinery: boxes of many sizes beside the aisle, some with a smaller part on top.
void AddMachines(int machines, std::mt19937_64& rng, SiteBuild& build) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  auto& boxes = build.boxes;
  for (int i = 0; i < machines; ++i) {
    const Eigen::Vector3d size(1 + 4 * unit(rng), 1 + 2.5 * unit(rng), 0.8 + 3 * unit(rng));
    const double r = 0.5 * std::hypot(size.x(), size.y());
    Eigen::Vector2d c;
    if (!build.placer.Find(r, 1.4, &c)) continue;
    if (c.x() > 20 && c.x() < 34 && c.y() < -4.5 && size.z() > 3.5) continue;  // under mezzanine
    build.placer.Reserve(c, r);
    const double yaw = unit(rng) < 0.7 ? 0.0 : (unit(rng) - 0.5) * 0.6;
    boxes.push_back(Box({c.x(), c.y(), size.z() / 2}, size, yaw));
    // Machine green, blue, grey, orange, cream; a part on top in a darker shade.
    boxes.back().albedo = build.paint.Pick({{0.25f, 0.42f, 0.33f},
                                            {0.15f, 0.28f, 0.50f},
                                            {0.50f, 0.50f, 0.52f},
                                            {0.80f, 0.40f, 0.08f},
                                            {0.75f, 0.72f, 0.62f}});
    if (unit(rng) < 0.5) {
      const Eigen::Vector3d top(size.x() * (0.3 + 0.4 * unit(rng)),
                                size.y() * (0.3 + 0.4 * unit(rng)), 0.4 + 1.2 * unit(rng));
      const Eigen::Vector3f body = boxes.back().albedo;
      boxes.push_back(Box({c.x(), c.y(), size.z() + top.z() / 2}, top, yaw));
      boxes.back().albedo = 0.7f * body;
    }
  }
}

// Tanks: upright cylinders beside the aisle.
void AddTanks(int tanks, std::mt19937_64& rng, SiteBuild& build) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int i = 0; i < tanks; ++i) {
    const double r = 0.6 + 0.9 * unit(rng);
    Eigen::Vector2d c;
    if (!build.placer.Find(r, 1.4, &c)) continue;
    build.placer.Reserve(c, r);
    build.cylinders.push_back({{c.x(), c.y(), 0}, r, 2 + 3 * unit(rng)});
    build.cylinders.back().albedo =
        build.paint.Pick({{0.80f, 0.80f, 0.78f}, {0.60f, 0.62f, 0.64f}, {0.15f, 0.25f, 0.55f}});
  }
}

}  // namespace

absl::StatusOr<SiteModel> MakeIndoorSite(const IndoorSiteParams& p) {
  if (p.machines < 0 || p.tanks < 0 || !(p.camera_height > 1) || !(p.camera_height < 10) ||
      !(p.camera_spacing > 0.5) || !(p.camera_half_angle > 0) || !(p.camera_half_angle < 1.4)) {
    return absl::InvalidArgumentError("indoor site: bad parameters");
  }
  // One generator for the whole layout: each step draws from it in turn.
  std::mt19937_64 rng(p.seed);
  SiteModel site;
  site.name = "indoor";
  const Hall hall{50, 10, 10};
  site.min_xy = Eigen::Vector2d(-hall.hx, -hall.hy);
  site.max_xy = Eigen::Vector2d(hall.hx, hall.hy);
  // A nearly flat floor (1 cm waves: concrete is not a perfect plane).
  site.geometry.ground =
      SampleGround(site.min_xy - Eigen::Vector2d(1, 1), site.max_xy + Eigen::Vector2d(1, 1), 0.5,
                   [](double x, double y) { return 0.01 * std::sin(0.3 * x) * std::cos(0.4 * y); });
  Painter paint(p.seed);
  PaintConcreteFloor(paint.key(), &site.geometry.ground);
  site.path = {{-44, 0}, {-25, 1.0}, {-5, -1.0}, {15, 1.0}, {30, -0.5}, {44, 0.5}};
  AddWallsAndRoof(hall, site.geometry.boxes);
  Placer placer(&rng, site.path, site.min_xy + Eigen::Vector2d(1, 1),
                site.max_xy - Eigen::Vector2d(1, 1));
  SiteBuild build{site.geometry.boxes, site.geometry.cylinders, paint, placer};
  AddPillars(hall, build);
  AddMezzanineAndCraneBeam(hall, build);
  AddMachines(p.machines, rng, build);
  AddTanks(p.tanks, rng, build);
  site.camera_positions =
      CameraGrid(site.min_xy + Eigen::Vector2d(5, 4), site.max_xy - Eigen::Vector2d(5, 4),
                 p.camera_spacing, p.camera_height);
  site.camera_half_angle = p.camera_half_angle;
  return site;
}

namespace {

// A height-grid cell no return fell in.
constexpr float kEmptyCell = -std::numeric_limits<float>::infinity();

// A grid of `cell` over `b` holding the highest return per cell (a surface model: roofs,
// crowns); cells without a return hold kEmptyCell.
HeightGrid HighestReturnGrid(const Cloud& cloud, const XyBounds& b, double cell) {
  const Eigen::Vector2d& lo = b.lo;
  const Eigen::Vector2d& hi = b.hi;
  HeightGrid g;
  g.origin = lo;
  g.cell = cell;
  g.nx = static_cast<int>(std::ceil((hi.x() - lo.x()) / cell)) + 1;
  g.ny = static_cast<int>(std::ceil((hi.y() - lo.y()) / cell)) + 1;
  g.z.assign(static_cast<std::size_t>(g.nx) * g.ny, kEmptyCell);
  for (const auto& q : cloud) {
    const int ix = std::clamp(static_cast<int>(std::lround((q.x - lo.x()) / cell)), 0, g.nx - 1);
    const int iy = std::clamp(static_cast<int>(std::lround((q.y - lo.y()) / cell)), 0, g.ny - 1);
    float& z = g.z[ix + g.nx * iy];
    z = std::max(z, q.z);
  }
  return g;
}

// Fills empty cells from filled neighbours (their mean), ring by ring, until none changes.
void FillEmptyCells(HeightGrid* grid) {
  HeightGrid& g = *grid;
  for (bool changed = true; changed;) {
    changed = false;
    std::vector<float> next = g.z;
    for (int iy = 0; iy < g.ny; ++iy) {
      for (int ix = 0; ix < g.nx; ++ix) {
        if (g.z[ix + g.nx * iy] != kEmptyCell) continue;
        double sum = 0;
        int n = 0;
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            const int jx = ix + dx, jy = iy + dy;
            if (jx < 0 || jy < 0 || jx >= g.nx || jy >= g.ny) continue;
            const float v = g.z[jx + g.nx * jy];
            if (v != kEmptyCell) {
              sum += v;
              ++n;
            }
          }
        }
        if (n > 0) {
          next[ix + g.nx * iy] = static_cast<float>(sum / n);
          changed = true;
        }
      }
    }
    g.z.swap(next);
  }
}

// Terrain under a surface grid: per cell, the lowest sample within ~6 m.
std::vector<float> LocalTerrain(const HeightGrid& g, double cell) {
  const int w = std::max(1, static_cast<int>(std::lround(6.0 / cell)));
  std::vector<float> terrain(g.z.size());
  for (int iy = 0; iy < g.ny; ++iy) {
    for (int ix = 0; ix < g.nx; ++ix) {
      float m = std::numeric_limits<float>::infinity();
      for (int jy = std::max(0, iy - w); jy <= std::min(g.ny - 1, iy + w); ++jy) {
        for (int jx = std::max(0, ix - w); jx <= std::min(g.nx - 1, ix + w); ++jx) {
          m = std::min(m, g.z[jx + g.nx * jy]);
        }
      }
      terrain[ix + g.nx * iy] = m;
    }
  }
  return terrain;
}

// Where the UGV may drive on a tile: inside the border, and the cell and its neighbours within
// max_step of the terrain.
struct TileDrivable {
  const HeightGrid& g;
  const std::vector<float>& terrain;
  XyBounds bounds;
  const AerialTileSiteParams& p;

  bool operator()(const Eigen::Vector2d& q) const {
    const Eigen::Vector2d& lo = bounds.lo;
    const Eigen::Vector2d& hi = bounds.hi;
    if (q.x() < lo.x() + p.border || q.y() < lo.y() + p.border || q.x() > hi.x() - p.border ||
        q.y() > hi.y() - p.border) {
      return false;
    }
    const int ix = static_cast<int>(std::lround((q.x() - lo.x()) / p.cell));
    const int iy = static_cast<int>(std::lround((q.y() - lo.y()) / p.cell));
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int jx = std::clamp(ix + dx, 0, g.nx - 1), jy = std::clamp(iy + dy, 0, g.ny - 1);
        if (g.z[jx + g.nx * jy] - terrain[jx + g.nx * jy] > p.max_step) return false;
      }
    }
    return true;
  }
};

// Sets `*start` to the drivable cell nearest the tile's centre (searched on a grid of p.cell inside
// the border); false when there is none.
bool NearestDrivableCell(const TileDrivable& free_at, Eigen::Vector2d* start) {
  const Eigen::Vector2d& lo = free_at.bounds.lo;
  const Eigen::Vector2d& hi = free_at.bounds.hi;
  const AerialTileSiteParams& p = free_at.p;
  const Eigen::Vector2d centre = (lo + hi) / 2;
  Eigen::Vector2d pos = centre;
  double best = std::numeric_limits<double>::infinity();
  for (double y = lo.y() + p.border; y <= hi.y() - p.border; y += p.cell) {
    for (double x = lo.x() + p.border; x <= hi.x() - p.border; x += p.cell) {
      const Eigen::Vector2d q(x, y);
      const double d = (q - centre).norm();
      if (d < best && free_at(q)) {
        best = d;
        pos = q;
      }
    }
  }
  *start = pos;
  return std::isfinite(best);
}

// A seeded walk of `length` from `pos` over drivable cells, keeping 4 m ahead free and turning
// round at dead ends; appends the start and every step taken to `path`.
void WalkTile(Eigen::Vector2d pos, double length, const TileDrivable& free_at, std::mt19937_64& rng,
              std::vector<Eigen::Vector2d>* path) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  double heading = 2 * M_PI * unit(rng);
  const double step = 0.8;
  path->push_back(pos);
  for (double s = 0; s < length; s += step) {
    heading += (unit(rng) - 0.5) * 0.15;
    const double sign = unit(rng) < 0.5 ? 1.0 : -1.0;
    if (!FanStep(&pos, &heading, sign, step, 4.0, free_at)) {
      heading += M_PI;  // dead end: turn round
      continue;
    }
    path->push_back(pos);
  }
}

}  // namespace

absl::StatusOr<SiteModel> MakeAerialTileSite(const CloudPtr& cloud, const AerialTileSiteParams& p) {
  if (cloud == nullptr || cloud->empty())
    return absl::InvalidArgumentError("aerial tile: empty cloud");
  if (!(p.cell > 0) || !(p.path_length > 0) || p.border < 0 || !(p.max_step > 0)) {
    return absl::InvalidArgumentError("aerial tile: bad parameters");
  }
  const XyBounds bounds = CloudXyBounds(*cloud);
  if ((bounds.hi - bounds.lo).minCoeff() < 2 * p.border + 10) {
    return absl::InvalidArgumentError("aerial tile: too small for the border");
  }
  SiteModel site;
  site.name = "aerial-tile";
  site.min_xy = bounds.lo;
  site.max_xy = bounds.hi;
  site.aerial_cloud = cloud;
  site.geometry.ground = HighestReturnGrid(*cloud, bounds, p.cell);
  FillEmptyCells(&site.geometry.ground);
  const std::vector<float> terrain = LocalTerrain(site.geometry.ground, p.cell);
  const TileDrivable free_at{site.geometry.ground, terrain, bounds, p};
  // Start at the drivable cell nearest the centre; then a seeded walk.
  std::mt19937_64 rng(p.seed);
  Eigen::Vector2d start;
  if (!NearestDrivableCell(free_at, &start)) {
    return absl::FailedPreconditionError("aerial tile: no drivable cell");
  }
  WalkTile(start, p.path_length, free_at, rng, &site.path);
  return site;
}

namespace {

using UavPoint = ColourSample;

// Every camera ray's hit, with depth noise, shading and the scale error applied; not thinned.
absl::StatusOr<std::vector<UavPoint>> CastUavPoints(const SiteModel& site, const UavMapParams& p) {
  if (site.camera_positions.empty()) return absl::InvalidArgumentError("uav map: no camera poses");
  if (!(p.ray_spacing > 0) || p.noise_base < 0 || p.noise_per_m2 < 0 || p.voxel < 0 ||
      !(std::abs(p.scale_error) < 0.5) || !(p.max_range > 0) || !(p.sun_direction.norm() > 0) ||
      !(p.ambient >= 0 && p.ambient <= 1) || !(p.colour_noise >= 0)) {
    return absl::InvalidArgumentError("uav map: bad parameters");
  }
  const RayCaster caster(site.geometry);
  const int cams = static_cast<int>(site.camera_positions.size());
  std::vector<std::vector<UavPoint>> per_camera(cams);
  const double ground_z = site.geometry.ground.nx > 0 ? site.geometry.ground.HeightAt(0, 0) : 0.0;
  const Eigen::Vector3d sun = p.sun_direction.normalized();
#pragma omp parallel for schedule(dynamic)
  for (int c = 0; c < cams; ++c) {
    const Eigen::Vector3d cam = site.camera_positions[c];
    const double depth = std::max(cam.z() - ground_z, 1.0);
    const double r = depth * std::tan(site.camera_half_angle);
    const int rays = static_cast<int>(M_PI * r * r / (p.ray_spacing * p.ray_spacing));
    const std::uint64_t key = Mix(p.seed * 1000003ULL + static_cast<std::uint64_t>(c));
    auto& out = per_camera[c];
    out.reserve(rays);
    for (int i = 0; i < rays; ++i) {
      const std::uint64_t k = Mix(key + 4 * static_cast<std::uint64_t>(i));
      const double rr = r * std::sqrt(HashUniform(k)), th = 2 * M_PI * HashUniform(k + 1);
      const Eigen::Vector3d dir(rr * std::cos(th), rr * std::sin(th), -depth);
      const auto hit = caster.Cast(cam, dir, p.max_range);
      if (!hit) continue;
      const double sigma = p.noise_base + p.noise_per_m2 * hit->range * hit->range;
      const Eigen::Vector3d q = hit->point + dir.normalized() * (sigma * HashGaussian(k + 2));
      // Lambertian: a face turned from the sun keeps only the ambient share of the light.
      const double light = p.ambient + (1.0 - p.ambient) * std::max(0.0, hit->normal.dot(sun));
      Eigen::Vector3f rgb;
      const std::uint64_t kc = Mix(k + 3);
      for (int ch = 0; ch < 3; ++ch) {
        const double v = hit->albedo[ch] * light + p.colour_noise * HashGaussian(kc + ch);
        rgb[ch] = static_cast<float>(std::clamp(v, 0.0, 1.0));
      }
      out.push_back({q.cast<float>(), rgb});
    }
  }
  const Eigen::Vector3d centre(0.5 * (site.min_xy.x() + site.max_xy.x()),
                               0.5 * (site.min_xy.y() + site.max_xy.y()), ground_z);
  std::vector<UavPoint> all;
  for (const auto& v : per_camera) {
    for (const auto& q : v) {
      const Eigen::Vector3d s = centre + (1.0 + p.scale_error) * (q.p.cast<double>() - centre);
      all.push_back({s.cast<float>(), q.rgb});
    }
  }
  if (all.empty()) return absl::InvalidArgumentError("uav map: no ray hit the scene");
  return all;
}

// Linear [0, 1] to an 8-bit sRGB-like value (gamma 2.2): what a camera's JPEG would hold.
std::uint8_t EncodeChannel(double linear) {
  const double v = std::pow(std::clamp(linear, 0.0, 1.0), 1.0 / 2.2);
  return static_cast<std::uint8_t>(std::lround(255.0 * v));
}

}  // namespace

ColourPointT MakeColourPoint(const Eigen::Vector3f& p, const Eigen::Vector3d& rgb) {
  ColourPointT q(EncodeChannel(rgb[0]), EncodeChannel(rgb[1]), EncodeChannel(rgb[2]));
  q.x = p.x();
  q.y = p.y();
  q.z = p.z();
  return q;
}

namespace {

struct VoxelKey {
  std::int64_t x, y, z;
  bool operator==(const VoxelKey& o) const { return x == o.x && y == o.y && z == o.z; }
};
struct VoxelKeyHash {
  std::size_t operator()(const VoxelKey& k) const {
    return static_cast<std::size_t>(
        Mix(static_cast<std::uint64_t>(k.x) ^
            Mix(static_cast<std::uint64_t>(k.y) ^ Mix(static_cast<std::uint64_t>(k.z)))));
  }
};

}  // namespace

// The xyz arithmetic is VoxelDownsample's (core/cloud/filters.cc: double sums, voxels in order of
// first appearance), so the coloured map's points are bit-identical to the xyz map's (tested).
absl::StatusOr<ColourCloudPtr> ColourVoxelDownsample(const std::vector<ColourSample>& points,
                                                     double leaf) {
  constexpr double kMaxKey = 4.6e18;
  const double inv_leaf = 1.0 / leaf;
  struct Sum {
    double x = 0, y = 0, z = 0;
    Eigen::Vector3d rgb = Eigen::Vector3d::Zero();
    std::size_t n = 0;
  };
  std::unordered_map<VoxelKey, std::size_t, VoxelKeyHash> slot_of;
  slot_of.reserve(points.size());
  std::vector<Sum> sums;
  for (const UavPoint& u : points) {
    const double fx = std::floor(u.p.x() * inv_leaf);
    const double fy = std::floor(u.p.y() * inv_leaf);
    const double fz = std::floor(u.p.z() * inv_leaf);
    if (std::abs(fx) > kMaxKey || std::abs(fy) > kMaxKey || std::abs(fz) > kMaxKey) {
      return absl::InvalidArgumentError(absl::StrCat("uav map: voxel ", leaf, " too small"));
    }
    const VoxelKey key{static_cast<std::int64_t>(fx), static_cast<std::int64_t>(fy),
                       static_cast<std::int64_t>(fz)};
    const auto [it, inserted] = slot_of.try_emplace(key, sums.size());
    if (inserted) sums.emplace_back();
    Sum& s = sums[it->second];
    s.x += u.p.x();
    s.y += u.p.y();
    s.z += u.p.z();
    s.rgb += u.rgb.cast<double>();
    ++s.n;
  }
  auto out = std::make_shared<ColourCloud>();
  out->reserve(sums.size());
  for (const Sum& s : sums) {
    const double inv_n = 1.0 / static_cast<double>(s.n);
    const Eigen::Vector3f p(static_cast<float>(s.x * inv_n), static_cast<float>(s.y * inv_n),
                            static_cast<float>(s.z * inv_n));
    out->push_back(MakeColourPoint(p, s.rgb * inv_n));
  }
  out->width = static_cast<std::uint32_t>(out->size());
  out->height = 1;
  out->is_dense = true;
  return out;
}

absl::StatusOr<CloudPtr> SimulateUavMap(const SiteModel& site, const UavMapParams& p) {
  auto points = CastUavPoints(site, p);
  if (!points.ok()) return points.status();
  auto cloud = std::make_shared<Cloud>();
  cloud->reserve(points->size());
  for (const UavPoint& u : *points) cloud->push_back(PointT(u.p.x(), u.p.y(), u.p.z()));
  cloud->width = cloud->size();
  cloud->height = 1;
  if (p.voxel > 0) return VoxelDownsample(*cloud, p.voxel);
  return cloud;
}

absl::StatusOr<CloudPtr> SimulateAirborneLidarMap(const SiteModel& site,
                                                  const AirborneLidarParams& p) {
  if (!(p.altitude > 1) || !(p.line_spacing > 0) || !(p.point_spacing > 0.05) || !(p.noise >= 0) ||
      !(p.max_range > p.altitude) ||
      !(site.max_xy.x() > site.min_xy.x() && site.max_xy.y() > site.min_xy.y())) {
    return absl::InvalidArgumentError("airborne lidar map: bad parameters or site extent");
  }
  const Eigen::Vector2d lo = site.min_xy, hi = site.max_xy;
  const double cells = (hi.x() - lo.x()) * (hi.y() - lo.y()) / (p.point_spacing * p.point_spacing);
  if (cells > 1e8) return absl::InvalidArgumentError("airborne lidar map: over 1e8 returns");
  const RayCaster caster(site.geometry);
  const Eigen::Vector2d mid = (lo + hi) / 2;
  const double ground_z =
      site.geometry.ground.nx > 0 ? site.geometry.ground.HeightAt(mid.x(), mid.y()) : 0.0;
  const double sensor_z = ground_z + p.altitude;
  const int ny = static_cast<int>(std::ceil((hi.y() - lo.y()) / p.point_spacing));
  const int nx = static_cast<int>(std::ceil((hi.x() - lo.x()) / p.point_spacing));
  std::vector<std::vector<Eigen::Vector3f>> rows(ny);
#pragma omp parallel for schedule(dynamic)
  for (int iy = 0; iy < ny; ++iy) {
    for (int ix = 0; ix < nx; ++ix) {
      // A jittered sample of the ground plane, scanned from the nearest flight line above it.
      const std::uint64_t k =
          Mix(p.seed * 2654435761ULL + static_cast<std::uint64_t>(iy) * 1000003ULL + ix);
      const double x = lo.x() + (ix + HashUniform(k)) * p.point_spacing;
      const double y = lo.y() + (iy + HashUniform(k + 1)) * p.point_spacing;
      const double line_x =
          lo.x() + (std::floor((x - lo.x()) / p.line_spacing) + 0.5) * p.line_spacing;
      const Eigen::Vector3d from(line_x, y, sensor_z);
      const Eigen::Vector3d dir = Eigen::Vector3d(x, y, ground_z) - from;
      const auto hit = caster.Cast(from, dir, p.max_range);
      if (!hit) continue;
      const Eigen::Vector3d q = hit->point + dir.normalized() * (p.noise * HashGaussian(k + 2));
      rows[iy].push_back(q.cast<float>());
    }
  }
  auto cloud = std::make_shared<Cloud>();
  for (const auto& r : rows) {
    for (const Eigen::Vector3f& q : r) cloud->push_back(PointT(q.x(), q.y(), q.z()));
  }
  if (cloud->empty()) return absl::InvalidArgumentError("airborne lidar map: no ray hit the scene");
  cloud->width = static_cast<std::uint32_t>(cloud->size());
  cloud->height = 1;
  return cloud;
}

absl::StatusOr<ColourCloudPtr> SimulateColouredUavMap(const SiteModel& site,
                                                      const UavMapParams& p) {
  auto points = CastUavPoints(site, p);
  if (!points.ok()) return points.status();
  if (p.voxel > 0) return ColourVoxelDownsample(*points, p.voxel);
  auto cloud = std::make_shared<ColourCloud>();
  cloud->reserve(points->size());
  for (const UavPoint& u : *points) cloud->push_back(MakeColourPoint(u.p, u.rgb.cast<double>()));
  cloud->width = static_cast<std::uint32_t>(cloud->size());
  cloud->height = 1;
  return cloud;
}

absl::Status SaveColourPcd(const std::string& path, const ColourCloud& cloud) {
  // Written by hand (the PCD v0.7 binary layout PCL writes for PointXYZRGB) so core/sim needs no
  // PCL I/O library; PCL's reader and core/cloud/io.cc read it back (tested).
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return absl::InternalError(absl::StrCat("cannot write ", path));
  const std::size_t n = cloud.size();
  out << "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\n"
      << "SIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH " << n << "\nHEIGHT 1\n"
      << "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << n << "\nDATA binary\n";
  std::vector<char> data(n * 16);
  for (std::size_t i = 0; i < n; ++i) {
    const ColourPointT& q = cloud[i];
    const float xyz[3] = {q.x, q.y, q.z};
    const std::uint32_t rgba = q.rgba;
    std::memcpy(&data[16 * i], xyz, 12);
    std::memcpy(&data[16 * i + 12], &rgba, 4);
  }
  out.write(data.data(), static_cast<std::streamsize>(data.size()));
  out.close();
  if (!out) return absl::InternalError(absl::StrCat("cannot write ", path));
  return absl::OkStatus();
}

CloudPtr SimulateLidarScan(const RayCaster& caster, const Eigen::Isometry3d& T_map_sensor,
                           const LidarParams& lidar, std::uint64_t noise_key) {
  const int cols = std::max(1, static_cast<int>(std::lround(2 * M_PI / lidar.azimuth_step)));
  const int rows = std::max(1, lidar.channels);
  std::vector<Eigen::Vector3f> pts(static_cast<std::size_t>(rows) * cols);
  std::vector<char> valid(pts.size(), 0);
  const Eigen::Vector3d o = T_map_sensor.translation();
  const Eigen::Matrix3d R = T_map_sensor.linear();
#pragma omp parallel for schedule(static)
  for (int row = 0; row < rows; ++row) {
    const double e = rows == 1 ? lidar.min_elevation
                               : lidar.min_elevation +
                                     row * (lidar.max_elevation - lidar.min_elevation) / (rows - 1);
    for (int col = 0; col < cols; ++col) {
      const double a = col * 2 * M_PI / cols;
      const Eigen::Vector3d ds(std::cos(e) * std::cos(a), std::cos(e) * std::sin(a), std::sin(e));
      const auto hit = caster.Cast(o, R * ds, lidar.max_range, lidar.min_range);
      if (!hit) continue;
      const std::size_t idx = static_cast<std::size_t>(row) * cols + col;
      const double range = hit->range + lidar.range_noise * HashGaussian(Mix(noise_key) + idx);
      pts[idx] = (ds * range).cast<float>();
      valid[idx] = 1;
    }
  }
  auto cloud = std::make_shared<Cloud>();
  for (std::size_t i = 0; i < pts.size(); ++i) {
    if (valid[i]) cloud->push_back(PointT(pts[i].x(), pts[i].y(), pts[i].z()));
  }
  cloud->width = cloud->size();
  cloud->height = 1;
  return cloud;
}

absl::StatusOr<UgvRun> SimulateUgvRun(const SiteModel& site, const UgvRunParams& p) {
  if (p.scans < 1 || !(p.spacing > 0) || p.start_offset < 0 || p.lidar.channels < 1 ||
      !(p.lidar.azimuth_step > 0) || !(p.lidar.max_range > p.lidar.min_range) ||
      p.lidar.range_noise < 0 || p.drift.translation < 0 || p.drift.yaw < 0) {
    return absl::InvalidArgumentError("ugv run: bad parameters");
  }
  // Arc-length positions along the path.
  std::vector<double> acc = {0.0};
  for (std::size_t i = 0; i + 1 < site.path.size(); ++i) {
    acc.push_back(acc.back() + (site.path[i + 1] - site.path[i]).norm());
  }
  const double needed = p.start_offset + (p.scans - 1) * p.spacing;
  if (site.path.size() < 2 || acc.back() < needed) {
    return absl::InvalidArgumentError("ugv run: the path is shorter than the run (" +
                                      std::to_string(acc.back()) + " m < " +
                                      std::to_string(needed) + " m)");
  }
  const HeightGrid& g = site.geometry.ground;
  const RayCaster caster(site.geometry);
  std::vector<Eigen::Isometry3d> truth;
  for (int i = 0; i < p.scans; ++i) {
    const double s = p.start_offset + i * p.spacing;
    std::size_t seg = 0;
    while (seg + 2 < acc.size() && acc[seg + 1] < s) ++seg;
    const Eigen::Vector2d a = site.path[seg], b = site.path[seg + 1];
    const double u = (s - acc[seg]) / std::max(acc[seg + 1] - acc[seg], 1e-9);
    const Eigen::Vector2d xy = a + u * (b - a);
    // Heading along the path; the robot's z axis follows the ground's normal.
    const Eigen::Vector2d h2 = (b - a).normalized();
    const double e = 0.4;
    const double gx = (g.HeightAt(xy.x() + e, xy.y()) - g.HeightAt(xy.x() - e, xy.y())) / (2 * e);
    const double gy = (g.HeightAt(xy.x(), xy.y() + e) - g.HeightAt(xy.x(), xy.y() - e)) / (2 * e);
    const Eigen::Vector3d z = Eigen::Vector3d(-gx, -gy, 1.0).normalized();
    Eigen::Vector3d x(h2.x(), h2.y(), 0.0);
    x = (x - x.dot(z) * z).normalized();
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear().col(0) = x;
    T.linear().col(1) = z.cross(x);
    T.linear().col(2) = z;
    T.translation() =
        Eigen::Vector3d(xy.x(), xy.y(), g.HeightAt(xy.x(), xy.y())) + p.lidar.sensor_height * z;
    truth.push_back(T);
  }
  UgvRun run;
  run.T_map_odom = truth.front();
  std::mt19937_64 rng(Mix(p.seed ^ 0xd1f7ULL));
  std::normal_distribution<double> n01(0.0, 1.0);
  Eigen::Isometry3d T_odom = Eigen::Isometry3d::Identity();
  run.scans.resize(p.scans);
  for (int i = 0; i < p.scans; ++i) {
    if (i > 0) {
      Eigen::Isometry3d delta = truth[i - 1].inverse() * truth[i];
      const double dist = delta.translation().norm();
      // Odometry errors grow with the distance driven: a random walk per metre.
      delta.translation().x() += p.drift.translation * dist * n01(rng);
      delta.translation().y() += p.drift.translation * dist * n01(rng);
      delta.linear() = delta.linear() *
                       Eigen::AngleAxisd(p.drift.yaw * dist * n01(rng), Eigen::Vector3d::UnitZ())
                           .toRotationMatrix();
      T_odom = T_odom * delta;
    }
    run.scans[i].T_odom_scan = T_odom;
    run.scans[i].T_map_scan = truth[i];
  }
  for (int i = 0; i < p.scans; ++i) {
    run.scans[i].points = SimulateLidarScan(caster, truth[i], p.lidar,
                                            Mix(p.seed * 7919ULL + static_cast<std::uint64_t>(i)));
  }
  return run;
}

}  // namespace mapalign
