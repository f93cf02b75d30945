# libFuzzer targets (docs/testing.md "Fuzzing"). Built only with -DLOCD_FUZZ=ON and clang
# (tests/fuzz/instrument.cmake instruments every target); tests/fuzz/run.sh configures,
# builds and runs them. Seed corpora: tests/fuzz/corpus/<target>/ (binary seeds made by
# fuzz_seeds: run.sh --seeds). The target list: tests/fuzz/targets.cmake.
include(${CMAKE_CURRENT_SOURCE_DIR}/targets.cmake)

# locd_fuzz_site: the store-less site of the ingest and log-record targets (fuzz_util.h).
add_library(locd_fuzz_site STATIC fuzz_site.cc)
target_link_libraries(locd_fuzz_site PUBLIC locd_server)

add_custom_target(locd_fuzzers)

# locd_add_fuzzer(NAME LIBS...): NAME_fuzzer from NAME_fuzzer.cc, with libFuzzer's main.
function(locd_add_fuzzer name)
  add_executable(${name}_fuzzer ${name}_fuzzer.cc)
  target_link_libraries(${name}_fuzzer PRIVATE ${ARGN} locd_warnings)
  target_link_options(${name}_fuzzer PRIVATE -fsanitize=fuzzer)
  add_dependencies(locd_fuzzers ${name}_fuzzer)
endfunction()
locd_for_each_fuzz_target(locd_add_fuzzer locd_fuzz_site)

# fuzz_seeds DIR: writes the binary seeds (proto bytes) of the ingest_batch, log_record and
# site_map corpora from real inputs (the shipped scenarios, deploy/examples/warehouse.yaml).
add_executable(fuzz_seeds fuzz_seeds.cc)
target_link_libraries(fuzz_seeds PRIVATE locd_fuzz_site locd_sim_base locd_client locd_warnings)
target_compile_definitions(fuzz_seeds PRIVATE LOCD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(locd_fuzzers fuzz_seeds)
