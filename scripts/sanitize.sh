#!/usr/bin/env bash
# Builds the whole project and its test suite with clang under AddressSanitizer and
# UndefinedBehaviorSanitizer (build dir build-asan, shared with scripts/fuzz.sh) and runs the tests.
# Any sanitizer report aborts the test that triggered it, so ctest fails. Tests labelled `deploy`
# (they validate YAML and run shell scripts, no C++ of ours beyond what the rest covers) and
# `python` (the Python client against the server: the server paths it drives are the service
# tests') are left out (and one accuracy test, below). Under the sanitizers the end-to-end and pipeline tests use
# smaller inputs (tests/test_util.h, SmallInputs): the same code paths, checked for memory and UB.
# SANITIZE_BUILD_DIR, SANITIZE_JOBS (default 2), SANITIZE_CTEST_ARGS (extra ctest arguments),
# SANITIZE_TEST_BUDGET (summed test seconds, scripts/test_times.py).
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
# ctest runs JOBS tests at once: each gets one OpenMP thread, so the cores are not oversubscribed
# (code that asks for a thread count of its own still gets it).
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
# The build dir registers one CTest test per test executable (MAPALIGN_TEST_PER_EXECUTABLE), so
# that each fixture's map index is built once, not once per case; the per-test timeout is then the
# executable's (MAPALIGN_TEST_TIMEOUT, asan_configure.sh).
# Left out: the shot-seg synthetic recovery. It is an accuracy test, not a memory or UB check:
# under clang -O2 the segment SHOT descriptors differ in the last bits from GCC's -O3 build (which
# runs it in the normal suite) and this one marginal pose gets no hypothesis (51 correspondences).
# Every other accuracy test passes under both compilers.
# Left out too: four of the preset recoveries (fpfh-gr, fpfh-fgr-gr, shot-fgr, shot-fgr-gr). Each
# is a combination of code paths that the other seven run under the sanitizers (ISS, FPFH, SHOT,
# ground removal, FGR, RANSAC, segments); all eleven run in the normal suite.
R=AllPresets/PresetRecovery.RecoversSeededRandomTransform
export GTEST_FILTER=${GTEST_FILTER:--$R/shot_seg:$R/fpfh_gr:$R/fpfh_fgr_gr:$R/shot_fgr:$R/shot_fgr_gr}
# shellcheck disable=SC2086
ctest --test-dir "$BUILD" --output-on-failure -j "$JOBS" -LE 'deploy|python|container' \
  --output-junit "$(cd "$BUILD" && pwd)/ctest-junit.xml" ${SANITIZE_CTEST_ARGS:-}
echo "sanitize.sh: the test suite passed under ASan + UBSan"
python3 scripts/test_times.py "$BUILD/ctest-junit.xml" --suite "ASan + UBSan" \
  --budget "${SANITIZE_TEST_BUDGET:-1500}"
