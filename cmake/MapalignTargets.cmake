# One place that sets warnings and common properties per target (warnings as errors on our code only).
function(mapalign_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Werror
                         -Wno-deprecated-declarations
                         # GCC 12 false positives inside Eigen at -O3 (clang, for the fuzzers, has
                         # no -Wstringop-overflow).
                         $<$<CXX_COMPILER_ID:GNU>:-Wno-array-bounds -Wno-stringop-overflow>)
endfunction()

# mapalign_library(NAME name SOURCES ... PUBLIC_DEPS ... PRIVATE_DEPS ...)
# Creates mapalign_<name> with alias mapalign::<name>, includes rooted at the repo.
function(mapalign_library)
  cmake_parse_arguments(ARG "" "NAME" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(mapalign_${ARG_NAME} ${ARG_SOURCES})
  add_library(mapalign::${ARG_NAME} ALIAS mapalign_${ARG_NAME})
  target_include_directories(mapalign_${ARG_NAME} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(mapalign_${ARG_NAME} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  mapalign_set_warnings(mapalign_${ARG_NAME})
endfunction()
