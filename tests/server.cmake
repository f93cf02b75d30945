# Server tests (tests/server/): units without a network, and real-gRPC tests against an
# in-process LocdServer on a free loopback port; the SIGTERM test runs the real `locd` binary.
locd_add_test(server_unit_test SOURCES server/server_unit_test.cc LIBS locd_server locd_proto)
locd_add_test(server_ingest_test SOURCES server/server_ingest_test.cc LIBS locd_server locd_proto)
locd_add_test(server_auth_test SOURCES server/server_auth_test.cc LIBS locd_server locd_proto)
locd_add_test(server_watch_test SOURCES server/server_watch_test.cc LIBS locd_server locd_proto)
locd_add_test(server_query_test SOURCES server/server_query_test.cc LIBS locd_server locd_proto)
locd_add_test(server_durability_test SOURCES server/server_durability_test.cc LIBS locd_server locd_proto)
locd_add_test(store_fault_test SOURCES server/store_fault_test.cc LIBS locd_server locd_proto)
locd_add_test(server_sigterm_test SOURCES server/server_sigterm_test.cc LIBS locd_proto)
target_compile_definitions(server_sigterm_test PRIVATE LOCD_BINARY="$<TARGET_FILE:locd>")
add_dependencies(server_sigterm_test locd)
locd_add_test(server_tls_test SOURCES server/server_tls_test.cc LIBS locd_server locd_proto)
locd_add_test(server_hardening_test SOURCES server/server_hardening_test.cc LIBS locd_server locd_proto PkgConfig::HTTPLIB)
# Clang thread-safety analysis of server/ (the LOCD_GUARDED_BY annotations), when clang++ is there.
find_program(LOCD_CLANGXX NAMES clang++-14 clang++)
if(LOCD_CLANGXX)
  add_test(NAME server_thread_safety_check
           COMMAND ${PROJECT_SOURCE_DIR}/tests/thread_safety_check.sh ${PROJECT_BINARY_DIR})
  set_tests_properties(server_thread_safety_check PROPERTIES TIMEOUT 600 DEPENDS locd_server)
endif()
locd_add_test(server_bad_input_test SOURCES server/server_bad_input_test.cc LIBS locd_server locd_proto)
# /metrics of the real `locd` scraped with curl while the real `locctl simulate` feeds it; the
# --http-listen and --admin-key-file flags.
# The HTTP/JSON API and SSE with a real HTTP client: Debian's cpp-httplib, through its pkg-config
# target (server/CMakeLists.txt), which carries the -DCPPHTTPLIB_* flags the shared library was
# built with: without them the header's classes have another layout than the library's code.
locd_add_test(server_http_api_test SOURCES server/server_http_api_test.cc
              LIBS locd_server locd_proto nlohmann_json::nlohmann_json PkgConfig::HTTPLIB)
locd_add_test(server_metrics_test SOURCES server/server_metrics_test.cc LIBS locd_server locd_client nlohmann_json::nlohmann_json)
target_compile_definitions(server_metrics_test PRIVATE LOCD_BIN="$<TARGET_FILE:locd>" LOCCTL_BIN="$<TARGET_FILE:locctl>")
add_dependencies(server_metrics_test locd locctl)
# The web map's embedded assets served by the real `locd` (curl) and the --demo map URL; the page
# in a real browser is tests/web.cmake.
locd_add_test(web_assets_test SOURCES server/web_assets_test.cc LIBS locd_server locd_client locd_web_assets)
target_compile_definitions(web_assets_test PRIVATE LOCD_BIN="$<TARGET_FILE:locd>")
add_dependencies(web_assets_test locd)
# Zone webhooks: a real LocdServer and cpp-httplib receivers on 127.0.0.1 (fail, recover,
# redirect, hang), the allow list, restarts on a data dir; signatures checked with OpenSSL.
find_package(OpenSSL REQUIRED)
locd_add_test(server_webhook_test SOURCES server/server_webhook_test.cc
              LIBS locd_server locd_proto PkgConfig::HTTPLIB OpenSSL::Crypto nlohmann_json::nlohmann_json)
# Moving a tenant between data dirs (server/tenant_transfer.h; locd-tenant).
locd_add_test(server_tenant_transfer_test SOURCES server/server_tenant_transfer_test.cc LIBS locd_server locd_proto)
