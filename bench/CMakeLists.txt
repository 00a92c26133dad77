# Benchmarks. mapalign_pipeline_bench (Google Benchmark) is built with MAPALIGN_BUILD_BENCHMARKS;
# mapalign_peer_bench (Open3D + PCL peers) only with MAPALIGN_BUILD_PEER_BENCH. See
# docs/benchmarks.md.

add_executable(mapalign_pipeline_bench pipeline_bench.cc)
target_link_libraries(mapalign_pipeline_bench PRIVATE mapalign::core benchmark::benchmark)
mapalign_set_warnings(mapalign_pipeline_bench)

# Cross-view diagnostics for one sub-map with a known pose (docs/evaluation.md).
add_executable(mapalign_crossview_probe crossview_probe.cc)
target_link_libraries(mapalign_crossview_probe PRIVATE mapalign::core nlohmann_json::nlohmann_json)
mapalign_set_warnings(mapalign_crossview_probe)

if(MAPALIGN_BUILD_PEER_BENCH)
  # Open3D's version file accepts only an exact version request: ask for none and check.
  find_package(Open3D CONFIG REQUIRED)
  if(Open3D_VERSION VERSION_LESS 0.16)
    message(FATAL_ERROR "mapalign_peer_bench needs Open3D >= 0.16 (found ${Open3D_VERSION})")
  endif()

  # Open3D peers in their own object library: no PCL header, none of PCL's flags.
  add_library(mapalign_peers_open3d OBJECT peers_open3d.cc)
  target_include_directories(mapalign_peers_open3d PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(mapalign_peers_open3d PRIVATE Open3D::Open3D Eigen3::Eigen)
  mapalign_set_warnings(mapalign_peers_open3d)

  # PCL peer in its own object library.
  add_library(mapalign_peers_pcl OBJECT peers_pcl.cc)
  target_include_directories(mapalign_peers_pcl PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(mapalign_peers_pcl PRIVATE pcl_common pcl_features pcl_filters
                        pcl_registration pcl_search pcl_kdtree OpenMP::OpenMP_CXX Eigen3::Eigen)
  mapalign_set_warnings(mapalign_peers_pcl)

  add_executable(mapalign_peer_bench peer_bench.cc)
  target_compile_definitions(mapalign_peer_bench PRIVATE
                             MAPALIGN_DATA_DIR="${MAPALIGN_DATA_DIR}")
  target_link_libraries(mapalign_peer_bench PRIVATE
                        mapalign_peers_open3d mapalign_peers_pcl
                        mapalign::core mapalign::tooling nlohmann_json::nlohmann_json
                        Open3D::Open3D pcl_common pcl_features pcl_filters pcl_registration
                        pcl_search pcl_kdtree OpenMP::OpenMP_CXX)
  mapalign_set_warnings(mapalign_peer_bench)

  # The tuned Open3D peer on `mapalign eval`'s sub-maps of a run (scripts/crossview_eval.sh).
  add_executable(mapalign_peer_eval peer_eval.cc)
  target_link_libraries(mapalign_peer_eval PRIVATE mapalign_peers_open3d mapalign::core
                        mapalign::tooling_eval Open3D::Open3D)
  mapalign_set_warnings(mapalign_peer_eval)
endif()

# Fused-map figures (insertion rate, GetOctoMap latency) on the simulated outdoor site.
if(MAPALIGN_BUILD_SERVICE)
  add_executable(mapalign_fusion_bench fusion_bench.cc)
  target_link_libraries(mapalign_fusion_bench PRIVATE mapalign::core mapalign::server
                        mapalign::client nlohmann_json::nlohmann_json spdlog::spdlog)
  mapalign_set_warnings(mapalign_fusion_bench)
endif()
