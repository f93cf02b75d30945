# The fuzz targets and what each links, listed once for the libFuzzer build
# (tests/fuzz/CMakeLists.txt) and the corpus replays of the normal build (tests/fuzz.cmake):
# calls FN(TARGET LIBS...) for each; SITE is the library holding tests/fuzz/fuzz_site.cc.
function(locd_for_each_fuzz_target fn site)
  cmake_language(CALL ${fn} ingest_batch ${site})
  cmake_language(CALL ${fn} log_record ${site} locd_filters)
  cmake_language(CALL ${fn} event_log locd_sim_base)
  cmake_language(CALL ${fn} scenario locd_sim_base)
  cmake_language(CALL ${fn} apply_file locd_client)
  cmake_language(CALL ${fn} site_map locd_convert)
  cmake_language(CALL ${fn} filter_events locd_filters)
endfunction()
