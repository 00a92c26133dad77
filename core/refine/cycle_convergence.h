// ICP's stopping rule: PCL's, and a stop when the iteration has come back to an earlier pose.
#pragma once

#include <pcl/registration/default_convergence_criteria.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <functional>

namespace mapalign {

/// PCL's convergence test (this iteration's step within the translation and rotation
/// thresholds), and also a stop when the pose comes back, within those thresholds, to where it was
/// a few iterations before. On a sparse map the nearest neighbours of some poses flip between two
/// or a few sets, and ICP cycles among their solutions until max_iterations; stopping there gives
/// one of the cycle's poses, as the iteration limit would, sooner. (Tile sub-maps of the
/// evaluation, every pass at 1 mm and 0.08 deg: the point-to-plane passes of the grid candidates
/// ran 28-29 of their 30 iterations on average, 22-26 with this rule; the point-to-point passes
/// creep rather than cycle, which refine_stage.cc's reach-based stop handles.)
class CycleAwareConvergence : public pcl::registration::DefaultConvergenceCriteria<float> {
 public:
  using Base = pcl::registration::DefaultConvergenceCriteria<float>;
  using Base::Base;

  /// PCL's verdict, or converged (CONVERGENCE_CRITERIA_TRANSFORM) when the pose is back within
  /// the thresholds of one of the last kHistory poses of this align() (its start included).
  bool hasConverged() override {
    if (iterations_ <= 1) {  // a new align(): its starting pose is the first one seen
      pose_ = Eigen::Matrix4f::Identity();
      history_[0] = pose_;
      seen_ = 1;
      left_ = false;
    }
    const bool converged = Base::hasConverged();
    pose_ = transformation_ * pose_;  // relative to the align()'s starting pose
    if (region_ != nullptr && *region_ && !(*region_)(Absolute())) {
      left_ = true;  // ends the iterations; MapSurface::Refine reports it as no convergence
      convergence_state_ = CONVERGENCE_CRITERIA_ITERATIONS;
      return true;
    }
    if (converged) return true;
    // The poses two to kHistory steps back (one step back is PCL's own test).
    for (int back = 2; back <= std::min(seen_, kHistory); ++back) {
      if (Near(history_[(seen_ - back) % kHistory], pose_)) {
        convergence_state_ = CONVERGENCE_CRITERIA_TRANSFORM;
        return true;
      }
    }
    history_[seen_ % kHistory] = pose_;
    ++seen_;
    return false;
  }

  /// From the next align() on, which starts at `start` (the absolute pose of its guess): stop
  /// once the absolute pose fails `*region` (null or empty: never; it must outlive the align()).
  /// left_region() then says so.
  void SetRegion(const Eigen::Matrix4f& start,
                 const std::function<bool(const Eigen::Isometry3d&)>* region) {
    start_ = start;
    region_ = region;
  }
  /// Whether the last align() stopped because the pose left the region.
  bool left_region() const { return left_; }

  static constexpr int kHistory = 8;  ///< poses remembered

 private:
  // The pose in the frame the align()'s guess was given in.
  Eigen::Isometry3d Absolute() const {
    Eigen::Isometry3d T;
    T.matrix() = (pose_ * start_).cast<double>();
    return T;
  }

  // Whether rigid poses a and b differ by less than the thresholds PCL applies to one step.
  bool Near(const Eigen::Matrix4f& a, const Eigen::Matrix4f& b) const {
    const Eigen::Matrix3f r = a.topLeftCorner<3, 3>().transpose() * b.topLeftCorner<3, 3>();
    const Eigen::Vector3f t =
        a.topLeftCorner<3, 3>().transpose() * (b.topRightCorner<3, 1>() - a.topRightCorner<3, 1>());
    return 0.5 * (r.trace() - 1.0) >= rotation_threshold_ &&
           t.squaredNorm() <= translation_threshold_;
  }

  std::array<Eigen::Matrix4f, kHistory> history_{};
  Eigen::Matrix4f pose_ = Eigen::Matrix4f::Identity();
  int seen_ = 0;  // poses of this align() so far (history_ holds the last kHistory)
  Eigen::Matrix4f start_ = Eigen::Matrix4f::Identity();
  const std::function<bool(const Eigen::Isometry3d&)>* region_ = nullptr;
  bool left_ = false;
};

}  // namespace mapalign
