#include "tools/common/version.h"

// tools/CMakeLists.txt defines both on this file only, so that a new commit recompiles one file.
#ifndef MAPALIGN_VERSION
#define MAPALIGN_VERSION "unknown"
#endif
#ifndef MAPALIGN_COMMIT
#define MAPALIGN_COMMIT "unknown"
#endif

namespace mapalign::tools {

std::string VersionLine(const std::string& program) {
  return program + " " + MAPALIGN_VERSION + " (commit " + MAPALIGN_COMMIT + ")\n";
}

}  // namespace mapalign::tools
