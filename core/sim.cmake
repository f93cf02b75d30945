# Simulation and evaluation (core/sim) and the filter factory. Included from core/CMakeLists.txt;
# paths are relative to core/.
#
# locd_sim_base: simulators, scenarios, event log, metrics — needs only locd_core.
add_library(locd_sim_base STATIC
  sim/rng.cc
  sim/json_schema.cc
  sim/scenario.cc
  sim/trajectory.cc
  sim/event_log.cc
  sim/odometry_simulator.cc
  sim/imu_simulator.cc
  sim/rfid_simulator.cc
  sim/wifi_simulator.cc
  sim/shadowing_field.cc
  sim/labyrinth.cc
  sim/simulation.cc
  sim/metrics.cc
)
target_link_libraries(locd_sim_base PUBLIC locd_core PRIVATE locd_warnings)
target_compile_features(locd_sim_base PUBLIC cxx_std_20)

# The factory and the evaluator need the filters of the other areas.
add_library(locd_filters STATIC filters/factory.cc)
target_link_libraries(locd_filters PUBLIC locd_rfid locd_wifi locd_core PRIVATE locd_warnings)
add_library(locd_sim STATIC sim/evaluator.cc sim/static_eval.cc)
target_link_libraries(locd_sim PUBLIC locd_sim_base locd_filters Threads::Threads PRIVATE locd_warnings)
