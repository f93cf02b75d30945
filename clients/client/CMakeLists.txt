# locd_client: channel + metadata (authorization, x-tenant), CLI helpers (the core <-> proto
# conversions are locd_convert), the ingest session, the apply-file parser and the synthetic
# fleet generator.
add_library(locd_client STATIC)
target_sources(locd_client PRIVATE
  connection.cc
  convert.cc
  ingest_session.cc
  apply_file.cc
  synthetic_fleet.cc
)
target_include_directories(locd_client PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(locd_client PUBLIC cxx_std_20)
target_link_libraries(locd_client PUBLIC locd_proto locd_convert locd_core yaml-cpp Threads::Threads PRIVATE locd_warnings)
