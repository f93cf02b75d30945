# locctl and the client side of the daemon: the client library, the CLI, the demo fleet and
# the bare gRPC sink (ingest baseline). Included from clients/CMakeLists.txt when
# LOCD_BUILD_SERVER is on; paths are relative to clients/.

# locd_client: channel + metadata, CLI helpers (the core <-> proto conversions are locd_convert),
# the ingest session, the apply-file parser and the synthetic fleet generator.
add_library(locd_client STATIC)
target_sources(locd_client PRIVATE
  client/connection.cc
  client/convert.cc
  client/ingest_session.cc
  client/apply_file.cc
  client/synthetic_fleet.cc
)
target_include_directories(locd_client PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(locd_client PUBLIC cxx_std_20)
target_link_libraries(locd_client PUBLIC locd_proto locd_convert locd_core yaml-cpp Threads::Threads PRIVATE locd_warnings)

# locd_sink / grpc_sink: a server with the Ingest stream's shape that only counts and acks.
add_library(locd_sink STATIC)
target_sources(locd_sink PRIVATE sink/sink_service.cc)
target_include_directories(locd_sink PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(locd_sink PUBLIC locd_proto locd_core PRIVATE locd_warnings)

add_executable(grpc_sink sink/main.cc)
target_link_libraries(grpc_sink PRIVATE locd_sink nlohmann_json::nlohmann_json locd_warnings)

# locctl: the CLI (apply, get, list, watch, set-pose, history, replay, simulate). `replay`
# reads locsim event logs with core/sim's reader (locd_sim_base).
if(TARGET locd_sim_base)
  add_executable(locctl)
  target_sources(locctl PRIVATE
    locctl/main.cc
    locctl/commands.cc
    locctl/replay.cc
    locctl/simulate.cc
  )
  target_link_libraries(locctl PRIVATE locd_client locd_sim_base nlohmann_json::nlohmann_json locd_warnings)
endif()

# locd_demo_fleet (alias locd_demo): the simulated fleet of `locd --demo`; implements the hook
# StartDemoFleet of server/demo.h (server/CMakeLists.txt links it into `locd` when it exists).
# Only server/ headers are used, so it does not link locd_server.
add_library(locd_demo_fleet STATIC)
target_sources(locd_demo_fleet PRIVATE demo/demo_fleet.cc)
target_link_libraries(locd_demo_fleet PUBLIC locd_client spdlog::spdlog PRIVATE locd_warnings)
if(TARGET locd_sim_base)
  target_link_libraries(locd_demo_fleet PUBLIC locd_sim_base)
  target_compile_definitions(locd_demo_fleet PRIVATE LOCD_DEMO_HAVE_SIM=1)
endif()
add_library(locd_demo ALIAS locd_demo_fleet)
