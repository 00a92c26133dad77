// Cross-view registration on bird's-eye-view grids: a gravity-aligned ground sub-map and an aerial
// map share little local 3-D detail (the robot sees walls and trunks, the drone roofs and crowns),
// but both show where something stands above the terrain. Both clouds become grids of the height
// above the local terrain, clamped (a robot sees a wall to a few metres, a drone its roof); the
// sub-map's grid is correlated with the map's over every shift by FFT, for every yaw bin, and the
// best peaks become 4-DoF candidates (x, y, yaw, z) for 3-D verification and ICP.
// After Fankhauser et al., "Collaborative navigation for flying and walking robots", IROS 2016.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <complex>
#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "core/cloud/cloud_types.h"

namespace mapalign {

/// How a cloud becomes a grid (map and sub-map use the same values).
struct BevGridParams {
  /// The terrain under a cell is the lowest point within a square window of this side [m]: wider
  /// than a building (whose roof is not terrain), narrow enough to follow slopes.
  double terrain_window = 24.0;
  /// Heights above the terrain are clamped to [0, this] [m]: a ground LiDAR sees a wall to about
  /// 2 m at 5-10 m (upper beams at +10 to +15 deg), a drone sees the roof above it.
  double height_clamp = 2.0;
  /// A cell's lowest and highest points count only when another point of it or of its 8
  /// neighbours lies within this height of them [m] (isolated outliers do not set the terrain or a
  /// top); 0: every point counts.
  double support_distance = 0.5;
};

/// A gravity-aligned 2.5-D grid. Cell (ix, iy) covers [origin + (ix, iy) * cell, + cell); index
/// ix + nx * iy. Unobserved cells are NaN.
struct BevGrid {
  double cell = 1.0;                                 ///< [m]
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();  ///< corner of cell (0, 0) [m]
  int nx = 0;
  int ny = 0;
  std::vector<float> height;   ///< clamped height above the terrain [m]
  std::vector<float> terrain;  ///< terrain elevation [m]
  /// Elevation of the cell's highest supported point [m]: the top surface an aerial sensor saw,
  /// with the space above it seen empty.
  std::vector<float> top;
  std::size_t observed() const;  ///< cells with a finite height
};

/// The grid of `cloud` (finite points, gravity-aligned: up is +z) at `cell` [m]. Errors:
/// INVALID_ARGUMENT for an empty cloud, cell <= 0 or a grid over 2^26 cells.
absl::StatusOr<BevGrid> BuildBevGrid(const Cloud& cloud, double cell,
                                     const BevGridParams& params = {});

/// The cell size the map side uses when none is given: 2.5 x the cloud's median nearest-neighbour
/// spacing, within [0.5, 3] m (a grid finer than the sampling has holes; coarser loses walls).
/// Errors: INVALID_ARGUMENT for an empty cloud.
absl::StatusOr<double> ChooseBevCell(const Cloud& cloud);

/// The map side, computed once per map: its grid and the grid's spectrum, padded for sub-maps up
/// to `max_submap_radius` [m]. Immutable; thread-safe.
class BevMap {
 public:
  /// Errors: INVALID_ARGUMENT for a grid with no observed cell or bad sizes.
  static absl::StatusOr<BevMap> Build(BevGrid grid, const BevGridParams& params,
                                      double max_submap_radius);
  const BevGrid& grid() const;
  const BevGridParams& params() const;
  double max_submap_radius() const;

 private:
  friend struct BevSearch;
  struct State;
  std::shared_ptr<const State> state_;
};

/// Parameters of the exhaustive search.
/// The search runs exhaustively at twice the map's cell and yaw_step, then refines the best
/// coarse_candidates at the map's cell and fine_yaw_step.
struct BevSearchParams {
  double yaw_step = 4.0 * M_PI / 180.0;       ///< coarse yaw bins over the full turn [rad]
  double fine_yaw_step = 1.0 * M_PI / 180.0;  ///< refinement within one coarse bin [rad]
  int peaks_per_yaw = 8;                      ///< local maxima kept per coarse yaw bin
  int coarse_candidates = 96;                 ///< best distinct coarse peaks refined
  int candidates = 8;                         ///< best distinct refined candidates returned
  /// Peaks closer than this [m] and this [rad] to a better one are the same candidate. Narrow: on
  /// the Autzen runs a near miss (7 m and 6-7 deg off, a higher grid score) absorbed the right
  /// pose at 4 m and 6 deg; candidates that ICP brings together are merged after it.
  double merge_translation = 2.0;
  double merge_yaw = 3.0 * M_PI / 180.0;
  /// Share of the sub-map's observed cells that must fall on observed map cells.
  double min_overlap = 0.5;
  int threads = 0;  ///< 0: all cores
  /// The fine level's sums with the CPU's AVX2 unit when it has one (ncc_window.h): the same
  /// candidates bit for bit, faster; false: the scalar code.
  bool vectorised = true;
};

/// One candidate pose of the gravity-aligned sub-map in the map.
struct BevCandidate {
  Eigen::Isometry3d T_map_aligned = Eigen::Isometry3d::Identity();
  double yaw = 0.0;      ///< [rad]
  double score = 0.0;    ///< normalised correlation over the overlap x overlap share, <= 1
  double overlap = 0.0;  ///< share of the sub-map's observed cells on observed map cells
};

/// What the search did.
struct BevSearchStats {
  int yaw_bins = 0;   ///< coarse yaw bins
  int fft_width = 0;  ///< coarse FFT size
  int fft_height = 0;
  std::size_t submap_cells = 0;  ///< observed cells of the sub-map's grid (yaw 0)
};

/// A sub-map prepared for the search: its points near the centre, relative to it in xy, merged into
/// columns of a quarter cell, with their height above the sub-map's own terrain and that terrain.
struct BevSubmap {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  ///< aligned frame [m]; its z is not used
  std::vector<Eigen::Vector3f> points;  ///< column centres, xy relative to `centre` [m]
  std::vector<float> height;            ///< clamped height above terrain [m]
  std::vector<float> terrain;           ///< terrain under the column [m]
};

/// Prepares `aligned` (finite points, gravity-aligned: up is +z, any yaw and position) for `map`:
/// points farther than the map's max_submap_radius (xy) from `centre` (e.g. the robot's scan
/// positions' mean) are left out. Errors: INVALID_ARGUMENT for an empty sub-map, a non-finite
/// centre, or no point near it.
absl::StatusOr<BevSubmap> PrepareBevSubmap(const BevMap& map, const Cloud& aligned,
                                           const Eigen::Vector3d& centre);

/// Searches (x, y, yaw) for `sub` in `map`: candidates best first, z from the terrains. Errors:
/// INVALID_ARGUMENT for bad parameters or a malformed sub-map.
absl::StatusOr<std::vector<BevCandidate>> SearchBev(const BevMap& map, const BevSubmap& sub,
                                                    const BevSearchParams& params,
                                                    BevSearchStats* stats = nullptr);

/// BevCandidate::score of `sub` at a given pose (its yaw and where it puts the centre), on the
/// map's grid; `overlap` (optional) receives the share of the sub-map's cells the map observes.
double ScoreBevPose(const BevMap& map, const BevSubmap& sub, const Eigen::Isometry3d& T_map_aligned,
                    double* overlap = nullptr);

/// Of `cloud`'s points put into the map by T_map_cloud that fall on observed cells, the share
/// higher than `margin` [m] above the map's top surface around them (the highest `top` of the
/// cell and its 8 neighbours): points in space the aerial sensor saw empty, which a right pose
/// does not put there (a ground robot sees nothing above the roofs and crowns a drone sees).
/// 0 when no point falls on an observed cell; `on_map` (optional) receives how many did.
double AboveTopShare(const BevMap& map, const Cloud& cloud, const Eigen::Isometry3d& T_map_cloud,
                     double margin, std::size_t* on_map = nullptr);

}  // namespace mapalign
