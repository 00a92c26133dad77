include(GoogleTest)
# Every tests/*_test.cc is one executable linked with all of core; data paths come by definition.
file(GLOB MAPALIGN_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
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
