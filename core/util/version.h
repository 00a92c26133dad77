// The build's version and git commit, for --version and mapalign_build_info.
#pragma once

#include <string>

namespace mapalign {

/// The project version (CMake's PROJECT_VERSION), e.g. "0.1.0".
const char* BuildVersion();
/// The git commit of the build (`git rev-parse --short=12 HEAD` when it was built, or
/// -DMAPALIGN_COMMIT=...), "unknown" outside a checkout.
const char* BuildCommit();
/// "<program> <version> (commit <commit>)\n": what every binary prints for --version.
std::string VersionLine(const std::string& program);

}  // namespace mapalign
