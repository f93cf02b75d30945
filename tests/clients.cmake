# Tests of clients/: the client library (against the in-process bare sink), the apply file,
# and end-to-end tests that start the real `locd` on a free loopback port (determinism of
# streamed vs offline replay, the --demo fleet and the locctl verbs). Included from
# tests/CMakeLists.txt when LOCD_BUILD_SERVER is on.
locd_add_test(clients_convert_test SOURCES clients/convert_test.cc LIBS locd_client)
locd_add_test(clients_apply_file_test SOURCES clients/apply_file_test.cc LIBS locd_client)
locd_add_test(clients_ingest_session_test SOURCES clients/ingest_session_test.cc LIBS locd_client locd_sink)

locd_add_test(clients_e2e_determinism_test SOURCES clients/e2e_determinism_test.cc LIBS locd_client locd_sim)
target_compile_definitions(clients_e2e_determinism_test PRIVATE
  LOCD_BIN="$<TARGET_FILE:locd>" LOCCTL_BIN="$<TARGET_FILE:locctl>")
add_dependencies(clients_e2e_determinism_test locd locctl)

locd_add_test(clients_demo_cli_test SOURCES clients/demo_cli_test.cc LIBS locd_client nlohmann_json::nlohmann_json)
target_compile_definitions(clients_demo_cli_test PRIVATE
  LOCD_BIN="$<TARGET_FILE:locd>" LOCCTL_BIN="$<TARGET_FILE:locctl>")
add_dependencies(clients_demo_cli_test locd locctl)

locd_add_test(clients_locctl_manage_test SOURCES clients/locctl_manage_test.cc LIBS locd_client nlohmann_json::nlohmann_json)
target_compile_definitions(clients_locctl_manage_test PRIVATE
  LOCD_BIN="$<TARGET_FILE:locd>" LOCCTL_BIN="$<TARGET_FILE:locctl>")
add_dependencies(clients_locctl_manage_test locd locctl)
# locctl webhook verbs against the real locd (--webhook-allow 127.0.0.1/32) and a cpp-httplib
# receiver; zone events from real ingest.
locd_add_test(clients_webhook_cli_test SOURCES clients/webhook_cli_test.cc
              LIBS locd_client PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
target_compile_definitions(clients_webhook_cli_test PRIVATE
  LOCD_BIN="$<TARGET_FILE:locd>" LOCCTL_BIN="$<TARGET_FILE:locctl>")
add_dependencies(clients_webhook_cli_test locd locctl)
