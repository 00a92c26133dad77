// Peer registration methods (Open3D, PCL) behind a plain interface: no PCL or Open3D type crosses
// it, so each peer lives in its own translation unit (their headers and flags do not mix).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace mapalign::bench {

using Points = std::vector<Eigen::Vector3d>;

/// One peer's answer for registering `source` (sub-map) into `target` (map).
struct PeerResult {
  std::string method;
  bool ok = false;    ///< the method returned a transform
  std::string error;  ///< why not, when !ok
  Eigen::Matrix4d T_target_source = Eigen::Matrix4d::Identity();
  double preprocessing_ms = 0.0;         ///< voxel filter, normals and FPFH of both clouds
  double source_preprocessing_ms = 0.0;  ///< the sub-map's share of preprocessing_ms
  double registration_ms = 0.0;          ///< matching + estimation
  double total_ms = 0.0;                 ///< preprocessing + registration
  std::size_t source_points = 0;         ///< after the voxel filter
  std::size_t target_points = 0;
  double fitness = 0.0;        ///< the method's own fitness / inlier fraction
  double refinement_ms = 0.0;  ///< the ICP share of registration_ms (tuned peer only)
  double spacing = 0.0;        ///< the sub-map's measured point spacing [m] (tuned peer only)
  double feature_voxel = 0.0;  ///< the voxel the features were computed at [m]
};

/// Open3D 0.16, as its global registration tutorial: voxel down-sample, normals (radius 2v,
/// max_nn 30), FPFH (radius 5v, max_nn 100); then RANSAC on FPFH (mutual filter, 1.5v, point to
/// point, ransac_n 3, edge-length 0.9 and distance 1.5v checkers, 100000 / 0.999) and FGR
/// (maximum_correspondence_distance 0.5v). Features are computed once and shared by both; each
/// result's total counts the shared preprocessing. Returns {RANSAC, FGR}.
std::vector<PeerResult> RunOpen3dPeers(const Points& source, const Points& target, double voxel,
                                       int seed);

/// Open3D 0.16, a tuned recipe chosen from the data alone (no ground truth): the sub-map's point
/// spacing s (median nearest-neighbour distance, over up to 20000 evenly strided sub-map points
/// against the whole sub-map) gives the feature voxel V = max(v, 4 s); voxel down V, normals
/// (radius 2.5V, max_nn 30), FPFH (radius 7.5V, max_nn 100), RANSAC on FPFH (mutual filter, 1.5V,
/// point to point, ransac_n 3, edge-length 0.9 and distance 1.5V checkers, 200000 / 0.999); then
/// point-to-plane ICP on both clouds voxelised at v (target normals radius 2v, max_nn 30): 30
/// iterations with max correspondence distance 1.5V (the RANSAC inlier distance), then, when
/// V > v, 30 more at 1.5v. Every step is timed: spacing and both clouds' voxel/normals/FPFH as
/// preprocessing (the sub-map's share apart), RANSAC + ICP as registration.
PeerResult RunOpen3dTuned(const Points& source, const Points& target, double voxel, int seed);

/// PCL 1.13 SampleConsensusPrerejective on FPFH, as PCL's alignment_prerejective tutorial: voxel
/// grid v, normals (OMP) radius 2v, FPFH (OMP) radius 5v, 50000 iterations, 3 samples,
/// correspondence randomness 5, similarity 0.9, max correspondence distance 2.5v, inlier
/// fraction 0.25.
PeerResult RunPclPrerejective(const Points& source, const Points& target, double voxel,
                              unsigned seed);

}  // namespace mapalign::bench
