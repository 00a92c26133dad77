cmake_minimum_required(VERSION 3.22)
# C is enabled as well: PCL's VTK config needs MPI::MPI_C (see ../shared/TOOLCHAIN.md).
project(mapalign VERSION 0.1.0 LANGUAGES C CXX)

# The commit --version and mapalign_build_info name: git's short HEAD, read at every build
# (cmake/build_commit.cmake); "unknown" without git or outside a checkout (an image built from a
# copy of the sources). -DMAPALIGN_COMMIT=... fixes it instead.
set(MAPALIGN_COMMIT "" CACHE STRING "commit --version names; empty: git's HEAD at build time")
find_package(Git QUIET)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(MAPALIGN_BUILD_TESTS "Build the unit, service and end-to-end tests" ON)
option(MAPALIGN_BUILD_BENCHMARKS "Build the benchmark targets (Google Benchmark)" ON)
option(MAPALIGN_BUILD_SERVICE "Build the gRPC server, client and their tests (proto/, server/, client/)" ON)
option(MAPALIGN_BUILD_FUZZERS "Build the libFuzzer targets in tests/fuzz (clang; scripts/fuzz.sh)" OFF)
option(MAPALIGN_BUILD_PEER_BENCH "Build the peer benchmark against Open3D and PCL (needs libopen3d-dev)" OFF)
set(MAPALIGN_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH "Recorded point clouds for tests")

# The sanitizer build (scripts/asan_configure.sh) compiles with -fsanitize=fuzzer-no-link; this
# keeps libFuzzer's coverage hooks to the sources the fuzz targets exercise
# (tests/fuzz/coverage_allowlist.txt), so the rest of the sanitizer suite does not pay for them.
# The path is relative to the build dir, where Ninja runs the compiler: the command line, and with
# it ccache's key, is then the same in every clone.
option(MAPALIGN_COVERAGE_ALLOWLIST "Limit SanitizerCoverage to the fuzzed sources (clang, Ninja)" OFF)
if(MAPALIGN_COVERAGE_ALLOWLIST)
  file(RELATIVE_PATH _allowlist ${CMAKE_BINARY_DIR}
       ${PROJECT_SOURCE_DIR}/tests/fuzz/coverage_allowlist.txt)
  # The file's hash in the command line: neither Ninja nor ccache sees the list as an input, so an
  # edit must change the command to rebuild what it affects.
  file(MD5 ${PROJECT_SOURCE_DIR}/tests/fuzz/coverage_allowlist.txt _allowlist_md5)
  add_compile_options(-fsanitize-coverage-allowlist=${_allowlist}
                      -DMAPALIGN_COVERAGE_ALLOWLIST_MD5=${_allowlist_md5})
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

# lld links the PCL/VTK/gRPC-heavy executables faster than GNU ld (scripts/install-deps.sh installs
# it); without it the default linker is used.
option(MAPALIGN_USE_LLD "Link with lld when the compiler accepts -fuse-ld=lld" ON)
if(MAPALIGN_USE_LLD)
  include(CheckLinkerFlag)
  check_linker_flag(CXX -fuse-ld=lld MAPALIGN_HAVE_LLD)
  if(MAPALIGN_HAVE_LLD)
    add_link_options(-fuse-ld=lld)
  endif()
endif()

list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
include(MapalignTargets)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(PCL 1.13 REQUIRED COMPONENTS common io features keypoints registration segmentation
             filters sample_consensus search kdtree)
find_package(absl CONFIG REQUIRED)
find_package(OpenMP REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
find_package(octomap REQUIRED)  # OCTOMAP_LIBRARIES, OCTOMAP_INCLUDE_DIRS (core/fusion)
find_package(PNG REQUIRED)      # PNG::PNG (core/fusion renders)
if(MAPALIGN_BUILD_SERVICE)
  find_package(Protobuf REQUIRED)
  find_package(gRPC CONFIG REQUIRED)
  find_package(prometheus-cpp CONFIG REQUIRED)
  find_package(spdlog REQUIRED)
  find_package(CLI11 2 CONFIG REQUIRED)  # command-line parsing of the server and the client tools
  find_package(OpenSSL REQUIRED)  # TLS file checks, SHA-256 and CRYPTO_memcmp for tokens
endif()

add_subdirectory(core)
add_subdirectory(tools)
if(MAPALIGN_BUILD_SERVICE)
  add_subdirectory(net)
  add_subdirectory(proto)
  add_subdirectory(server)
  add_subdirectory(client)
endif()
if(MAPALIGN_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
  if(MAPALIGN_BUILD_SERVICE)
    add_subdirectory(tests/link)
  endif()
endif()
if(MAPALIGN_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
if(MAPALIGN_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
