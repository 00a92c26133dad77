// A ray-castable scene model for the search-and-rescue simulator: a ground height field plus
// oriented boxes and vertical cylinders, each with a diffuse colour (albedo), with a 2D grid that
// makes casting millions of rays cheap.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <optional>
#include <vector>

namespace mapalign {

/// A regular grid of heights over the xy plane, bilinearly interpolated between cell centres.
struct HeightGrid {
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();  ///< xy of the first sample [m]
  double cell = 1.0;                                 ///< sample spacing [m]
  int nx = 0;                                        ///< samples along x
  int ny = 0;                                        ///< samples along y
  std::vector<float> z;                              ///< heights [m], index ix + nx * iy
  /// Optional diffuse colour per sample (linear RGB in [0, 1], indexed as z); empty:
  /// kDefaultAlbedo.
  std::vector<Eigen::Vector3f> albedo;

  /// True when (x, y) lies within the sampled area.
  bool Contains(double x, double y) const;
  /// Interpolated height at (x, y), clamped to the border outside the grid [m].
  double HeightAt(double x, double y) const;
  /// Highest sample [m] (-inf for an empty grid).
  double MaxHeight() const;
  /// Interpolated albedo at (x, y), clamped to the border; kDefaultAlbedo without an albedo grid.
  Eigen::Vector3f AlbedoAt(double x, double y) const;
};

/// The albedo of a surface that was given none: mid grey (linear RGB).
inline const Eigen::Vector3f kDefaultAlbedo = Eigen::Vector3f::Constant(0.5f);

/// A solid box: points p with |(T_world_box^-1 p)_i| <= half_extents_i.
struct SceneBox {
  Eigen::Isometry3d T_world_box = Eigen::Isometry3d::Identity();
  Eigen::Vector3d half_extents = Eigen::Vector3d::Constant(0.5);  ///< [m]
  Eigen::Vector3f albedo = kDefaultAlbedo;  ///< diffuse colour, linear RGB in [0, 1]
};

/// A solid vertical cylinder standing on `base` (centre of its bottom disc).
struct SceneCylinder {
  Eigen::Vector3d base = Eigen::Vector3d::Zero();  ///< [m]
  double radius = 0.5;                             ///< [m]
  double height = 1.0;                             ///< [m]
  Eigen::Vector3f albedo = kDefaultAlbedo;         ///< diffuse colour, linear RGB in [0, 1]
};

/// Everything a ray can hit.
struct SceneGeometry {
  HeightGrid ground;  ///< may be empty (nx = 0): no ground
  std::vector<SceneBox> boxes;
  std::vector<SceneCylinder> cylinders;
};

/// The first surface a ray meets.
struct RayHit {
  double range = 0.0;                                 ///< distance along the unit ray [m]
  Eigen::Vector3d point = Eigen::Vector3d::Zero();    ///< [m]
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  ///< surface normal, facing the ray origin
  Eigen::Vector3f albedo = kDefaultAlbedo;  ///< diffuse colour of the surface hit, linear RGB
};

/// Casts rays against a fixed SceneGeometry. Immutable after construction; Cast is thread-safe.
class RayCaster {
 public:
  /// Indexes `geometry` (copied) in an xy grid of `bin_size` [m] cells.
  explicit RayCaster(SceneGeometry geometry, double bin_size = 2.0);

  /// The nearest hit within (min_range, max_range] [m] along `direction` (need not be unit), or
  /// nullopt. Rays starting inside a solid ignore that solid.
  std::optional<RayHit> Cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction,
                             double max_range, double min_range = 0.0) const;

  const SceneGeometry& geometry() const { return geometry_; }

 private:
  std::optional<RayHit> CastGround(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min,
                                   double t_max) const;

  SceneGeometry geometry_;
  std::vector<Eigen::Isometry3d> box_inverse_;  // T_box_world per box
  double bin_ = 2.0;
  Eigen::Vector2d bin_origin_ = Eigen::Vector2d::Zero();
  int bins_x_ = 0;
  int bins_y_ = 0;
  // Objects overlapping each bin: box index i as i, cylinder j as -(j + 1).
  std::vector<std::vector<int>> bins_;
  double ground_max_ = 0.0;
};

}  // namespace mapalign
