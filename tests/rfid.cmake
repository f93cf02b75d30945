# Tests of the RFID + odometry estimators (paper 1). Included from tests/CMakeLists.txt.
locd_add_test(rfid_models_test SOURCES core/rfid_models_test.cc LIBS locd_rfid)
locd_add_test(rfid_global_localization_test SOURCES core/rfid_global_localization_test.cc LIBS locd_rfid)
locd_add_test(rfid_cekf_test SOURCES core/rfid_cekf_test.cc LIBS locd_rfid)
locd_add_test(rfid_filters_test SOURCES core/rfid_filters_test.cc LIBS locd_rfid)
locd_add_test(rfid_cekf_ht_test SOURCES core/rfid_cekf_ht_test.cc LIBS locd_rfid)
locd_add_test(rfid_cekf_mh_test SOURCES core/rfid_cekf_mh_test.cc LIBS locd_rfid locd_filters)
