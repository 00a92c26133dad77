// Where the tests find the recorded data and the binaries they run, and the commit those binaries
// name. The values live in one source that CMake generates in the build dir (tests/CMakeLists.txt),
// not in each test's compile line: the test objects are then the same in every checkout, so ccache
// reuses them in a new clone.
#pragma once

namespace mapalign::test_paths {
extern const char* const kDataDir;     ///< ../shared/data of the checkout (MAPALIGN_DATA_DIR)
extern const char* const kSourceDir;   ///< the checkout (files the tests compare with)
extern const char* const kToolPath;    ///< the `mapalign` tool
extern const char* const kServerPath;  ///< `mapalign-server` ("" without the service build)
extern const char* const kClientPath;  ///< `mapalign-client` ("" without the service build)
extern const char* const kLoadPath;    ///< `mapalign-load` ("" without the service build)
}  // namespace mapalign::test_paths

#define MAPALIGN_DATA_DIR ::mapalign::test_paths::kDataDir
#define MAPALIGN_TOOL_PATH ::mapalign::test_paths::kToolPath
#define MAPALIGN_SERVER_PATH ::mapalign::test_paths::kServerPath
#define MAPALIGN_CLIENT_PATH ::mapalign::test_paths::kClientPath
#define MAPALIGN_LOAD_PATH ::mapalign::test_paths::kLoadPath
