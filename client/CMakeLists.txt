# RobotClient (C++ API) and the mapalign-client tool.
mapalign_library(NAME client
  SOURCES robot_client.cc
  PUBLIC_DEPS mapalign::convert mapalign::fusion_convert mapalign::cloud gRPC::grpc++ absl::statusor
  PRIVATE_DEPS mapalign::tls mapalign::util absl::strings)

add_executable(mapalign-client main.cc fusion_cmd.cc)
target_link_libraries(mapalign-client PRIVATE mapalign::client mapalign::tooling mapalign::eval mapalign::fusion
                      pcl_common)
mapalign_set_warnings(mapalign-client)
install(TARGETS mapalign-client RUNTIME DESTINATION bin)

# mapalign-load: asynchronous load generator (callback API), loopback only unless --allow-remote.
add_executable(mapalign-load load_main.cc)
target_link_libraries(mapalign-load PRIVATE mapalign::client mapalign::tooling mapalign::eval
                      mapalign::sim absl::strings pcl_common)
mapalign_set_warnings(mapalign-load)
install(TARGETS mapalign-load RUNTIME DESTINATION bin)
