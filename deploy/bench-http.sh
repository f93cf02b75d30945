#!/usr/bin/env bash
# HTTP/JSON API against gRPC in the same run (docs/performance.md "HTTP/JSON API"): ListPoses of
# a 1000-device site over gRPC and over HTTP, then live delivery to N gRPC Watch streams and N
# SSE streams. Prints a Markdown table and the HTTP/gRPC and SSE/Watch ratios.
#
#   deploy/bench-http.sh                                    # 1000 devices, 3 s per run
#   DEVICES=5000 SECONDS_PER_RUN=5 WATCHERS=20 deploy/bench-http.sh
#
# Environment: LOCD_BUILD_DIR (default build), DEVICES, SECONDS_PER_RUN, CLIENTS, WATCHERS,
# ROUNDS_HZ. In-process daemon on 127.0.0.1; stops by itself.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
BIN=$BUILD/tests/http_bench
[ -x "$BIN" ] || { echo "bench-http: $BIN not built (cmake --build $BUILD --target http_bench)" >&2; exit 1; }
exec "$BIN" --devices "${DEVICES:-1000}" --seconds "${SECONDS_PER_RUN:-3}" --clients "${CLIENTS:-2}" \
  --watchers "${WATCHERS:-10}" --rounds-hz "${ROUNDS_HZ:-10}" 2> >(grep -v '^\[20' >&2)
