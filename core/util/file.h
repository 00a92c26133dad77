// Files that are whole or absent: what a crash, a power cut or a concurrent reader may see.
#pragma once

#include <string>
#include <string_view>

#include "absl/status/status.h"

namespace mapalign {

/// Replaces `path` with `bytes` atomically: a temporary file beside it (`path`.tmp.<pid>), written,
/// fsync'ed and renamed over `path`, then the directory fsync'ed, so a reader (or a crash) sees
/// the old file or the new one, never part of one. Errors: INTERNAL (with errno's text) when any
/// step fails; the temporary file is removed.
absl::Status WriteFileAtomically(const std::string& path, std::string_view bytes);

}  // namespace mapalign
