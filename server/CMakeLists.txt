# locd_server: the daemon as a library (services, engine, catalog, auth, config, metrics and
# the HTTP server, demo provisioning). It depends on core/ and proto/ only, never on clients/.
# The `locd` executable is the composition root in server/daemon/ (added by the top-level
# CMakeLists.txt after clients/), which wires locd_server and clients/demo together.
find_package(OpenSSL REQUIRED)
find_package(RocksDB REQUIRED)
# prometheus-cpp (Debian prometheus-cpp-dev): its core library for the metric model and the
# text format; civetweb (which prometheus-cpp's pull library is built on) is the HTTP server.
find_package(prometheus-cpp CONFIG REQUIRED)
find_package(civetweb CONFIG REQUIRED)
# cpp-httplib (Debian libcpp-httplib-dev: a header and a shared library built with OpenSSL) is
# the webhooks' HTTP(S) client; its pkg-config file carries the matching -DCPPHTTPLIB_* flags.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)

# The web map's static files, embedded (server/web/).
add_subdirectory(web)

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
  tenant_transfer.cc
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
  metrics.cc
  http_server.cc
  http_api.cc
  json.cc
  webhooks.cc
)
target_include_directories(locd_server PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(locd_server PUBLIC cxx_std_20)
target_link_libraries(locd_server
  PUBLIC locd_core locd_filters locd_proto locd_convert gRPC::grpc++ spdlog::spdlog Threads::Threads
  PRIVATE gRPC::grpc++_reflection OpenSSL::Crypto yaml-cpp RocksDB::rocksdb prometheus-cpp::core civetweb::civetweb locd_web_assets
          PkgConfig::HTTPLIB OpenSSL::SSL locd_warnings)
