# The fuzz targets (tests/fuzz, docs/testing.md) as corpus replays in the normal build: each
# <target>_fuzzer.cc linked with corpus_main.cc instead of libFuzzer, one ctest test per target
# over tests/fuzz/corpus/<target> (seeds and past crashes). The libFuzzer build itself is
# tests/fuzz/CMakeLists.txt (-DLOCD_FUZZ=ON, clang, tests/fuzz/run.sh).
include(${CMAKE_CURRENT_SOURCE_DIR}/fuzz/targets.cmake)

function(locd_add_corpus_replay target)
  set(exe fuzz_${target}_replay)
  add_executable(${exe} fuzz/${target}_fuzzer.cc fuzz/corpus_main.cc)
  target_link_libraries(${exe} PRIVATE ${ARGN} locd_warnings)
  add_test(NAME fuzz_corpus_${target} COMMAND ${exe} ${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/${target})
  set_tests_properties(fuzz_corpus_${target} PROPERTIES TIMEOUT 300)
endfunction()

if(NOT LOCD_FUZZ)
  add_library(locd_fuzz_site_replay STATIC fuzz/fuzz_site.cc)
  target_link_libraries(locd_fuzz_site_replay PUBLIC locd_server)
  locd_for_each_fuzz_target(locd_add_corpus_replay locd_fuzz_site_replay)
endif()
