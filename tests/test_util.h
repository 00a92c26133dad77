// Helpers shared by the tests: where the recorded data lives and how a missing folder is reported.
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "tests/test_paths.h"

namespace mapalign::testing {

/// The ../shared/data folder given at configure time.
inline std::string DataDir() { return MAPALIGN_DATA_DIR; }

/// True when CI=true is set in the environment (then missing data is a failure, not a skip).
inline bool InCi() {
  const char* ci = std::getenv("CI");
  return ci != nullptr && std::string(ci) == "true";
}

/// True in a build with AddressSanitizer (scripts/sanitize.sh) or ThreadSanitizer
/// (scripts/tsan.sh), or when MAPALIGN_TEST_SMALL=1 is set (to try the small inputs in a normal
/// build). The end-to-end and pipeline tests then run on smaller sites: the sanitizer suites are
/// there to check memory, UB and races on the same code paths, and at full size those tests run
/// 10-20x slower than in the normal suite, which checks accuracy.
inline bool SmallInputs() {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  return true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
  return true;
#endif
#endif
  const char* small = std::getenv("MAPALIGN_TEST_SMALL");
  return small != nullptr && std::string(small) == "1";
}

}  // namespace mapalign::testing

/// Skips the test (or fails it under CI=true) when `path` does not exist.
#define MAPALIGN_REQUIRE_DATA(path)                                               \
  do {                                                                            \
    if (!std::filesystem::exists(path)) {                                         \
      if (::mapalign::testing::InCi()) {                                          \
        FAIL() << "required data missing under CI: " << (path);                   \
      } else {                                                                    \
        GTEST_SKIP() << "data not found (tests need ../shared/data): " << (path); \
      }                                                                           \
    }                                                                             \
  } while (0)
