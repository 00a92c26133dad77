# libFuzzer targets (clang only; configure with -DMAPALIGN_BUILD_FUZZERS=ON, see scripts/fuzz.sh).
# The sanitizer flags come from CMAKE_CXX_FLAGS so that the libraries under test are instrumented
# too; the targets add the fuzzer's main at link time.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "MAPALIGN_BUILD_FUZZERS needs clang (CC=clang CXX=clang++)")
endif()

function(mapalign_fuzzer name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${name}.cc ${ARG_SOURCES})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  mapalign_set_warnings(${name})
endfunction()

mapalign_fuzzer(fuzz_las DEPS mapalign::cloud)
mapalign_fuzzer(fuzz_pcd DEPS mapalign::cloud)
mapalign_fuzzer(fuzz_ply DEPS mapalign::cloud)
if(MAPALIGN_BUILD_SERVICE)
  # The conversion module and the parsers are compiled in directly: linking their libraries would
  # pull the whole pipeline into the sanitizer build for code these targets never reach. The
  # estimation library gives the conversion its estimator names (ParseEstimatorKind); the wire
  # library (no pipeline in it) the point decoding and statuses.
  mapalign_fuzzer(fuzz_chunks SOURCES ${PROJECT_SOURCE_DIR}/proto/convert.cc
                  DEPS mapalign::proto mapalign::wire mapalign::cloud mapalign::estimation
                       absl::strings absl::status absl::statusor)
  mapalign_fuzzer(fuzz_config
                  SOURCES ${PROJECT_SOURCE_DIR}/server/options.cc ${PROJECT_SOURCE_DIR}/server/auth.cc
                          ${PROJECT_SOURCE_DIR}/proto/errors.cc
                  DEPS mapalign::proto gRPC::grpc++ absl::strings absl::status absl::statusor OpenSSL::Crypto
                       CLI11::CLI11 mapalign::cli mapalign::cloud mapalign::util)
endif()
