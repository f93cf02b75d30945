# Tests of the simulators, the event log, the scenarios and the evaluator. Included from
# tests/CMakeLists.txt.
locd_add_test(sim_determinism_test SOURCES core/sim_determinism_test.cc LIBS locd_sim_base)
locd_add_test(sim_event_log_test SOURCES core/sim_event_log_test.cc LIBS locd_sim_base)
locd_add_test(sim_noise_test SOURCES core/sim_noise_test.cc LIBS locd_sim_base)
# Tests that run the filters (locd_sim exists once locd_rfid and locd_wifi do).
locd_add_test(sim_evaluator_test SOURCES core/sim_evaluator_test.cc LIBS locd_sim)
locd_add_test(sim_accuracy_test SOURCES core/sim_accuracy_test.cc LIBS locd_sim)
# Issue 9 §3: realistic radio in the simulator; ekf_wifi_bias, fingerprints, locsim static.
locd_add_test(sim_radio_test SOURCES core/sim_radio_test.cc LIBS locd_sim)
locd_add_test(wifi_bias_test SOURCES core/wifi_bias_test.cc LIBS locd_sim)
locd_add_test(pf_wifi_test SOURCES core/pf_wifi_test.cc LIBS locd_sim)
# Estimator state snapshots of every filter kind, over the RFID and Wi-Fi scenarios.
locd_add_test(core_estimator_state_test SOURCES core/estimator_state_test.cc LIBS locd_sim)
locd_add_test(core_device_config_test SOURCES core/device_config_test.cc LIBS locd_filters)
# The absolute pose fix: validation, the update, every filter kind (tests/core/scenario_run.h).
locd_add_test(core_pose_fix_test SOURCES core/pose_fix_test.cc LIBS locd_sim)
