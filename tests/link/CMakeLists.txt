# The robot-side client library on its own: a program that links mapalign::client and nothing
# else, built with the rest (so a PCL header reaching the client's headers fails the build), and
# two tests: its shared libraries include no PCL (check_no_pcl.sh), and it runs (an unreachable
# server is a clean UNAVAILABLE, not a crash).
add_executable(robot_minimal robot_minimal.cc)
target_link_libraries(robot_minimal PRIVATE mapalign::client)
mapalign_set_warnings(robot_minimal)
add_test(NAME client_links_no_pcl_test
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_no_pcl.sh $<TARGET_FILE:robot_minimal>)
add_test(NAME client_minimal_runs_test COMMAND robot_minimal 127.0.0.1:9)
set_tests_properties(client_minimal_runs_test PROPERTIES
                     PASS_REGULAR_EXPRESSION "ListMaps: UNAVAILABLE" TIMEOUT 30)
