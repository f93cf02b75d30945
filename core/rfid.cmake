# RFID + odometry estimators of paper 1 (detection region, Gaussian fit, global localization,
# dead reckoning, CEKF, QEKF, PF). Included from core/CMakeLists.txt.
add_library(locd_rfid STATIC)
target_sources(locd_rfid PRIVATE
  ${CMAKE_CURRENT_LIST_DIR}/models/detection_region.cc
  ${CMAKE_CURRENT_LIST_DIR}/models/quantized_fit.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/rfid_common.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/global_localization.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/innovation_monitor.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/rfid_kalman_filter.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/dead_reckoning.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/cekf.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/cekf_ht.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/cekf_mh.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/qekf.cc
  ${CMAKE_CURRENT_LIST_DIR}/filters/particle_filter.cc
)
target_link_libraries(locd_rfid PUBLIC locd_core PRIVATE locd_warnings)
