// A run manifest's map and scans loaded as the evaluation takes them (core/eval/protocol.h).
#pragma once

#include <filesystem>

#include "absl/status/statusor.h"
#include "core/eval/protocol.h"
#include "tools/common/run_manifest.h"

namespace mapalign::tools {

/// The run `manifest` (in folder `base`) describes: its map and its first `max_scans` scans (0:
/// all). Errors: those of LoadCloud; INVALID_ARGUMENT for a map or scan far from its origin
/// (simulate never writes one).
absl::StatusOr<EvalRun> LoadEvalRun(const RunManifest& manifest, const std::filesystem::path& base,
                                    int max_scans);

}  // namespace mapalign::tools
