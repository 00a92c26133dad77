#include "proto/fusion_convert.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace mapalign::wire {

void BoxToProto(const Eigen::AlignedBox3d& box, v1::BoundingBox* out) {
  out->set_min_x(box.min().x());
  out->set_min_y(box.min().y());
  out->set_min_z(box.min().z());
  out->set_max_x(box.max().x());
  out->set_max_y(box.max().y());
  out->set_max_z(box.max().z());
}

absl::StatusOr<Eigen::AlignedBox3d> BoxFromProto(const v1::BoundingBox& b) {
  const Eigen::Vector3d lo(b.min_x(), b.min_y(), b.min_z());
  const Eigen::Vector3d hi(b.max_x(), b.max_y(), b.max_z());
  if (!lo.allFinite() || !hi.allFinite()) {
    return absl::InvalidArgumentError("the bounding box has a non-finite coordinate");
  }
  if ((lo.array() > hi.array()).any()) {
    return absl::InvalidArgumentError(absl::StrCat("the bounding box has min > max: min (", lo.x(),
                                                   ", ", lo.y(), ", ", lo.z(), "), max (", hi.x(),
                                                   ", ", hi.y(), ", ", hi.z(), ")"));
  }
  return Eigen::AlignedBox3d(lo, hi);
}

absl::StatusOr<TraversabilityParams> TraversabilityParamsFromProto(
    const v1::TraversabilityParams& w) {
  TraversabilityParams p;
  auto take = [](double v, double* out) {
    if (v != 0.0) *out = v;  // 0: the default; negative or NaN is left for validation
  };
  take(w.cell_size(), &p.cell_size);
  take(w.max_slope_deg(), &p.max_slope_deg);
  take(w.max_step(), &p.max_step);
  take(w.max_roughness(), &p.max_roughness);
  take(w.robot_height(), &p.robot_height);
  if (absl::Status s = ValidateTraversabilityParams(p); !s.ok()) return s;
  return p;
}

void TraversabilityParamsToProto(const TraversabilityParams& p, v1::TraversabilityParams* out) {
  out->set_cell_size(p.cell_size);
  out->set_max_slope_deg(p.max_slope_deg);
  out->set_max_step(p.max_step);
  out->set_max_roughness(p.max_roughness);
  out->set_robot_height(p.robot_height);
}

void GridToProto(const TraversabilityGrid& g, v1::GetTraversabilityResponse* out) {
  out->set_version(g.version);
  out->set_origin_x(g.origin.x());
  out->set_origin_y(g.origin.y());
  out->set_cell_size(g.cell_size);
  out->set_width(static_cast<std::uint32_t>(g.width));
  out->set_height(static_cast<std::uint32_t>(g.height));
  std::string classes(g.cells.size(), '\0');
  const int n = static_cast<int>(g.cells.size());
  for (auto* field : {out->mutable_ground_height(), out->mutable_slope_deg(), out->mutable_step(),
                      out->mutable_roughness()}) {
    field->Clear();
    field->Reserve(n);
  }
  for (std::size_t i = 0; i < g.cells.size(); ++i) {
    const TraversabilityCell& c = g.cells[i];
    classes[i] = static_cast<char>(c.cls);
    out->add_ground_height(c.ground_height);
    out->add_slope_deg(c.slope_deg);
    out->add_step(c.step);
    out->add_roughness(c.roughness);
  }
  out->set_classes(std::move(classes));
  TraversabilityParamsToProto(g.params, out->mutable_params());
  out->set_traversable(g.Count(CellClass::kTraversable));
  out->set_not_traversable(g.Count(CellClass::kNotTraversable));
  out->set_unknown(g.Count(CellClass::kUnknown));
}

absl::StatusOr<TraversabilityGrid> GridFromProto(const v1::GetTraversabilityResponse& r) {
  TraversabilityGrid g;
  g.version = r.version();
  g.origin = Eigen::Vector2d(r.origin_x(), r.origin_y());
  g.cell_size = r.cell_size();
  g.width = static_cast<int>(r.width());
  g.height = static_cast<int>(r.height());
  const std::size_t n = static_cast<std::size_t>(r.width()) * r.height();
  if (r.classes().size() != n || static_cast<std::size_t>(r.ground_height_size()) != n ||
      static_cast<std::size_t>(r.slope_deg_size()) != n ||
      static_cast<std::size_t>(r.step_size()) != n ||
      static_cast<std::size_t>(r.roughness_size()) != n) {
    return absl::InvalidArgumentError(absl::StrCat("a traversability grid of ", r.width(), " x ",
                                                   r.height(),
                                                   " cells with arrays of other lengths"));
  }
  g.cells.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto cls = static_cast<unsigned char>(r.classes()[i]);
    if (cls > static_cast<unsigned char>(CellClass::kNotTraversable)) {
      return absl::InvalidArgumentError(absl::StrCat("unknown traversability class ", cls));
    }
    TraversabilityCell& c = g.cells[i];
    c.cls = static_cast<CellClass>(cls);
    c.ground_height = r.ground_height(static_cast<int>(i));
    c.slope_deg = r.slope_deg(static_cast<int>(i));
    c.step = r.step(static_cast<int>(i));
    c.roughness = r.roughness(static_cast<int>(i));
  }
  auto params = TraversabilityParamsFromProto(r.params());
  if (params.ok()) g.params = *params;
  return g;
}

}  // namespace mapalign::wire
