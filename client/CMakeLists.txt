# RobotClient (C++ API), what a robot links: the wire contract, net/ and core/types only (no server
# code, no PCL; tests/link/ checks it). The mapalign-client tool below adds file reading and
# printing.
mapalign_library(NAME client
  SOURCES robot_client.cc
  PUBLIC_DEPS mapalign::wire mapalign::types gRPC::grpc++ absl::statusor
  PRIVATE_DEPS mapalign::net mapalign::util absl::strings)

add_executable(mapalign-client main.cc fusion_cmd.cc)
target_link_libraries(mapalign-client PRIVATE mapalign::client mapalign::net mapalign::convert mapalign::tooling mapalign::eval mapalign::fusion
                      pcl_common)
mapalign_set_warnings(mapalign-client)
install(TARGETS mapalign-client RUNTIME DESTINATION bin)

# mapalign-load: asynchronous load generator (callback API), loopback only unless --allow-remote.
add_executable(mapalign-load load_main.cc load/flags.cc load/payload.cc load/run.cc load/report.cc)
target_link_libraries(mapalign-load PRIVATE CLI11::CLI11 mapalign::client mapalign::net mapalign::convert mapalign::tooling mapalign::eval
                      mapalign::sim absl::strings pcl_common)
mapalign_set_warnings(mapalign-load)
install(TARGETS mapalign-load RUNTIME DESTINATION bin)
