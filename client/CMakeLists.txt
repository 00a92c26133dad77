# RobotClient (C++ API) and the mapalign-client tool.
mapalign_library(NAME client
  SOURCES robot_client.cc
  PUBLIC_DEPS mapalign::convert mapalign::cloud gRPC::grpc++ absl::statusor)

add_executable(mapalign-client main.cc)
target_link_libraries(mapalign-client PRIVATE mapalign::client mapalign::tooling mapalign::eval
                      pcl_common)
mapalign_set_warnings(mapalign-client)
install(TARGETS mapalign-client RUNTIME DESTINATION bin)
