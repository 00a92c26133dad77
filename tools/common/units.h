// The --units flag of the tools that read map files.
#pragma once

#include "absl/status/statusor.h"
#include "core/cloud/io.h"
#include "tools/common/args.h"

namespace mapalign::tools {

/// The file-reading options --units asks for: .las files in metres (the default; also meters, m)
/// or feet (ft). INVALID_ARGUMENT for another unit.
absl::StatusOr<LoadOptions> LoadOptionsFrom(const Args& a);

}  // namespace mapalign::tools
