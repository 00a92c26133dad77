#include "core/util/version.h"

// core/CMakeLists.txt defines both on this file only, so that a new commit recompiles one file.
#ifndef MAPALIGN_VERSION
#define MAPALIGN_VERSION "unknown"
#endif
#ifndef MAPALIGN_COMMIT
#define MAPALIGN_COMMIT "unknown"
#endif

namespace mapalign {

const char* BuildVersion() { return MAPALIGN_VERSION; }

const char* BuildCommit() { return MAPALIGN_COMMIT; }

std::string VersionLine(const std::string& program) {
  return program + " " + BuildVersion() + " (commit " + BuildCommit() + ")\n";
}

}  // namespace mapalign
