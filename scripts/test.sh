#!/usr/bin/env bash
# Install, build and run every test. With CI=true, tests that need ../shared/data fail when it is
# missing instead of skipping.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
phase() { echo "test.sh: $1 done at $((SECONDS - start)) s"; }
bash scripts/install-deps.sh
phase install
# Every tracked C++ file against the committed .clang-format (scripts/format.sh fix rewrites them).
bash scripts/format.sh check
# No function of the product over 80 lines without a "// Stays whole: REASON" comment.
python3 scripts/long_functions.py check > /dev/null
# Every rendered table of README.md and docs/ against its committed raw results (no benchmark is
# re-run; scripts/figures.sh list names them); --strict: a table that is neither rendered nor a
# marked reference table (which may quote no measurement) fails too.
figures=$(bash scripts/figures.sh check --strict) || { echo "$figures"; exit 1; }
echo "$figures" | tail -n 1
bash scripts/build.sh
phase build
# buf (npm @bufbuild/buf, pinned) for buf_lint_test, into a cache dir outside the tree unless it is
# on PATH already; without it that test fails under CI.
export BUF_CACHE_DIR=${BUF_CACHE_DIR:-$HOME/.cache/mapalign/buf}
if ! command -v buf > /dev/null 2>&1 && [ ! -x "$BUF_CACHE_DIR/node_modules/.bin/buf" ] &&
  command -v npm > /dev/null 2>&1; then
  npm install --prefix "$BUF_CACHE_DIR" --no-audit --no-fund --loglevel=error @bufbuild/buf@1.76.0 ||
    echo "test.sh: npm could not install buf"
fi
# Two tests at a time, one OpenMP thread each (code that asks for a thread count still gets it):
# otherwise every test opens a team on both cores and the two cores run four threads.
# The label `container` (the compose demo in podman containers) runs after the suite, alone.
OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} ctest --test-dir build --output-on-failure -j 2 \
  -LE container --output-junit "$PWD/build/ctest-junit.xml"
phase tests
# The 10 slowest tests, and the suite's summed test time against its budget (README, Tests).
python3 scripts/test_times.py build/ctest-junit.xml --suite "Release" \
  --budget "${TEST_BUDGET:-700}"
# The compose demo in containers (tests/container_demo_test.sh, podman; minutes, both cores): in
# CI always, elsewhere with CONTAINER=1 (outside CI it skips when podman is missing).
if [ "${CONTAINER:-${CI:+1}}" = 1 ]; then
  ctest --test-dir build --output-on-failure -L container
  phase containers
fi
# In CI also the whole suite again under ASan + UBSan (clang, build-asan/; scripts/sanitize.sh) and
# the fuzzers in that build dir: 30 s a target, 5 targets; any sanitizer report or crash fails the
# run. SANITIZE=0 / FUZZ=0 skip them, =1 forces them outside CI.
if [ "${SANITIZE:-${CI:+1}}" = 1 ]; then
  bash scripts/sanitize.sh
  phase sanitizers
fi
if [ "${FUZZ:-${CI:+1}}" = 1 ]; then
  FUZZ_SECONDS=${FUZZ_SECONDS:-30} bash scripts/fuzz.sh
  phase fuzzers
fi
