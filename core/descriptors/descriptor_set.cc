#include "core/descriptors/descriptor_set.h"

#include <cmath>
#include <string>

#include "absl/strings/str_cat.h"

namespace mapalign {

std::string_view DescriptorKindName(DescriptorKind kind) {
  switch (kind) {
    case DescriptorKind::kFpfh:
      return "fpfh";
    case DescriptorKind::kShot:
      return "shot";
    case DescriptorKind::kEsf:
      return "esf";
  }
  return "unknown";
}

absl::StatusOr<DescriptorKind> ParseDescriptorKind(std::string_view name) {
  if (name == "fpfh") return DescriptorKind::kFpfh;
  if (name == "shot") return DescriptorKind::kShot;
  if (name == "esf") return DescriptorKind::kEsf;
  return absl::InvalidArgumentError(absl::StrCat("unknown descriptor '", std::string(name), "'"));
}

int DescriptorDim(DescriptorKind kind) {
  switch (kind) {
    case DescriptorKind::kFpfh:
      return 33;
    case DescriptorKind::kShot:
      return 352;
    case DescriptorKind::kEsf:
      return 640;
  }
  return 0;
}

void AppendIfFinite(DescriptorSet& set, const float* values, const Eigen::Vector3f& position,
                    int anchor) {
  double norm = 0.0;
  for (int j = 0; j < set.dim; ++j) {
    if (!std::isfinite(values[j])) return;
    norm += static_cast<double>(values[j]) * values[j];
  }
  // An all-zero histogram (no neighbours) would match every other empty one: not evidence.
  if (norm <= 0.0) return;
  set.data.insert(set.data.end(), values, values + set.dim);
  set.positions.push_back(position);
  set.anchors.push_back(anchor);
}

}  // namespace mapalign
