# Google Benchmark program for the Wi-Fi filter (paper 2). Not run by ctest.
# Included from tests/bench.cmake; paths relative to tests/.
add_executable(wifi_bench bench/wifi_bench.cc)
target_link_libraries(wifi_bench PRIVATE locd_filters benchmark::benchmark locd_warnings)
