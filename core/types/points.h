// A read-only view of xyz points in any array-of-structs layout (a PCL cloud, a
// std::vector<Eigen::Vector3f>, a ROS PointCloud2 buffer), so that the wire encoder and the
// robot-side client need no point-cloud library.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <type_traits>
#include <utility>
#include <vector>

namespace mapalign {

/// `size` points whose x, y, z are consecutive floats, `stride` floats apart (3: packed xyz; 4:
/// PCL's padded PointXYZ). The viewed memory must outlive the view.
class PointsView {
 public:
  PointsView() = default;
  /// `size` points from `xyz`, `stride` floats apart.
  PointsView(const float* xyz, std::size_t size, std::size_t stride)
      : xyz_(xyz), size_(size), stride_(stride) {}
  /// Packed points.
  PointsView(const std::vector<Eigen::Vector3f>& points)  // NOLINT: implicit by design
      : PointsView(points.empty() ? nullptr : points.front().data(), points.size(), 3) {}
  /// Any cloud with a `points` vector of structs whose first three floats are x, y, z (PCL's
  /// pcl::PointCloud<pcl::PointXYZ> and the other XYZ point types), without naming its library.
  template <
      typename CloudLike,
      typename Point = std::decay_t<decltype(*std::declval<const CloudLike&>().points.data())>,
      typename = std::enable_if_t<std::is_same_v<decltype(Point::x), float>>>
  PointsView(const CloudLike& cloud)  // NOLINT: implicit by design
      : PointsView(cloud.points.empty() ? nullptr : &cloud.points.front().x, cloud.points.size(),
                   sizeof(Point) / sizeof(float)) {
    static_assert(sizeof(Point) % sizeof(float) == 0, "a point is a whole number of floats");
  }

  /// Point i; i < size().
  Eigen::Vector3f operator[](std::size_t i) const {
    const float* p = xyz_ + i * stride_;
    return {p[0], p[1], p[2]};
  }
  std::size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }

 private:
  const float* xyz_ = nullptr;
  std::size_t size_ = 0;
  std::size_t stride_ = 3;
};

}  // namespace mapalign
