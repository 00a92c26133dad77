#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz) with clang, ASan and UBSan in build-asan (shared with
# scripts/sanitize.sh) and
# runs each from its seed corpus (tests/fuzz/corpus/<target>) for a bounded time. Fails on any
# crash, sanitizer report, leak, timeout or out-of-memory; the input that did it is kept in
# $BUILD/artifacts/ (reproduce: $BUILD/tests/fuzz/<target> <artifact>).
#   FUZZ_SECONDS (default 30) per target, FUZZ_TARGETS (default all), FUZZ_BUILD_DIR, FUZZ_JOBS
#   (build jobs), FUZZ_PARALLEL (targets run at once, default the core count).
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_EACH=${FUZZ_SECONDS:-30}
BUILD=${FUZZ_BUILD_DIR:-build-asan}
JOBS=${FUZZ_JOBS:-1}
TARGETS=(${FUZZ_TARGETS:-fuzz_las fuzz_pcd fuzz_ply fuzz_chunks fuzz_config})
source scripts/asan_configure.sh
asan_configure "$BUILD"
nice cmake --build "$BUILD" -j "$JOBS" --target "${TARGETS[@]}"

mkdir -p "$BUILD/artifacts"
export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
# Each libFuzzer process is single-threaded: FUZZ_PARALLEL of them (default: the core count) run at
# once, each for its full time.
PARALLEL=${FUZZ_PARALLEL:-$(nproc)}
run_one() {
  local t=$1
  # The working corpus grows in the build dir; the committed seeds stay as they are.
  local work="$BUILD/corpus/$t"
  mkdir -p "$work"
  local rc=0
  # A fixed seed (FUZZ_SEED, default 1; 0: random) makes a CI run repeatable for a given speed.
  "$BUILD/tests/fuzz/$t" -seed="${FUZZ_SEED:-1}" -max_total_time="$SECONDS_EACH" -timeout=10 \
    -rss_limit_mb=2048 -max_len=65536 -print_final_stats=1 -artifact_prefix="$BUILD/artifacts/$t-" \
    "$work" "tests/fuzz/corpus/$t" > "$BUILD/$t.log" 2>&1 || rc=$?
  echo "$rc" > "$BUILD/$t.rc"
}
running=0
for t in "${TARGETS[@]}"; do
  if [ "$running" -ge "$PARALLEL" ]; then
    wait -n || true
    running=$((running - 1))
  fi
  echo "== $t: ${SECONDS_EACH}s"
  rm -f "$BUILD/$t.rc"
  run_one "$t" &
  running=$((running + 1))
done
wait || true
failed=()
for t in "${TARGETS[@]}"; do
  if [ "$(cat "$BUILD/$t.rc" 2> /dev/null)" != 0 ]; then
    echo "== $t failed:"
    tail -n 60 "$BUILD/$t.log"
    failed+=("$t")
  else
    echo "== $t: $(grep -E "^stat::(number_of_executed_units|new_units_added)" "$BUILD/$t.log" |
      tr '\n' ' ')"
  fi
done
if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzz.sh: FAILED: ${failed[*]} (inputs in $BUILD/artifacts/)"
  exit 1
fi
echo "fuzz.sh: all ${#TARGETS[@]} targets ran ${SECONDS_EACH}s each without a finding"
