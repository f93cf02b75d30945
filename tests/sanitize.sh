#!/usr/bin/env bash
# Builds the whole tree with AddressSanitizer + UndefinedBehaviorSanitizer into
# ${LOCD_ASAN_BUILD_DIR:-build-asan} and runs every test (ctest) under them.
#
# Any ASan report (heap/stack overflow, use after free, leak at exit) or UBSan report (signed
# overflow, bad shift, misaligned or null access, invalid enum/bool load, float-cast overflow)
# aborts the test that hit it, so ctest fails. Benchmarks are not built (not tests).
#
#   tests/sanitize.sh                 # configure, build (-j$(nproc)), run ctest
#   LOCD_JOBS=2 NICE=10 tests/sanitize.sh
#   tests/sanitize.sh -R server_      # extra arguments go to ctest
#
# The compiler is the default one (g++); CXX=clang++-14 works too.
set -euo pipefail
cd "$(dirname "$0")/.."
deploy/install-deps.sh
dir=${LOCD_ASAN_BUILD_DIR:-build-asan}
jobs=${LOCD_JOBS:-$(nproc)}
nice_cmd=(nice -n "${NICE:-0}")
san="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DLOCD_BUILD_BENCHMARKS=OFF \
  -DCMAKE_CXX_FLAGS="$san" -DCMAKE_EXE_LINKER_FLAGS="$san" -DCMAKE_SHARED_LINKER_FLAGS="$san" >/dev/null
"${nice_cmd[@]}" cmake --build "$dir" -j"$jobs"
# detect_leaks: leaks at process exit fail the test; abort_on_error gives a core-style exit code.
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
"${nice_cmd[@]}" ctest --test-dir "$dir" --output-on-failure -j"$jobs" "$@"
