#include "tools/common/units.h"

#include <string>

#include "absl/strings/str_cat.h"

namespace mapalign::tools {

absl::StatusOr<LoadOptions> LoadOptionsFrom(const Args& a) {
  LoadOptions o;
  const std::string units = a.Get("units").value_or("metres");
  if (units == "feet" || units == "ft") {
    o.las_units = LengthUnit::kFeet;
  } else if (units != "metres" && units != "meters" && units != "m") {
    return absl::InvalidArgumentError(
        absl::StrCat("--units: expected metres or feet, got '", units, "'"));
  }
  return o;
}

}  // namespace mapalign::tools
