# Command lines (CLI11 conventions, commands as data, typed option values): every binary's parser,
# the server's included, so CLI11 and absl only.
add_library(mapalign_cli common/cli.cc common/args.cc)
add_library(mapalign::cli ALIAS mapalign_cli)
target_include_directories(mapalign_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mapalign_cli PUBLIC absl::statusor absl::strings PRIVATE CLI11::CLI11)
mapalign_set_warnings(mapalign_cli)

add_library(mapalign_tooling common/progress.cc common/result_json.cc common/run_manifest.cc
            common/units.cc)
add_library(mapalign::tooling ALIAS mapalign_tooling)
target_include_directories(mapalign_tooling PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mapalign_tooling PUBLIC mapalign::cli mapalign::pipeline mapalign::util
                      nlohmann_json::nlohmann_json absl::statusor absl::strings)
mapalign_set_warnings(mapalign_tooling)

# The evaluation's run loader: for the tool and the peer evaluation (bench/), not the client.
add_library(mapalign_tooling_eval common/eval_run.cc)
add_library(mapalign::tooling_eval ALIAS mapalign_tooling_eval)
target_link_libraries(mapalign_tooling_eval PUBLIC mapalign::tooling mapalign::core)
mapalign_set_warnings(mapalign_tooling_eval)

add_executable(mapalign mapalign/main.cc mapalign/simulate_cmd.cc mapalign/eval_cmd.cc)
target_link_libraries(mapalign PRIVATE mapalign::core mapalign::tooling mapalign::tooling_eval
                      pcl_common)
target_compile_definitions(mapalign PRIVATE
                           MAPALIGN_DEFAULT_TILE="${MAPALIGN_DATA_DIR}/aerial/autzen_trim.las")
mapalign_set_warnings(mapalign)
install(TARGETS mapalign RUNTIME DESTINATION bin)
