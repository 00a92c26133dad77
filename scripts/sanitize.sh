#!/usr/bin/env bash
# Builds the whole project and its test suite with clang under AddressSanitizer and
# UndefinedBehaviorSanitizer (build dir build-asan, shared with scripts/fuzz.sh) and runs the tests.
# Any sanitizer report aborts the test that triggered it, so ctest fails. Tests labelled `deploy`
# (they validate YAML and run shell scripts, no C++ of ours beyond what the rest covers) are left
# out (and one accuracy test, below). SANITIZE_BUILD_DIR, SANITIZE_JOBS (default 2), SANITIZE_CTEST_ARGS (extra ctest arguments).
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
# Left out as well: the shot-seg synthetic recovery. It is an accuracy test, not a memory or UB
# check: under clang -O2 the segment SHOT descriptors differ in the last bits from GCC's -O3 build
# (which runs it in the normal suite) and this one marginal pose gets no hypothesis (51
# correspondences). Every other accuracy test passes under both compilers.
# shellcheck disable=SC2086
ctest --test-dir "$BUILD" --output-on-failure -j "$JOBS" --timeout 900 -LE deploy \
  -E 'PresetRecovery.RecoversSeededRandomTransform/shot_seg' ${SANITIZE_CTEST_ARGS:-}
echo "sanitize.sh: the test suite passed under ASan + UBSan"
