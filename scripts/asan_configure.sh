# Sourced by scripts/sanitize.sh and scripts/fuzz.sh: configures one clang build dir with ASan,
# UBSan and libFuzzer's coverage instrumentation, holding the tests and the fuzz targets, so the
# sanitized core is compiled once for both.
# ccache: paths relative to the checkout and no working directory in the hash, so that another
# clone of the same tree (CI) reuses the objects; debug information then names files relative to
# the build dir.
export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$PWD}"
export CCACHE_NOHASHDIR="${CCACHE_NOHASHDIR:-1}"
# The coverage allowlist is an input of every compile that ccache does not see: hash its content.
export CCACHE_EXTRAFILES="$PWD/tests/fuzz/coverage_allowlist.txt"
asan_configure() {
  local build=$1
  command -v clang++ > /dev/null || { echo "clang++ not found (scripts/install-deps.sh)"; exit 1; }
  # Line tables only: what the sanitizers' stack traces need, and faster to compile and link than
  # -g. MAPALIGN_COVERAGE_ALLOWLIST keeps the coverage hooks to the fuzzed sources (CMakeLists.txt).
  local flags="-fsanitize=address,undefined -fno-sanitize-recover=all -fsanitize=fuzzer-no-link"
  flags+=" -fno-omit-frame-pointer -gline-tables-only"
  mkdir -p "$build"
  CC=clang CXX=clang++ cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DMAPALIGN_BUILD_FUZZERS=ON -DMAPALIGN_BUILD_TESTS=ON -DMAPALIGN_BUILD_BENCHMARKS=OFF \
    -DMAPALIGN_COVERAGE_ALLOWLIST=ON -DMAPALIGN_TEST_PER_EXECUTABLE=ON -DMAPALIGN_TEST_TIMEOUT=1200 \
    -DCMAKE_C_FLAGS="$flags" -DCMAKE_CXX_FLAGS="$flags" \
    -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O2 -DNDEBUG" -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O2 -DNDEBUG" > "$build/configure.log" 2>&1 ||
    { cat "$build/configure.log"; exit 1; }
}
