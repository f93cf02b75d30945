# Google Benchmark programs (figures in docs/performance.md). Not run by ctest.
add_executable(filters_bench bench/filters_bench.cc)
target_link_libraries(filters_bench PRIVATE locd_filters benchmark::benchmark locd_warnings)
include(${CMAKE_CURRENT_SOURCE_DIR}/bench_wifi.cmake)
# Restart time and disk use of the durable state (docs/performance.md "Durable state"): an
# in-process daemon, prints a Markdown table. Not run by ctest.
if(LOCD_BUILD_SERVER)
  add_executable(store_bench bench/store_bench.cc)
  target_link_libraries(store_bench PRIVATE locd_server locd_client locd_proto locd_warnings)
  # HTTP/JSON API against gRPC in the same run (docs/performance.md "HTTP/JSON API").
  # cpp-httplib with its -DCPPHTTPLIB_* flags (PkgConfig::HTTPLIB, tests/server.cmake).
  add_executable(http_bench bench/http_bench.cc)
  target_link_libraries(http_bench PRIVATE locd_server locd_proto PkgConfig::HTTPLIB locd_warnings)
  # Section 4 floods from a Python process of its own (tests/bench/grpc_flood.py, the stubs of
  # build/clients/python).
  target_compile_definitions(http_bench PRIVATE LOCD_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                                LOCD_PYTHONPATH="${PROJECT_BINARY_DIR}/clients/python")
  # A short run of every section in CI, so the bench cannot rot unnoticed (it crashed once on
  # an ABI mismatch nobody saw); the figures in docs come from deploy/bench-http.sh.
  add_test(NAME http_bench_smoke
           COMMAND http_bench --devices 20 --seconds 0.5 --clients 1 --watchers 2)
  set_tests_properties(http_bench_smoke PROPERTIES TIMEOUT 240 RUN_SERIAL TRUE
                       PASS_REGULAR_EXPRESSION "quiet p50 and p99, share 2 \\(default\\), CPU quota")
  if(TARGET locd_python)
    add_dependencies(http_bench locd_python)
  endif()
endif()
