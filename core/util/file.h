// Files that are whole or absent: what a crash, a power cut or a concurrent reader may see.
#pragma once

#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace mapalign {

/// Replaces `path` with `bytes` atomically: a temporary file beside it (`path`.tmp.<pid>), written,
/// fsync'ed and renamed over `path`, then the directory fsync'ed, so a reader (or a crash) sees
/// the old file or the new one, never part of one. Errors: INTERNAL (with errno's text) when any
/// step fails; the temporary file is removed.
absl::Status WriteFileAtomically(const std::string& path, std::string_view bytes);

/// Removes the temporary files that a killed WriteFileAtomically left in `dir` (not in its
/// subfolders): `NAME.tmp.PID` whose PID is this process's (not writing yet: call it before any
/// write) or that of no running process on this host (a folder that writers on several hosts
/// share is not supported). A temporary of a live writer is kept. Returns how many were removed;
/// a missing `dir` has none. Errors: INTERNAL when `dir` cannot be listed.
absl::StatusOr<int> RemoveStaleTemporaries(const std::string& dir);

}  // namespace mapalign
