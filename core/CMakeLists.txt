# locd_core: plain C++20 + Eigen. Models, filters, maps, simulation. No gRPC.
add_library(locd_core STATIC)
target_sources(locd_core PRIVATE
  common/status.cc
  common/text.cc
  common/work_budget.cc
  map/site_map.cc
  events/events.cc
  filters/estimator.cc
  filters/filter_spec.cc
)
# Per-area source lists (each a target_sources(locd_core ...) call).
include(${CMAKE_CURRENT_SOURCE_DIR}/rfid.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/wifi.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/sim.cmake OPTIONAL)
target_include_directories(locd_core PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(locd_core PUBLIC cxx_std_20)
target_link_libraries(locd_core PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json yaml-cpp PRIVATE locd_warnings)
