// Helpers shared by the tests: where the recorded data lives and how a missing folder is reported.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

namespace mapalign::testing {

/// The ../shared/data folder given at configure time.
inline std::string DataDir() { return MAPALIGN_DATA_DIR; }

/// True when CI=true is set in the environment (then missing data is a failure, not a skip).
inline bool InCi() {
  const char* ci = std::getenv("CI");
  return ci != nullptr && std::string(ci) == "true";
}

}  // namespace mapalign::testing

/// Skips the test (or fails it under CI=true) when `path` does not exist.
#define MAPALIGN_REQUIRE_DATA(path)                                                        \
  do {                                                                                     \
    if (!std::filesystem::exists(path)) {                                                  \
      if (::mapalign::testing::InCi()) {                                                   \
        FAIL() << "required data missing under CI: " << (path);                            \
      } else {                                                                             \
        GTEST_SKIP() << "data not found (tests need ../shared/data): " << (path);          \
      }                                                                                    \
    }                                                                                      \
  } while (0)
