#!/usr/bin/env bash
# Install, build and run every test. With CI=true, tests that need ../shared/data fail when it is
# missing instead of skipping.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
ctest --test-dir build --output-on-failure -j 2 --timeout 600
# In CI also the whole suite again under ASan + UBSan (clang, build-asan/; scripts/sanitize.sh) and
# the fuzzers in that build dir: 30 s a target, 5 targets; any sanitizer report or crash fails the
# run. SANITIZE=0 / FUZZ=0 skip them, =1 forces them outside CI.
if [ "${SANITIZE:-${CI:+1}}" = 1 ]; then
  bash scripts/sanitize.sh
fi
if [ "${FUZZ:-${CI:+1}}" = 1 ]; then
  FUZZ_SECONDS=${FUZZ_SECONDS:-30} bash scripts/fuzz.sh
fi
