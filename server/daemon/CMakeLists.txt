# The composition root: the `locd` executable (main.cc) wires the daemon library (server/,
# locd_server) and the simulated fleet of --demo (clients/demo, locd_demo_fleet). It is the only
# target that depends on both; server/ never links clients/. The binary stays build/server/locd.
add_executable(locd main.cc)
target_link_libraries(locd PRIVATE locd_server locd_demo_fleet locd_warnings)
set_target_properties(locd PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/server)

# locd-tenant: moves tenants between data dirs (server/tenant_transfer.h).
add_executable(locd-tenant tenant_main.cc)
target_link_libraries(locd-tenant PRIVATE locd_server locd_warnings)
set_target_properties(locd-tenant PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/server)
