# The wire contract: generated protobuf + gRPC code in its own library (no -Werror: not our code),
# and the conversions between wire and core types (ours, warnings as errors).
# google/rpc: the googleapis messages of the rich error model (google.rpc.Status in the
# grpc-status-details-bin trailer, ErrorInfo, RetryInfo), which Debian 12 does not ship.
set(MAPALIGN_PROTOS mapalign/v1/mapalign.proto grpc/health/v1/health.proto
    google/rpc/status.proto google/rpc/error_details.proto)
set(MAPALIGN_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${MAPALIGN_PROTO_OUT})
set(MAPALIGN_PROTO_SRCS)
foreach(proto ${MAPALIGN_PROTOS})
  string(REGEX REPLACE "\\.proto$" "" stem ${proto})
  set(outs ${MAPALIGN_PROTO_OUT}/${stem}.pb.cc ${MAPALIGN_PROTO_OUT}/${stem}.pb.h
           ${MAPALIGN_PROTO_OUT}/${stem}.grpc.pb.cc ${MAPALIGN_PROTO_OUT}/${stem}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${outs}
    COMMAND protobuf::protoc
    ARGS --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --cpp_out=${MAPALIGN_PROTO_OUT}
         --grpc_out=${MAPALIGN_PROTO_OUT}
         --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
         ${CMAKE_CURRENT_SOURCE_DIR}/${proto}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${proto} protobuf::protoc gRPC::grpc_cpp_plugin
    COMMENT "protoc ${proto}")
  list(APPEND MAPALIGN_PROTO_SRCS ${outs})
endforeach()

add_library(mapalign_proto ${MAPALIGN_PROTO_SRCS})
add_library(mapalign::proto ALIAS mapalign_proto)
target_include_directories(mapalign_proto PUBLIC ${MAPALIGN_PROTO_OUT})
target_link_libraries(mapalign_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# wire: the plain-data conversions (points, poses, hypotheses, timings, statuses, boxes,
# traversability grids); no point-cloud library, for the robot-side client.
mapalign_library(NAME wire
  SOURCES wire.cc errors.cc fusion_convert.cc
  PUBLIC_DEPS mapalign::proto mapalign::types absl::status absl::statusor gRPC::grpc++
  PRIVATE_DEPS absl::strings)

# convert: the core pipeline's types on the wire (the server's point receiver, AlignResult,
# estimator kinds), for the server and the tools.
mapalign_library(NAME convert
  SOURCES convert.cc
  PUBLIC_DEPS mapalign::wire mapalign::pipeline absl::status absl::statusor gRPC::grpc++
  PRIVATE_DEPS absl::strings)

# Python stubs of the wire contract (python/mapalign, Debian's python3-grpcio and python3-protobuf)
# into build/python/mapalign/v1, when grpc_python_plugin is installed (protobuf-compiler-grpc).
find_program(MAPALIGN_GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(MAPALIGN_GRPC_PYTHON_PLUGIN)
  set(_py ${CMAKE_BINARY_DIR}/python)
  set(_py_outs ${_py}/mapalign/v1/mapalign_pb2.py ${_py}/mapalign/v1/mapalign_pb2_grpc.py
               ${_py}/google/rpc/status_pb2.py ${_py}/google/rpc/error_details_pb2.py)
  add_custom_command(
    OUTPUT ${_py_outs}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${_py}
    COMMAND protobuf::protoc
    ARGS --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --python_out=${_py} --grpc_out=${_py}
         --plugin=protoc-gen-grpc=${MAPALIGN_GRPC_PYTHON_PLUGIN}
         ${CMAKE_CURRENT_SOURCE_DIR}/mapalign/v1/mapalign.proto
    COMMAND protobuf::protoc
    ARGS --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --python_out=${_py}
         ${CMAKE_CURRENT_SOURCE_DIR}/google/rpc/status.proto
         ${CMAKE_CURRENT_SOURCE_DIR}/google/rpc/error_details.proto
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/mapalign/v1/mapalign.proto
            ${CMAKE_CURRENT_SOURCE_DIR}/google/rpc/status.proto
            ${CMAKE_CURRENT_SOURCE_DIR}/google/rpc/error_details.proto protobuf::protoc
    COMMENT "protoc (Python) mapalign/v1/mapalign.proto, google/rpc")
  add_custom_target(mapalign_python_stubs ALL DEPENDS ${_py_outs})
endif()
