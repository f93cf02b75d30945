# locd_sink / grpc_sink: a server with the Ingest stream's shape that only counts and acks
# (the baseline of deploy/bench-ingest.sh).
add_library(locd_sink STATIC)
target_sources(locd_sink PRIVATE sink_service.cc)
target_include_directories(locd_sink PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(locd_sink PUBLIC locd_proto locd_core PRIVATE locd_warnings)

add_executable(grpc_sink main.cc)
target_link_libraries(grpc_sink PRIVATE locd_sink nlohmann_json::nlohmann_json locd_warnings)
