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
#   LOCD_ASAN_TARGETS="sim_event_log_test apply_file_test" tests/sanitize.sh
#                                     # build and run only these test binaries (quick check)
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
# detect_leaks: leaks at process exit fail the test; abort_on_error gives a core-style exit code.
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
# Leaks in third-party libraries at exit, each explained in the file (none of locd's own).
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/tests/lsan.supp:print_suppressions=0}
if [ -n "${LOCD_ASAN_TARGETS:-}" ]; then
  read -ra targets <<<"$LOCD_ASAN_TARGETS"
  "${nice_cmd[@]}" cmake --build "$dir" -j"$jobs" --target "${targets[@]}"
  status=0
  for t in "${targets[@]}"; do
    [ -x "$dir/tests/$t" ] || { echo "sanitize: no test binary '$t'" >&2; exit 2; }
    (cd "$dir/tests" && "${nice_cmd[@]}" "./$t" "$@") || { echo "sanitize: $t FAILED" >&2; status=1; }
  done
  exit $status
fi
"${nice_cmd[@]}" cmake --build "$dir" -j"$jobs"
"${nice_cmd[@]}" ctest --test-dir "$dir" --output-on-failure -j"$jobs" "$@"
