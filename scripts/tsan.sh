#!/usr/bin/env bash
# Builds the gRPC server, the client tool, the load generator and the service, client and load
# tests (tests/service_*_test.cc, tests/e2e_*_test.cc) with clang 14 under ThreadSanitizer in
# build-tsan/, and runs those tests. Run on demand (it is not part of scripts/test.sh or CI: the
# build and the run cost more than CI's time budget leaves). Findings: docs/reliability.md,
# "ThreadSanitizer (scripts/tsan.sh)".
# - Any report fails the process that made it (halt_on_error=1, exit code 66), so ctest fails; the
#   e2e tests' server, client and load-generator child processes are TSan builds too, and every
#   report of every process is also written under $BUILD/tsan-logs/ (log_path), which this script
#   prints and counts at the end: a report in a child whose exit status a test does not check still
#   fails the run.
# - OpenMP: neither GCC's libgomp (PCL's) nor clang's libomp (ours, under clang) is built with TSan,
#   so TSan cannot see the synchronisation of their fork, barriers and reductions and reports the
#   accesses of parallel-region bodies as races that are not there. The run is single-threaded in
#   OpenMP (OMP_NUM_THREADS=1); the threads this run checks are ours (worker pool, map loader,
#   fused-map saver, stream watchdog, the clients' and the tests'). LLVM's Archer (libarcher.so,
#   OMP_TOOL_LIBRARIES), which would tell TSan about libomp's synchronisation, is not loaded (the
#   one thread per region needs none).
# - The third-party libraries (gRPC, abseil, OpenSSL, protobuf, PCL, libstdc++) are Debian's, not
#   built with TSan: ignore_noninstrumented_modules=1 keeps the interceptors they call from
#   reporting races between their own threads, and tests/tsan.supp drops the reports of gRPC's
#   callback ordering, which TSan cannot see (each rule with its reason). What that leaves
#   unchecked: docs/reliability.md, "ThreadSanitizer (scripts/tsan.sh)".
# - Under TSan the end-to-end and service tests use smaller inputs (tests/test_util.h, SmallInputs).
# TSAN_BUILD_DIR (default build-tsan), TSAN_JOBS (default 2), TSAN_CTEST_ARGS (extra ctest
# arguments, e.g. "-E e2e_crash_test"), TSAN_TEST_BUDGET (summed test seconds,
# scripts/test_times.py).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${TSAN_BUILD_DIR:-build-tsan}
JOBS=${TSAN_JOBS:-2}
command -v clang++ > /dev/null || { echo "clang++ not found (scripts/install-deps.sh)"; exit 1; }
# ccache as in scripts/asan_configure.sh: paths relative to the checkout, no working directory in
# the hash, so that another clone of the tree reuses the objects.
export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$PWD}"
export CCACHE_NOHASHDIR="${CCACHE_NOHASHDIR:-1}"
# Line tables only: what TSan's stack traces need (file:line), faster to compile and link than -g.
flags="-fsanitize=thread -fno-omit-frame-pointer -gline-tables-only"
mkdir -p "$BUILD"
CC=clang CXX=clang++ cmake -S . -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DMAPALIGN_BUILD_SERVICE=ON -DMAPALIGN_BUILD_TESTS=ON -DMAPALIGN_BUILD_BENCHMARKS=OFF \
  -DMAPALIGN_BUILD_FUZZERS=OFF -DMAPALIGN_COVERAGE_ALLOWLIST=OFF \
  -DMAPALIGN_TEST_PER_EXECUTABLE=ON -DMAPALIGN_TEST_TIMEOUT=1800 \
  -DCMAKE_C_FLAGS="$flags" -DCMAKE_CXX_FLAGS="$flags" \
  -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O2 -DNDEBUG" -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O2 -DNDEBUG" \
  > "$BUILD/configure.log" 2>&1 || { cat "$BUILD/configure.log"; exit 1; }
# Only what the selected tests run: the three service binaries, the offline tool (the e2e tests
# compare with it and make their sites with it) and the service/e2e test executables.
TESTS=(service_api_test service_convert_test service_fusion_test service_grpc_test
       service_hostile_test service_replica_test
       e2e_server_test e2e_crash_test e2e_load_test e2e_security_test)
nice cmake --build "$BUILD" -j "$JOBS" --target mapalign mapalign-server mapalign-client \
  mapalign-load "${TESTS[@]}"
echo "tsan.sh: build done at ${SECONDS} s"
LOGS="$(cd "$BUILD" && pwd)/tsan-logs"
rm -rf "$LOGS" && mkdir -p "$LOGS"
# halt_on_error: the first report ends the process (exit code 66). second_deadlock_stack: a
# lock-order report shows where both locks were taken. TSAN_OPTIONS from the environment replaces
# these four (e.g. halt_on_error=0 to collect every report of a run); the rest is always added.
# log_path: every process's reports, the e2e tests' children included, in $LOGS/tsan.<pid>.
TSAN_OPTIONS=${TSAN_OPTIONS:-halt_on_error=1:exitcode=66:second_deadlock_stack=1:history_size=4}
TSAN_OPTIONS+=":ignore_noninstrumented_modules=1:suppressions=$PWD/tests/tsan.supp"
TSAN_OPTIONS+=":log_path=$LOGS/tsan"
export TSAN_OPTIONS
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
# The ctest selection: the executables built above (one CTest test each).
regex="^($(IFS='|'; echo "${TESTS[*]}"))\$"
rc=0
# shellcheck disable=SC2086
ctest --test-dir "$BUILD" --output-on-failure -j "$JOBS" -R "$regex" \
  --output-junit "$(cd "$BUILD" && pwd)/ctest-junit.xml" ${TSAN_CTEST_ARGS:-} || rc=$?
echo "tsan.sh: tests done at ${SECONDS} s"
# Any file there is a finding: a report (WARNING), a crash under TSan (ERROR) or a TSan error.
reports=0 files=0
for f in "$LOGS"/tsan.*; do
  [ -e "$f" ] || continue
  echo "== TSan report file $f"
  cat "$f"
  files=$((files + 1))
  reports=$((reports + $(grep -c '^WARNING: ThreadSanitizer' "$f" || true)))
done
python3 scripts/test_times.py "$BUILD/ctest-junit.xml" --suite "TSan" \
  --budget "${TSAN_TEST_BUDGET:-3000}" || true
if [ "$rc" -ne 0 ] || [ "$files" -ne 0 ]; then
  echo "tsan.sh: FAILED (ctest exit $rc; $reports ThreadSanitizer reports in $files files in $LOGS)"
  exit 1
fi
echo "tsan.sh: the service, client and load tests passed under ThreadSanitizer"
