#!/usr/bin/env bash
# Builds everything and runs every test (unit, scenario regression, end-to-end).
set -euo pipefail
cd "$(dirname "$0")/.."
deploy/build.sh
ctest --test-dir "${LOCD_BUILD_DIR:-build}" --output-on-failure -j"$(nproc)"
# The committed fuzz corpora are replayed by ctest above (fuzz_corpus_*). LOCD_CI_FUZZ=1 adds the
# short libFuzzer run of every target (tests/fuzz/run.sh: a second, clang-14 + ASan build in
# build-fuzz, then FUZZ_TIME seconds per target; docs/testing.md has its cost).
if [ "${LOCD_CI_FUZZ:-0}" = 1 ]; then
  tests/fuzz/run.sh
fi
