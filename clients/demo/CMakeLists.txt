# locd_demo_fleet: the simulated fleet of `locd --demo`. Depends on the
# client library and core/sim only; the composition root (server/daemon) starts it.
add_library(locd_demo_fleet STATIC)
target_sources(locd_demo_fleet PRIVATE demo_fleet.cc)
target_link_libraries(locd_demo_fleet PUBLIC locd_client locd_sim_base spdlog::spdlog PRIVATE locd_warnings)
