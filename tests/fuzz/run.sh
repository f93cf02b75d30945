#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz) with clang-14 into ${LOCD_FUZZ_BUILD_DIR:-build-fuzz}
# and runs each one over its seed corpus (tests/fuzz/corpus/<target>), failing on any finding.
#
#   tests/fuzz/run.sh                       # short run (CI): FUZZ_TIME seconds per target (default 4)
#   FUZZ_TIME=600 tests/fuzz/run.sh         # 10 minutes per target
#   FUZZ_RUNS=10000000 tests/fuzz/run.sh    # 10 M executions per target (docs/testing.md)
#   tests/fuzz/run.sh site_map ingest_batch # some targets only
#   tests/fuzz/run.sh --build-only
#   tests/fuzz/run.sh --seeds               # regenerate the binary seeds (proto bytes) in the repo
#
# Environment: FUZZ_JOBS (build jobs, default nproc), NICE (niceness of build and runs,
# default 0), FUZZ_FORK (libFuzzer -fork=N: N worker processes per target; default in-process),
# FUZZ_MAX_LEN (default 16384 bytes). New inputs found go to the build dir
# (<build>/fuzz-corpus/<target>), crashes to <build>/fuzz-artifacts/; a crashing input belongs
# in tests/fuzz/corpus/<target>/ together with its fix and a regression test.
# A table of executions, exec/s, coverage and new units per target ends the output.
set -euo pipefail
cd "$(dirname "$0")/../.."
src=$PWD
dir=${LOCD_FUZZ_BUILD_DIR:-build-fuzz}
jobs=${FUZZ_JOBS:-$(nproc)}
nice_cmd=(nice -n "${NICE:-0}")
all=(ingest_batch log_record event_log scenario apply_file site_map filter_events)

build_only=0 seeds=0 targets=()
for a in "$@"; do
  case "$a" in
    --build-only) build_only=1 ;;
    --seeds) seeds=1 ;;
    -h|--help) sed -n '2,18p' "$0"; exit 0 ;;
    *) targets+=("$a") ;;
  esac
done
((${#targets[@]})) || targets=("${all[@]}")

command -v clang++-14 >/dev/null || {
  echo "fuzz: clang++-14 missing (deploy/install-deps.sh installs clang-14 and libclang-rt-14-dev)" >&2
  exit 2
}
cmake -S . -B "$dir" -DCMAKE_CXX_COMPILER=clang++-14 -DLOCD_FUZZ=ON -DLOCD_BUILD_TESTS=OFF \
  -DLOCD_BUILD_BENCHMARKS=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
"${nice_cmd[@]}" cmake --build "$dir" --target locd_fuzzers -j"$jobs"
if ((seeds)); then
  "$dir/tests/fuzz/fuzz_seeds" tests/fuzz/corpus
  echo "fuzz: seeds written to tests/fuzz/corpus"
  exit 0
fi
((build_only)) && exit 0

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
limit=(-max_total_time="${FUZZ_TIME:-4}")
[ -n "${FUZZ_RUNS:-}" ] && limit=(-runs="$FUZZ_RUNS")
[ -n "${FUZZ_FORK:-}" ] && limit+=(-fork="$FUZZ_FORK" -ignore_crashes=0)
mkdir -p "$dir/fuzz-artifacts" "$dir/fuzz-logs"
summary=() failed=0
for t in "${targets[@]}"; do
  bin="$dir/tests/fuzz/${t}_fuzzer"
  [ -x "$bin" ] || { echo "fuzz: no target '$t' (one of: ${all[*]})" >&2; exit 2; }
  work="$dir/fuzz-corpus/$t"
  mkdir -p "$work"
  log="$dir/fuzz-logs/$t.log"
  echo "fuzz: $t ${limit[*]}" >&2
  start=$(date +%s)
  rc=0
  "${nice_cmd[@]}" "$bin" "${limit[@]}" \
    -max_len="${FUZZ_MAX_LEN:-16384}" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$dir/fuzz-artifacts/$t-" "$work" "$src/tests/fuzz/corpus/$t" >"$log" 2>&1 || rc=$?
  secs=$(($(date +%s) - start))
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | tail -1 | grep -o '[0-9]*$' || true)
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | tail -1 | grep -o '[0-9]*$' || true)
  if [ -z "$execs" ]; then  # -fork=N prints no final stats: its total, and the rate over the wall time
    execs=$(grep -o 'fuzzed for [0-9]* iterations' "$log" | tail -1 | grep -o '[0-9]*' || true)
    [ -n "$execs" ] && ((secs > 0)) && rate=$((execs / secs))
  fi
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*$' || true)
  ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*$' || true)
  corpus=$(find "$work" -type f | wc -l)
  status=ok
  if ((rc)); then
    status="FAILED (exit $rc, $log)"
    failed=1
    grep -E 'ERROR: |FUZZ_CHECK|runtime error|SUMMARY|Test unit written' "$log" | head -20 >&2 || true
  fi
  summary+=("$(printf '%-13s %12s %9s %7s %7s %8s %6ss  %s' "$t" "${execs:-?}" "${rate:-?}" "${cov:-?}" "${ft:-?}" "$corpus" "$secs" "$status")")
done
printf '%-13s %12s %9s %7s %7s %8s %7s  %s\n' target execs exec/s cov ft corpus time status
printf '%s\n' "${summary[@]}"
exit $failed
