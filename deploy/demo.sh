#!/usr/bin/env bash
# The main job: builds locd (installing missing Debian packages) and starts the daemon with
# its embedded demo (a demo tenant and site and a simulated fleet streaming over loopback) and
# the live web map on http://127.0.0.1:9464/ (the banner prints the URL to open, key included
# in its #fragment). Extra arguments are passed to locd, e.g. deploy/demo.sh --listen
# 127.0.0.1:50051; --http-listen HOST:PORT (or LOCD_HTTP_LISTEN) moves the map and /metrics.
set -euo pipefail
cd "$(dirname "$0")/.."
deploy/build.sh
http=()
# The map's default port unless the caller chose one (a later --http-listen wins anyway).
if [ -z "${LOCD_HTTP_LISTEN:-}" ]; then http=(--http-listen 127.0.0.1:9464); fi
exec "${LOCD_BUILD_DIR:-build}/server/locd" --demo "${http[@]}" "$@"
