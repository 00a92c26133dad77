// Synthetic structured scenes for tests and the demo: ground, boxes, cylinders and walls, sampled
// as an aerial-like map (dense, noisier, seen from above) or a ground-like scan (sparser, local).
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"
#include "core/util/hash.h"

namespace mapalign {

/// Scene and sampling parameters.
struct SceneParams {
  double extent = 40.0;  ///< square site side [m]
  int objects = 40;      ///< boxes and cylinders placed at random
  double spacing = 0.1;  ///< surface sampling step [m]
  double noise = 0.01;   ///< Gaussian noise sigma per axis [m]
  bool aerial = false;   ///< true: drop surfaces facing down and cut walls' lowest part
  Eigen::Vector2d crop_centre = Eigen::Vector2d::Zero();  ///< sub-map centre [m]
  double crop_radius = 0.0;       ///< > 0: keep points within this horizontal radius [m]
  std::uint64_t layout_seed = 1;  ///< the scene's layout (same seed: same site)
  std::uint64_t noise_seed = 2;   ///< sampling noise (differs between map and sub-map)
};

/// Samples the scene. Errors: INVALID_ARGUMENT for non-positive extent or spacing.
absl::StatusOr<CloudPtr> MakeStructuredScene(const SceneParams& params);

/// A cross-modal pair: a dense, noisier aerial-like map of a site and a sparser ground-like sub-map
/// of part of it, seen under a random SE(3).
struct CrossModalPairParams {
  double extent = 40.0;  ///< site side [m]
  int objects = 40;
  double map_spacing = 0.1;                                  ///< [m]
  double map_noise = 0.04;                                   ///< [m]
  double submap_spacing = 0.2;                               ///< [m]
  double submap_noise = 0.02;                                ///< [m]
  Eigen::Vector2d crop_centre = Eigen::Vector2d(4.0, -3.0);  ///< sub-map centre in the site [m]
  double crop_radius = 12.0;                                 ///< [m]
  double max_translation = 20.0;                             ///< of the random motion, per axis [m]
  std::uint64_t seed = 7;  ///< layout = seed, noise = seed + 100 / + 200, motion from seed
};

/// The map, the sub-map in its own frame, and the ground truth p_map = T_map_submap * p_submap.
struct CrossModalPair {
  CloudPtr map;
  CloudPtr submap;
  Eigen::Isometry3d T_map_submap = Eigen::Isometry3d::Identity();
};

/// Builds the pair. Errors as MakeStructuredScene.
absl::StatusOr<CrossModalPair> MakeCrossModalPair(const CrossModalPairParams& params = {});

/// A random rigid transform: any rotation (uniform on SO(3)) and a translation within
/// max_translation per axis [m], from `seed`.
Eigen::Isometry3d RandomTransform(std::uint64_t seed, double max_translation);

/// Returns `cloud` transformed by T.
CloudPtr TransformCloud(const Cloud& cloud, const Eigen::Isometry3d& T);

/// A uniform value in (0, 1) that depends on `key` only (53 bits of SplitMix64(key)).
inline double HashUniform(std::uint64_t key) {
  return (static_cast<double>(SplitMix64(key) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

/// A standard normal value that depends on `key` only (Box-Muller on two HashUniform values).
inline double HashGaussian(std::uint64_t key) {
  const double u1 = HashUniform(key), u2 = HashUniform(key ^ 0x5851f42d4c957f2dULL);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

/// One step of a robot's walk over free ground: headings fanning out from `*heading` in 10 deg
/// steps to either side (first towards `sign`, +1 or -1), up to 90 deg; the first whose next
/// `lookahead` metres are free (`free(xy)` true at every `step`) is taken: `*pos` moves `step`
/// along it and `*heading` becomes it. False when none is free (a dead end; nothing moves).
template <typename Free>
bool FanStep(Eigen::Vector2d* pos, double* heading, double sign, double step, double lookahead,
             const Free& free) {
  for (int k = 0; k <= 18; ++k) {
    const double h = *heading + sign * ((k + 1) / 2) * (k % 2 == 0 ? 1 : -1) * 0.1745;
    const Eigen::Vector2d dir(std::cos(h), std::sin(h));
    bool ok = true;
    for (double a = step; a <= lookahead && ok; a += step) ok = free(*pos + a * dir);
    if (ok) {
      *heading = h;
      *pos += step * dir;
      return true;
    }
  }
  return false;
}

/// The xy extent of a cloud [m].
struct XyBounds {
  Eigen::Vector2d lo, hi;
};

/// The smallest box holding every point's xy (lo +inf, hi -inf for an empty cloud).
XyBounds CloudXyBounds(const Cloud& cloud);

}  // namespace mapalign
