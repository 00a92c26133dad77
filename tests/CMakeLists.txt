include(GoogleTest)
# How the GoogleTest executables become CTest tests. By default one CTest test per test case, each
# in its own process, so a failure names its case. MAPALIGN_TEST_PER_EXECUTABLE (the sanitizer
# build, scripts/asan_configure.sh) runs each executable once instead: a fixture's SetUpTestSuite
# (a map index, a synthetic site) is then built once per executable, not once per case, which is
# most of the sanitizer suite's time. MAPALIGN_TEST_TIMEOUT is the per-test timeout in seconds (a
# property, so it wins over ctest --timeout).
option(MAPALIGN_TEST_PER_EXECUTABLE "One CTest test per test executable instead of per case" OFF)
set(MAPALIGN_TEST_TIMEOUT 300 CACHE STRING "Timeout of one CTest test, seconds")
function(mapalign_add_gtest name)
  if(MAPALIGN_TEST_PER_EXECUTABLE)
    add_test(NAME ${name} COMMAND ${name})
    set_tests_properties(${name} PROPERTIES TIMEOUT ${MAPALIGN_TEST_TIMEOUT})
    # The longest executables start first (a fresh build dir has no ctest cost data yet), so that
    # `ctest -j 2` does not end on one of them alone.
    if(name MATCHES "^(pipeline|gravity_prior|service_api|e2e_server|e2e_crash|e2e_load|service_fusion)_test$")
      set_tests_properties(${name} PROPERTIES COST 1000)
    endif()
  else()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT ${MAPALIGN_TEST_TIMEOUT})
  endif()
endfunction()
# Every tests/*_test.cc is one executable linked with all of core; data paths come by definition.
file(GLOB MAPALIGN_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
# service_*_test.cc and e2e_*_test.cc need the gRPC libraries: built by the block at the end.
list(FILTER MAPALIGN_TEST_SOURCES EXCLUDE REGEX "/(service|e2e)_[^/]*_test\\.cc$")
foreach(src ${MAPALIGN_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE mapalign::core GTest::gtest GTest::gtest_main
                        nlohmann_json::nlohmann_json)
  target_compile_definitions(${name} PRIVATE MAPALIGN_DATA_DIR="${MAPALIGN_DATA_DIR}"
                             MAPALIGN_TOOL_PATH="$<TARGET_FILE:mapalign>")
  mapalign_set_warnings(${name})
  mapalign_add_gtest(${name})
endforeach()
# features_test compares core's FPFH with PCL's FPFHEstimationOMP directly.
target_link_libraries(features_test PRIVATE pcl_features pcl_search pcl_kdtree OpenMP::OpenMP_CXX)
# filters_test compares the outlier removal with PCL's StatisticalOutlierRemoval.
target_link_libraries(filters_test PRIVATE pcl_filters pcl_search pcl_kdtree)
# refine_test refines inside a parallel region of its own, and compares with PCL's own ICP.
target_link_libraries(refine_test PRIVATE OpenMP::OpenMP_CXX pcl_registration pcl_search pcl_kdtree)

# --- Service tests (in-process server) and end-to-end tests (real binaries on loopback) ---------
if(MAPALIGN_BUILD_SERVICE)
  file(GLOB MAPALIGN_SERVICE_TEST_SOURCES CONFIGURE_DEPENDS
       ${CMAKE_CURRENT_SOURCE_DIR}/service_*_test.cc ${CMAKE_CURRENT_SOURCE_DIR}/e2e_*_test.cc)
  foreach(src ${MAPALIGN_SERVICE_TEST_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE mapalign::core mapalign::server mapalign::client
                          GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json)
    target_compile_definitions(${name} PRIVATE MAPALIGN_DATA_DIR="${MAPALIGN_DATA_DIR}"
                               MAPALIGN_TOOL_PATH="$<TARGET_FILE:mapalign>"
                               MAPALIGN_SERVER_PATH="$<TARGET_FILE:mapalign-server>"
                               MAPALIGN_CLIENT_PATH="$<TARGET_FILE:mapalign-client>")
    add_dependencies(${name} mapalign mapalign-server mapalign-client)
    mapalign_set_warnings(${name})
    mapalign_add_gtest(${name})
  endforeach()
endif()

# e2e_load_test drives the real server with the load generator (client/load_main.cc).
if(TARGET e2e_load_test)
  target_compile_definitions(e2e_load_test PRIVATE
                             MAPALIGN_LOAD_PATH="$<TARGET_FILE:mapalign-load>")
  add_dependencies(e2e_load_test mapalign-load)
endif()

# Deployment files: docker-compose.yml (Debian's docker-compose) and k8s/ (kubernetes-models from
# npm, installed under the build tree). Exit 77 = skipped (tool missing outside CI; fails in CI).
add_test(NAME deploy_compose_test
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deploy_compose_test.sh ${PROJECT_SOURCE_DIR})
add_test(NAME deploy_k8s_test
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deploy_k8s_test.sh ${PROJECT_SOURCE_DIR}
                 ${CMAKE_BINARY_DIR}/deploy-validate)
set_tests_properties(deploy_compose_test deploy_k8s_test PROPERTIES SKIP_RETURN_CODE 77
                     TIMEOUT 300 LABELS deploy)
if(MAPALIGN_BUILD_SERVICE)
  # The native demo topology (scripts/demo_stack.sh) on loopback with a small site.
  add_test(NAME deploy_demo_stack_test
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deploy_demo_stack_test.sh ${PROJECT_SOURCE_DIR}
                   ${CMAKE_BINARY_DIR})
  set_tests_properties(deploy_demo_stack_test PROPERTIES TIMEOUT 600 LABELS deploy)
endif()
