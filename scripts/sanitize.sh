#!/usr/bin/env bash
# Builds the whole project and its test suite with clang under AddressSanitizer and
# UndefinedBehaviorSanitizer (build dir build-asan, shared with scripts/fuzz.sh) and runs the tests.
# Any sanitizer report aborts the test that triggered it, so ctest fails. Tests labelled `deploy`
# (they validate YAML and run shell scripts, no C++ of ours beyond what the rest covers) are left
# out. SANITIZE_BUILD_DIR, SANITIZE_JOBS (default 2), SANITIZE_CTEST_ARGS (extra ctest arguments).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${SANITIZE_BUILD_DIR:-build-asan}
JOBS=${SANITIZE_JOBS:-2}
source scripts/asan_configure.sh
asan_configure "$BUILD"
nice cmake --build "$BUILD" -j "$JOBS"
export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/tests/lsan.supp:print_suppressions=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
# shellcheck disable=SC2086
ctest --test-dir "$BUILD" --output-on-failure -j "$JOBS" --timeout 900 -LE deploy \
  ${SANITIZE_CTEST_ARGS:-}
echo "sanitize.sh: the test suite passed under ASan + UBSan"
