include(GoogleTest)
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
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endforeach()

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
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
  endforeach()
endif()
