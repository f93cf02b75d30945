#!/usr/bin/env bash
# kill -9 harness (issue 6): the real `locd` with a data dir is killed at random moments while a
# client streams a recorded scenario and resends whatever was not acknowledged; every 5th
# restart is a graceful SIGTERM. At the end: zero acknowledged events lost (checked after every
# restart), zero applied twice (events_applied + rejected_by_filter == events), and the final
# pose, stats, whole trajectory and pose-at-time equal the offline replay to 1e-9 — for cekf,
# cekf_mh (the vehicles' default, with 20% missed reads),
# pf:200, ekf_wifi, pf_wifi:200 and pf_wifi:200:radio_map. The client paces its stream over the
# restarts and each kill waits (bounded) for batches in flight; the test counts the kills that
# met some and fails if fewer than half did.
# CI runs 4 cycles per filter (ctest); this runs as many as you ask.
#
#   deploy/crash-test.sh               # 100 cycles per filter, seed 1
#   CYCLES=20 SEED=5 deploy/crash-test.sh
#
# Environment: LOCD_BUILD_DIR (default build), CYCLES, SEED. Loopback only; bounded.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
BIN=$BUILD/tests/clients_e2e_determinism_test
[ -x "$BIN" ] || { echo "crash-test: $BIN not built (deploy/build.sh)" >&2; exit 1; }
start=$(date +%s)
LOCD_CRASH_CYCLES=${CYCLES:-100} LOCD_CRASH_SEED=${SEED:-1} \
  "$BIN" --gtest_filter='*KilledAndRestartedDaemonEndsInTheSameState*' 2>&1 | grep -vE '^\[ *(RUN|OK) *\]' 
echo "crash-test: ${CYCLES:-100} cycles per filter, seed ${SEED:-1}, $(( $(date +%s) - start )) s"
