# Included from the top-level CMakeLists.txt when LOCD_FUZZ is ON, before any target exists:
# compiles every target with libFuzzer's coverage instrumentation (fuzzer-no-link) and
# ASan + UBSan, and links every binary with the sanitizer runtimes. The fuzz executables add
# -fsanitize=fuzzer (libFuzzer's main) in tests/fuzz/CMakeLists.txt.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "LOCD_FUZZ=ON needs clang (libFuzzer), e.g. -DCMAKE_CXX_COMPILER=clang++-14; "
                      "got ${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER}")
endif()
# UB is fatal (a finding, not a log line).
set(LOCD_SANITIZE_FLAGS -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
add_compile_options(-fsanitize=fuzzer-no-link ${LOCD_SANITIZE_FLAGS})
add_link_options(${LOCD_SANITIZE_FLAGS})
