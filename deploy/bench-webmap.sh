#!/usr/bin/env bash
# Web map frame times with a large fleet (docs/performance.md, "Web map"): one locd, `locctl
# simulate` streaming HANDHELDS handhelds (IMU 10 Hz + Wi-Fi 1 Hz: a pose per device every 100 ms)
# and VEHICLES vehicles, and the map open in headless chromium (tests/web/bench_webmap.js) on the
# live SSE stream at maxRateHz=10. Prints requestAnimationFrame intervals and draw() durations
# (median, p95, p99) over DURATION seconds, and the poses the page received per second.
#
#   deploy/bench-webmap.sh                       # 1000 handhelds, 20 s
#   HANDHELDS=500 VEHICLES=100 DURATION=30 deploy/bench-webmap.sh
#   OPTIONS='{"trailWidth":1.5}' deploy/bench-webmap.sh   # renderer switches (app.js OPT)
#
#   SERVER_CPUS=0 BROWSER_CPUS=1 deploy/bench-webmap.sh   # locd + generator on CPU 0, chromium on CPU 1
#
# Environment: LOCD_BUILD_DIR (default build), HANDHELDS, VEHICLES, DURATION, WARMUP, OPTIONS, OUT,
# SERVER_CPUS / BROWSER_CPUS (taskset CPU lists: the browser's CPU apart from the daemon's).
# Everything listens on 127.0.0.1 only and stops by itself. Headless chromium rasterizes in
# software on the CPU the daemon and the load generator share: a pessimistic bound.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
HANDHELDS=${HANDHELDS:-1000}
VEHICLES=${VEHICLES:-0}
DURATION=${DURATION:-20}
WARMUP=${WARMUP:-5}
OPTIONS=${OPTIONS:-"{}"}
OUT=${OUT:-/tmp/locd-bench-webmap}
LOCD=$BUILD/server/locd
LOCCTL=$BUILD/clients/locctl
. deploy/lib.sh
for b in "$LOCD" "$LOCCTL"; do
  [ -x "$b" ] || { echo "bench-webmap: $b not built (cmake --build $BUILD --target locd locctl)" >&2; exit 1; }
done
mkdir -p "$OUT"
server_pin=() browser_pin=()
[ -n "${SERVER_CPUS:-}" ] && server_pin=(taskset -c "$SERVER_CPUS")
[ -n "${BROWSER_CPUS:-}" ] && browser_pin=(taskset -c "$BROWSER_CPUS")

PORT=$(free_port)
HTTP=$(free_port)
KEY="locd_bench_$(od -An -N12 -tx1 /dev/urandom | tr -d ' \n')"
"${server_pin[@]}" "$LOCD" --listen "127.0.0.1:$PORT" --http-listen "127.0.0.1:$HTTP" --admin-key "$KEY" --ephemeral --log-level warn \
  > "$OUT/locd.log" 2>&1 &
LOCD_PID=$!
SIM_PID=
cleanup() {
  [ -n "$SIM_PID" ] && kill "$SIM_PID" 2>/dev/null
  kill "$LOCD_PID" 2>/dev/null || true
  wait 2>/dev/null || true
}
trap cleanup EXIT
wait_port "$PORT" && wait_port "$HTTP" || { echo "bench-webmap: locd did not start" >&2; cat "$OUT/locd.log" >&2; exit 1; }

SITE=tenants/bench/sites/fleet
# Provision first (the page lists the devices), then stream for the whole measurement.
"$LOCCTL" --server "127.0.0.1:$PORT" --key "$KEY" simulate --handhelds "$HANDHELDS" --vehicles "$VEHICLES" \
  --duration 0 --tenant bench --site "$SITE" --keep > "$OUT/provision.log" 2>&1
"${server_pin[@]}" "$LOCCTL" --server "127.0.0.1:$PORT" --key "$KEY" --json simulate --handhelds "$HANDHELDS" --vehicles "$VEHICLES" \
  --duration $((DURATION + WARMUP + 120)) --tenant bench --site "$SITE" --no-provision > "$OUT/simulate.json" 2>"$OUT/simulate.log" &
SIM_PID=$!

echo "# Web map frame times, $(date -u +%Y-%m-%dT%H:%M:%SZ), $(nproc) cores (load average $(cut -d' ' -f1-3 /proc/loadavg))${SERVER_CPUS:+, locd + generator on CPU $SERVER_CPUS}${BROWSER_CPUS:+, chromium on CPU $BROWSER_CPUS}, $HANDHELDS handhelds + $VEHICLES vehicles, ${DURATION} s"
# The key goes in the URL fragment, which the browser never sends to the server.
"${browser_pin[@]}" tests/web/run.sh bench_webmap.js --url "http://127.0.0.1:$HTTP/#key=$KEY&site=$SITE" \
  --devices $((HANDHELDS + VEHICLES)) --seconds "$DURATION" --warmup "$WARMUP" --screenshot "$OUT/webmap.png" --options "$OPTIONS" \
  | tee "$OUT/webmap.json"
"$PY" - "$OUT/webmap.json" <<'PYEOF'
import json, sys
d = json.load(open(sys.argv[1]))
r, w = d["raf"], d["draw"]
print()
print("| devices shown | poses received /s | conflated (stream total) | frames | rAF interval median / p95 / p99 ms | draw() median / p95 / p99 ms | stream parsing ms/s |")
print("|---|---|---|---|---|---|---|")
print(f"| {d['devices']} | {d['posesPerS']:.0f} | {d['conflatedTotal']:.0f} | {r['n']} | {r['median']:.1f} / {r['p95']:.1f} / {r['p99']:.1f} | "
      f"{w['median']:.1f} / {w['p95']:.1f} / {w['p99']:.1f} | {d['streamMsPerS']:.0f} |")
PYEOF
echo "load average at the end: $(cut -d' ' -f1-3 /proc/loadavg)"
