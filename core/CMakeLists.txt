# One library per module (mapalign::<module>); dependencies point one way, down this list.
# core/util: small helpers every layer uses (hash.h is header-only; file.cc: atomic writes;
# version.cc: the build's version, and its commit from generated/build_commit.h, which is
# rewritten only when the commit changes, so that a new commit recompiles one file).
mapalign_library(NAME util SOURCES util/file.cc util/version.cc PUBLIC_DEPS absl::status
                 PRIVATE_DEPS absl::strings)
set(MAPALIGN_COMMIT_HEADER ${PROJECT_BINARY_DIR}/generated/build_commit.h)
add_custom_target(mapalign_build_commit
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DOUT=${MAPALIGN_COMMIT_HEADER}
          -DGIT=${GIT_EXECUTABLE} -DCOMMIT=${MAPALIGN_COMMIT}
          -P ${PROJECT_SOURCE_DIR}/cmake/build_commit.cmake
  BYPRODUCTS ${MAPALIGN_COMMIT_HEADER} VERBATIM)
add_dependencies(mapalign_util mapalign_build_commit)
target_include_directories(mapalign_util PRIVATE ${PROJECT_BINARY_DIR}/generated)
set_source_files_properties(util/version.cc PROPERTIES
  COMPILE_DEFINITIONS "MAPALIGN_VERSION=\"${PROJECT_VERSION}\""
  OBJECT_DEPENDS ${MAPALIGN_COMMIT_HEADER})
# core/types: the plain data that crosses the wire (requests, hypotheses, timings, point views,
# traversability grids): Eigen and absl only, for the robot-side client library.
mapalign_library(NAME types SOURCES types/alignment.cc types/traversability.cc
                 PUBLIC_DEPS Eigen3::Eigen absl::status)
mapalign_library(NAME eval SOURCES eval/metrics.cc PUBLIC_DEPS Eigen3::Eigen)

mapalign_library(NAME cloud
  SOURCES cloud/io.cc cloud/las_reader.cc cloud/filters.cc cloud/seeded_rand.cc
  PUBLIC_DEPS mapalign::types absl::status absl::statusor Eigen3::Eigen pcl_common
  PRIVATE_DEPS pcl_io pcl_filters pcl_features pcl_search pcl_kdtree pcl_segmentation
               pcl_sample_consensus absl::strings absl::flat_hash_map OpenMP::OpenMP_CXX)

# rand() in our objects goes through core/cloud/seeded_rand.cc (FLANN's k-means++ seeding).
target_link_options(mapalign_cloud INTERFACE "LINKER:--wrap=rand")

mapalign_library(NAME features
  SOURCES features/iss.cc features/segmentation.cc
  PUBLIC_DEPS mapalign::cloud
  PRIVATE_DEPS pcl_keypoints pcl_segmentation pcl_search pcl_kdtree OpenMP::OpenMP_CXX)

mapalign_library(NAME descriptors
  SOURCES descriptors/descriptor_set.cc descriptors/fpfh.cc descriptors/shot.cc descriptors/esf.cc
          descriptors/segment_descriptors.cc
  PUBLIC_DEPS mapalign::cloud mapalign::features
  PRIVATE_DEPS pcl_features pcl_search pcl_kdtree OpenMP::OpenMP_CXX)

# PCL's ESF (compiled here for reproducibility, see descriptors/esf.cc) converts acos() of a
# rounded |dot| > 1, i.e. NaN, to int before its own range check rejects the sample: undefined
# behaviour in PCL's code that the precompiled library ran unchecked. UBSan's check for it is
# turned off for this one file (harmless without -fsanitize); every other check stays.
set_source_files_properties(descriptors/esf.cc PROPERTIES COMPILE_OPTIONS
                            "-fno-sanitize=float-cast-overflow")

mapalign_library(NAME matching
  SOURCES matching/matcher.cc matching/descriptor_index.cc
  PUBLIC_DEPS mapalign::descriptors
  PRIVATE_DEPS FLANN::FLANN OpenMP::OpenMP_CXX)

# FLANN's header-only index (k-means tree build and search) is third-party code, like the
# precompiled FLANN and PCL libraries that sanitizer builds do not instrument either; compiled with
# the sanitizers its k-means distance loops took most of each map index build's time (perf).
# Harmless without -fsanitize. Our matching logic (matcher.cc) stays instrumented.
set_source_files_properties(matching/descriptor_index.cc PROPERTIES COMPILE_OPTIONS
    "-fno-sanitize=all;$<$<CXX_COMPILER_ID:Clang>:-Wno-unused-command-line-argument>")

mapalign_library(NAME estimation
  SOURCES estimation/correspondence.cc estimation/ransac.cc estimation/fgr.cc estimation/clique.cc
          estimation/estimator.cc
  PUBLIC_DEPS absl::status absl::statusor Eigen3::Eigen
  PRIVATE_DEPS absl::strings OpenMP::OpenMP_CXX)

mapalign_library(NAME refine
  SOURCES refine/icp.cc refine/pose_covariance.cc
  PUBLIC_DEPS mapalign::cloud
  PRIVATE_DEPS pcl_registration pcl_search pcl_kdtree FLANN::FLANN OpenMP::OpenMP_CXX)

mapalign_library(NAME sim
  SOURCES sim/scene.cc sim/raycast.cc sim/scenario.cc sim/tile_scene.cc sim/photogrammetry.cc
  PUBLIC_DEPS mapalign::cloud
  PRIVATE_DEPS OpenMP::OpenMP_CXX)

# Cross-view registration on bird's-eye-view height grids (Eigen's FFT) and gravity estimation.
mapalign_library(NAME crossview
  SOURCES crossview/gravity.cc crossview/bev.cc crossview/ncc_window.cc
  PUBLIC_DEPS mapalign::cloud absl::status absl::statusor Eigen3::Eigen
  PRIVATE_DEPS absl::strings absl::flat_hash_map OpenMP::OpenMP_CXX)

mapalign_library(NAME pipeline
  SOURCES pipeline/presets.cc pipeline/extract.cc pipeline/map_index.cc pipeline/aligner.cc pipeline/hypotheses.cc
          pipeline/hypothesis_tracker.cc pipeline/prepare_stage.cc pipeline/match_stage.cc
          pipeline/grid_stage.cc pipeline/refine_stage.cc
  PUBLIC_DEPS mapalign::cloud mapalign::features mapalign::descriptors mapalign::matching
              mapalign::estimation mapalign::refine mapalign::eval mapalign::crossview absl::strings
  PRIVATE_DEPS pcl_search pcl_kdtree OpenMP::OpenMP_CXX mapalign::util)

# The fused OctoMap (UAV base + robot scans), traversability and PNG renders.
mapalign_library(NAME fusion
  SOURCES fusion/fused_map.cc fusion/traversability.cc fusion/render.cc
  PUBLIC_DEPS mapalign::cloud absl::status absl::statusor Eigen3::Eigen ${OCTOMAP_LIBRARIES}
  PRIVATE_DEPS absl::strings PNG::PNG mapalign::util)
target_include_directories(mapalign_fusion SYSTEM PUBLIC ${OCTOMAP_INCLUDE_DIRS})

# The evaluation protocol sits above the pipeline (metrics, below it, are what the pipeline uses).
mapalign_library(NAME eval_protocol
  SOURCES eval/protocol.cc eval/sessions.cc
  PUBLIC_DEPS mapalign::pipeline mapalign::eval mapalign::sim absl::strings
  PRIVATE_DEPS Threads::Threads)

# Everything in core, for tools and tests.
add_library(mapalign_core INTERFACE)
add_library(mapalign::core ALIAS mapalign_core)
target_link_libraries(mapalign_core INTERFACE mapalign::pipeline mapalign::sim mapalign::eval
                      mapalign::eval_protocol mapalign::fusion)
