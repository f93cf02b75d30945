# locd_core: plain C++20 + Eigen. Models, filters, maps, simulation. No gRPC.
add_library(locd_core STATIC)
target_sources(locd_core PRIVATE
  common/status.cc
  common/text.cc
  common/work_budget.cc
  map/site_map.cc
  models/radio_map_model.cc  # built with the map (SiteMap::radio_map)
  events/events.cc
  events/pose_fix.cc
  filters/device_config.cc
  filters/estimator.cc
  filters/filter_spec.cc
  filters/pf_random.cc  # both particle filters (pf, pf_wifi)
)
# The areas' libraries (locd_rfid, locd_wifi, locd_sim_base, locd_filters, locd_sim). Each file
# is required: a missing one is a configure error, not a daemon without filters.
include(${CMAKE_CURRENT_SOURCE_DIR}/rfid.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/wifi.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/sim.cmake)
target_include_directories(locd_core PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(locd_core PUBLIC cxx_std_20)
target_link_libraries(locd_core PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json yaml-cpp PRIVATE locd_warnings)
