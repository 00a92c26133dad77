#!/usr/bin/env bash
# Install, build and run every test. With CI=true, tests that need ../shared/data fail when it is
# missing instead of skipping.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
ctest --test-dir build --output-on-failure -j 2 --timeout 600
# In CI also the fuzzers (clang, ASan + UBSan, separate build dir): 30 s a target, 5 targets, ~2.5
# min of fuzzing after their build; any crash fails the run. FUZZ=0 skips them, FUZZ=1 forces them.
if [ "${FUZZ:-${CI:+1}}" = 1 ]; then
  FUZZ_SECONDS=${FUZZ_SECONDS:-30} bash scripts/fuzz.sh
fi
