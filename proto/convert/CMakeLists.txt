# locd_convert: the conversions between core types and locd.v1 messages (proto/convert/convert.h),
# one implementation for the daemon (locd_server) and the client library (locd_client).
# gRPC-free: the generated messages (locd_proto_messages) and locd_core only.
add_library(locd_convert STATIC)
target_sources(locd_convert PRIVATE convert.cc convert.h)
target_include_directories(locd_convert PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(locd_convert PUBLIC cxx_std_20)
target_link_libraries(locd_convert PUBLIC locd_proto_messages locd_core PRIVATE locd_warnings)
set_target_properties(locd_convert PROPERTIES POSITION_INDEPENDENT_CODE ON)
