# locd_wifi: paper 2's Wi-Fi RSSI + IMU constrained EKF and the RSSI calibration.
# Included from core/CMakeLists.txt; paths are relative to core/.
add_library(locd_wifi STATIC)
target_sources(locd_wifi PRIVATE
  filters/ekf_wifi.cc
  filters/ekf_wifi_mh.cc
  filters/ekf_wifi_bias.cc
  filters/pf_wifi.cc
  calib/rssi_calibration.cc
  calib/fingerprint.cc
  calib/shadowing_fit.cc
  models/rssi_fix.cc
)
target_link_libraries(locd_wifi PUBLIC locd_core PRIVATE locd_warnings)
