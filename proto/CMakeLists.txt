# locd_proto: C++ messages and gRPC stubs generated from proto/locd/v1/*.proto (the messages
# alone: locd_proto_messages).
# Consumers include "locd/v1/<file>.pb.h" / ".grpc.pb.h" (the generated directory is public).
set(LOCD_PROTO_FILES
  locd/v1/resources.proto
  locd/v1/events.proto
  locd/v1/ingest.proto
  locd/v1/admin.proto
  locd/v1/query.proto
  locd/v1/watch.proto
  locd/store/v1/store.proto
  grpc/health/v1/health.proto
)

set(LOCD_PROTO_GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${LOCD_PROTO_GEN_DIR})

if(TARGET protobuf::protoc)
  set(LOCD_PROTOC $<TARGET_FILE:protobuf::protoc>)
else()
  set(LOCD_PROTOC ${Protobuf_PROTOC_EXECUTABLE})
endif()
set(LOCD_GRPC_CPP_PLUGIN $<TARGET_FILE:gRPC::grpc_cpp_plugin>)

# Directory holding google/protobuf/*.proto (well-known types).
list(GET Protobuf_INCLUDE_DIRS 0 LOCD_PROTOBUF_WKT_DIR)

set(LOCD_PROTO_FILES_ABS)
foreach(proto ${LOCD_PROTO_FILES})
  list(APPEND LOCD_PROTO_FILES_ABS ${CMAKE_CURRENT_SOURCE_DIR}/${proto})
endforeach()

set(LOCD_PROTO_MSG_SRCS)
set(LOCD_PROTO_GRPC_SRCS)
foreach(proto ${LOCD_PROTO_FILES})
  string(REGEX REPLACE "\\.proto$" "" stem ${proto})
  set(outs
    ${LOCD_PROTO_GEN_DIR}/${stem}.pb.cc
    ${LOCD_PROTO_GEN_DIR}/${stem}.pb.h
    ${LOCD_PROTO_GEN_DIR}/${stem}.grpc.pb.cc
    ${LOCD_PROTO_GEN_DIR}/${stem}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${outs}
    COMMAND ${LOCD_PROTOC}
      --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
      --proto_path=${LOCD_PROTOBUF_WKT_DIR}
      --cpp_out=${LOCD_PROTO_GEN_DIR}
      --grpc_out=${LOCD_PROTO_GEN_DIR}
      --plugin=protoc-gen-grpc=${LOCD_GRPC_CPP_PLUGIN}
      ${CMAKE_CURRENT_SOURCE_DIR}/${proto}
    DEPENDS ${LOCD_PROTO_FILES_ABS} gRPC::grpc_cpp_plugin
    COMMENT "protoc ${proto}"
    VERBATIM)
  list(APPEND LOCD_PROTO_MSG_SRCS ${LOCD_PROTO_GEN_DIR}/${stem}.pb.cc ${LOCD_PROTO_GEN_DIR}/${stem}.pb.h)
  list(APPEND LOCD_PROTO_GRPC_SRCS ${LOCD_PROTO_GEN_DIR}/${stem}.grpc.pb.cc ${LOCD_PROTO_GEN_DIR}/${stem}.grpc.pb.h)
endforeach()

# locd_proto_messages: the messages only (protobuf, no gRPC), for gRPC-free code such as
# locd_convert.
add_library(locd_proto_messages STATIC)
target_sources(locd_proto_messages PRIVATE ${LOCD_PROTO_MSG_SRCS})
target_include_directories(locd_proto_messages PUBLIC ${LOCD_PROTO_GEN_DIR})
target_compile_features(locd_proto_messages PUBLIC cxx_std_20)
target_link_libraries(locd_proto_messages PUBLIC protobuf::libprotobuf)
set_target_properties(locd_proto_messages PROPERTIES POSITION_INDEPENDENT_CODE ON)

# locd_proto: the messages and the gRPC service stubs.
add_library(locd_proto STATIC)
target_sources(locd_proto PRIVATE ${LOCD_PROTO_GRPC_SRCS})
target_link_libraries(locd_proto PUBLIC locd_proto_messages gRPC::grpc++)
set_target_properties(locd_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)

# locd_convert: core <-> locd.v1 conversions shared by the server and the clients (no gRPC).
add_subdirectory(convert)

# The .proto sources, for tools that want them (e.g. Python stubs via grpc_tools.protoc).
set(LOCD_PROTO_DIR ${CMAKE_CURRENT_SOURCE_DIR} CACHE INTERNAL "proto/ source directory")
