# locd_server: the daemon as a library (services, engine, catalog, auth, config, demo hook);
# locd: the executable. Tests and the clients' demo fleet link locd_server.
find_package(OpenSSL REQUIRED)
find_package(RocksDB REQUIRED)

add_library(locd_server STATIC)
target_sources(locd_server PRIVATE
  names.cc
  auth.cc
  ordering.cc
  ingest.cc
  device.cc
  device_pipeline.cc
  store.cc
  commit_log.cc
  engine.cc
  recovery.cc
  watch_hub.cc
  catalog.cc
  convert.cc
  edge.cc
  quota.cc
  fair_executor.cc
  admin_service.cc
  ingest_service.cc
  query_service.cc
  watch_service.cc
  server.cc
  config.cc
  demo.cc
)
target_include_directories(locd_server PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(locd_server PUBLIC cxx_std_20)
target_link_libraries(locd_server
  PUBLIC locd_core locd_proto locd_convert gRPC::grpc++ spdlog::spdlog Threads::Threads
  PRIVATE gRPC::grpc++_reflection OpenSSL::Crypto yaml-cpp RocksDB::rocksdb locd_warnings)
# The estimators (core/rfid.cmake, core/wifi.cmake, core/sim.cmake). Without them the server
# builds but refuses to create devices (tests inject their own estimator factory).
if(TARGET locd_filters)
  target_link_libraries(locd_server PUBLIC locd_filters)
  target_compile_definitions(locd_server PRIVATE LOCD_HAVE_FILTERS=1)
endif()

add_executable(locd main.cc)
target_link_libraries(locd PRIVATE locd_server locd_warnings $<TARGET_NAME_IF_EXISTS:locd_demo_fleet>)
# The simulated fleet of `locd --demo` comes from clients/ (defined after this directory).
target_compile_definitions(locd PRIVATE $<$<TARGET_EXISTS:locd_demo_fleet>:LOCD_HAVE_DEMO_FLEET=1>)
