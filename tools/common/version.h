// What the command-line tools print for --version.
#pragma once

#include <string>

namespace mapalign::tools {

/// "<program> <project version> (commit <commit>)\n": the git commit the build was configured
/// from (`git rev-parse --short=12 HEAD`), or "unknown"; the form mapalign-server prints.
std::string VersionLine(const std::string& program);

}  // namespace mapalign::tools
