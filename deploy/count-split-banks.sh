#!/usr/bin/env bash
# How long a simulated fleet's cekf_mh banks stay split (docs/performance.md, "The vehicles'
# default"): starts an ephemeral locd on loopback, streams `locctl simulate` vehicles with
# VEHICLE_FILTER (default the server's, cekf_mh) and, every second, counts with `locctl list` the
# devices whose pose reason says "N heading hypotheses" (a split bank) and their statuses.
#
#   deploy/count-split-banks.sh                 # 200 vehicles, 30 s
#   VEHICLES=1000 DURATION=20 deploy/count-split-banks.sh
#
# Environment: LOCD_BUILD_DIR (default build), VEHICLES, DURATION, VEHICLE_FILTER. Stops by itself.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
VEHICLES=${VEHICLES:-200}
DURATION=${DURATION:-30}
. deploy/lib.sh
for b in "$BUILD/server/locd" "$BUILD/clients/locctl"; do
  [ -x "$b" ] || { echo "count-split-banks: $b not built" >&2; exit 1; }
done
OUT=$(mktemp -d)
port=$(free_port)
"$BUILD/server/locd" --listen "127.0.0.1:$port" --insecure-dev --ephemeral --log-level warn > "$OUT/locd.log" 2>&1 &
pid=$!
trap 'kill "$pid" 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$OUT"' EXIT
wait_port "$port" || { echo "count-split-banks: locd did not start" >&2; cat "$OUT/locd.log" >&2; exit 1; }
site=tenants/split/sites/s
"$BUILD/clients/locctl" --server "127.0.0.1:$port" --json simulate --vehicles "$VEHICLES" --duration "$DURATION" \
  --site "$site" --keep "${VEHICLE_FILTER_ARGS[@]}" > "$OUT/sim.json" &
sim=$!
echo "| s after the start | devices | split banks | statuses |"
echo "|---|---|---|---|"
for i in $(seq 1 "$((DURATION - 1))"); do
  sleep 1
  "$BUILD/clients/locctl" --server "127.0.0.1:$port" --json list "$site" 2> /dev/null | "$PY" -c '
import json, sys
poses = json.load(sys.stdin).get("poses", [])
split = sum(1 for p in poses if "heading hypotheses" in p.get("reason", ""))
st = {}
for p in poses:
    s = p.get("status", "?").replace("TRACK_STATUS_", "").lower()
    st[s] = st.get(s, 0) + 1
print(f"| {sys.argv[1]} | {len(poses)} | {split} | {st} |")' "$i" || echo "| $i | (list failed) | | |"
done
wait "$sim"
