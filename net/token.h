// Bearer tokens of the robot side: read from a file, so that the token stays out of `ps` and shell
// history (library mapalign::net, shared by the client library and the command-line tools).
#pragma once

#include <string>

#include "absl/status/statusor.h"

namespace mapalign::net {

/// The bearer token in the file at `path`: its first line, trailing whitespace removed. Errors:
/// INVALID_ARGUMENT naming the file when it cannot be read or has no line.
absl::StatusOr<std::string> ReadTokenFile(const std::string& path);

}  // namespace mapalign::net
