#!/usr/bin/env bash
# CPU profile of a loaded daemon (docs/performance.md quotes its figures): starts locd, drives a
# `locctl simulate` fleet into it and records `perf record -g` of locd for PERF_SECONDS in the
# middle of the run, then prints the total samples and the top symbols (by library and symbol).
#
#   deploy/profile-ingest.sh                                  # ephemeral, 1500 vehicles (saturation)
#   STATE=durable deploy/profile-ingest.sh                    # --data-dir DIR --sync always
#   VEHICLES=200 WATCHERS=100 deploy/profile-ingest.sh        # with 100 stalled watchers
#   VEHICLES=200 deploy/profile-ingest.sh                     # ... and without, to compare
#
# Environment: LOCD_BUILD_DIR (default build), VEHICLE_FILTER (deploy/lib.sh), STATE (ephemeral | durable), VEHICLES (1500),
# WATCHERS (0: extra watchers that never read), DURATION (16 s), PERF_SECONDS (10), TOP (30),
# OUT (/tmp/locd-profile). Needs `perf` (Debian linux-perf). Loopback only.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
STATE=${STATE:-ephemeral}
VEHICLES=${VEHICLES:-1500}
WATCHERS=${WATCHERS:-0}
DURATION=${DURATION:-16}
PERF_SECONDS=${PERF_SECONDS:-10}
TOP=${TOP:-30}
OUT=${OUT:-/tmp/locd-profile}
. deploy/lib.sh
command -v perf >/dev/null || { echo "profile-ingest: perf not found (apt-get install linux-perf)" >&2; exit 1; }
for b in "$BUILD/server/locd" "$BUILD/clients/locctl"; do
  [ -x "$b" ] || { echo "profile-ingest: $b not built" >&2; exit 1; }
done
mkdir -p "$OUT"
rm -rf "$OUT/data"
case $STATE in
  ephemeral) state=(--ephemeral) ;;
  durable) state=(--data-dir "$OUT/data" --sync always) ;;
  *) echo "profile-ingest: STATE must be ephemeral or durable, not '$STATE'" >&2; exit 2 ;;
esac
port=$(free_port)
"$BUILD/server/locd" --listen "127.0.0.1:$port" --insecure-dev --log-level warn "${state[@]}" > "$OUT/locd.log" 2>&1 &
pid=$!
trap 'kill $pid 2>/dev/null || true; wait 2>/dev/null || true' EXIT
wait_port "$port" || { echo "profile-ingest: locd did not start" >&2; cat "$OUT/locd.log" >&2; exit 1; }
args=(--duration "$DURATION" --streams 4)
[ "$WATCHERS" -gt 0 ] && args+=(--extra-watchers "$WATCHERS")
# Past one tenant's 500 k events/s quota, split the fleet over two tenants.
tenants=1
[ $((VEHICLES * 383)) -gt 450000 ] && tenants=2
simulate_tenants "$BUILD/clients/locctl" "$port" "$tenants" "$VEHICLES" prof "$OUT/sim" "${args[@]}"
sims=("${SIM_PIDS[@]}")
sleep $(((DURATION - PERF_SECONDS) / 2))
perf record -F 999 -g -p "$pid" -o "$OUT/perf.data" -- sleep "$PERF_SECONDS" > /dev/null 2>&1
for s in "${sims[@]}"; do wait "$s" || true; done
echo "# locd profile: $STATE, $VEHICLES vehicles ($tenants tenant(s)), $WATCHERS stalled watchers, ${PERF_SECONDS} s of perf at 999 Hz, $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
"$PY" - "$OUT"/sim_*.json <<'EOF'
import json, sys
runs = [json.load(open(f)) for f in sys.argv[1:]]
print(f"acked events/s: {sum(r['acked_events_per_s'] for r in runs):,.0f} of {sum(r['offered_events_per_s'] for r in runs):,.0f} offered")
EOF
perf report -i "$OUT/perf.data" --no-children -g none --sort dso,sym 2>/dev/null | grep -E '^# (Samples|Event count)'
perf report -i "$OUT/perf.data" --no-children -g none --sort dso 2>/dev/null | grep '%' | head -8
perf report -i "$OUT/perf.data" --no-children -g none --sort dso,sym 2>/dev/null | grep '%' | head -"$TOP" | cut -c1-160
echo "perf data: $OUT/perf.data"
