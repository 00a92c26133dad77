# The ground-station server: a library (for the in-process service tests) and the binary.
mapalign_library(NAME server
  SOURCES options.cc worker_pool.cc metrics.cc map_store.cc service_context.cc map_service.cc
          upload_map.cc align.cc localize.cc server.cc auth.cc stream_guard.cc
          fused_maps.cc fusion_service.cc get_octomap.cc watch_octomap.cc get_traversability.cc
  PUBLIC_DEPS mapalign::convert mapalign::fusion mapalign::pipeline
              mapalign::net gRPC::grpc++ prometheus-cpp::core
              absl::statusor
  PRIVATE_DEPS gRPC::grpc++_reflection prometheus-cpp::pull spdlog::spdlog absl::strings
               OpenSSL::Crypto CLI11::CLI11 mapalign::cli
               absl::str_format mapalign::util)

add_executable(mapalign-server main.cc)
target_link_libraries(mapalign-server PRIVATE mapalign::server spdlog::spdlog pcl_common)
mapalign_set_warnings(mapalign-server)
install(TARGETS mapalign-server RUNTIME DESTINATION bin)
