#include "core/util/version.h"

// core/CMakeLists.txt defines the version on this file only and generates the commit's header at
// every build (cmake/build_commit.cmake), so that a new commit recompiles this file alone.
#include "build_commit.h"

#ifndef MAPALIGN_VERSION
#define MAPALIGN_VERSION "unknown"
#endif

namespace mapalign {

const char* BuildVersion() { return MAPALIGN_VERSION; }

const char* BuildCommit() { return MAPALIGN_COMMIT; }

std::string VersionLine(const std::string& program) {
  return program + " " + BuildVersion() + " (commit " + BuildCommit() + ")\n";
}

}  // namespace mapalign
