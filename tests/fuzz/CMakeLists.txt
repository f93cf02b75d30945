# libFuzzer targets (docs/testing.md "Fuzzing"). Built only with -DLOCD_FUZZ=ON and clang
# (tests/fuzz/instrument.cmake instruments every target); tests/fuzz/run.sh configures,
# builds and runs them. Seed corpora: tests/fuzz/corpus/<target>/ (binary seeds made by
# fuzz_seeds, see run.sh --seeds).

# locd_fuzz_site: the store-less site of the ingest and log-record targets (fuzz_util.h).
add_library(locd_fuzz_site STATIC fuzz_site.cc)
target_link_libraries(locd_fuzz_site PUBLIC locd_server)

# locd_add_fuzzer(NAME LIBS...): NAME from NAME.cc, with libFuzzer's main.
function(locd_add_fuzzer name)
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE ${ARGN} locd_warnings)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  list(APPEND LOCD_FUZZERS ${name})
  set(LOCD_FUZZERS ${LOCD_FUZZERS} PARENT_SCOPE)
endfunction()

set(LOCD_FUZZERS)
locd_add_fuzzer(ingest_batch_fuzzer locd_fuzz_site)
locd_add_fuzzer(log_record_fuzzer locd_fuzz_site locd_filters)
locd_add_fuzzer(event_log_fuzzer locd_sim_base)
locd_add_fuzzer(scenario_fuzzer locd_sim_base)
locd_add_fuzzer(apply_file_fuzzer locd_client)
locd_add_fuzzer(site_map_fuzzer locd_convert)

# fuzz_seeds DIR: writes the binary seeds (proto bytes) of the ingest_batch, log_record and
# site_map corpora from real inputs (the shipped scenarios, deploy/examples/warehouse.yaml).
add_executable(fuzz_seeds fuzz_seeds.cc)
target_link_libraries(fuzz_seeds PRIVATE locd_fuzz_site locd_sim_base locd_client locd_warnings)
target_compile_definitions(fuzz_seeds PRIVATE LOCD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_custom_target(locd_fuzzers DEPENDS ${LOCD_FUZZERS} fuzz_seeds)
