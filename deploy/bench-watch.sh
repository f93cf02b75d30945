#!/usr/bin/env bash
# Watch fan-out cost (docs/performance.md, "Watch fan-out"): one locd, the same fleet streamed
# four times into fresh sites — no extra watchers, N watchers that never read (stalled
# subscribers: their HTTP/2 window fills and every later pose waits in the hub), N watchers that
# read everything, and no watchers again (the noise of the machine). Prints the daemon's CPU per
# acknowledged event and the ack latency of each run, and the ratios to the first baseline: over
# the whole run (provisioning, the watchers' setup and first sends, teardown included) and in a
# steady window (25 %–85 % of the run: the cost per event while the fleet streams).
#
#   deploy/bench-watch.sh                         # 200 vehicles, 100 watchers, 10 s per run
#   VEHICLES=500 WATCHERS=100 DURATION=20 deploy/bench-watch.sh
#
# Environment: LOCD_BUILD_DIR (default build), VEHICLES, WATCHERS, DURATION, STREAMS, OUT.
# Everything listens on 127.0.0.1 only and stops by itself.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
VEHICLES=${VEHICLES:-200}
WATCHERS=${WATCHERS:-100}
DURATION=${DURATION:-10}
STREAMS=${STREAMS:-4}
OUT=${OUT:-/tmp/locd-bench-watch}
LOCD=$BUILD/server/locd
LOCCTL=$BUILD/clients/locctl
PY=/usr/bin/python3
[ -x "$PY" ] || PY=python3
for b in "$LOCD" "$LOCCTL"; do
  [ -x "$b" ] || { echo "bench-watch: $b not built (cmake --build $BUILD --target locd locctl)" >&2; exit 1; }
done
mkdir -p "$OUT"

free_port() { "$PY" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
cpu_s() { awk -v hz="$(getconf CLK_TCK)" '{print ($14 + $15) / hz}' "/proc/$1/stat"; }
wait_port() { for _ in $(seq 100); do (echo > "/dev/tcp/127.0.0.1/$1") 2>/dev/null && return 0; sleep 0.1; done; return 1; }

PORT=$(free_port)
"$LOCD" --listen "127.0.0.1:$PORT" --insecure-dev --ephemeral --log-level warn > "$OUT/locd.log" 2>&1 &
LOCD_PID=$!
trap 'kill $LOCD_PID 2>/dev/null || true; wait 2>/dev/null || true' EXIT
wait_port "$PORT" || { echo "bench-watch: locd did not start" >&2; cat "$OUT/locd.log" >&2; exit 1; }

echo "# Watch fan-out, $(date -u +%Y-%m-%dT%H:%M:%SZ), $(nproc) cores, $VEHICLES vehicles, ${DURATION}s per run, $WATCHERS watchers"
echo
echo "| run | acked ev/s | locd CPU µs/event, whole run | ratio | steady window µs/event | ratio | ack p50/p99 ms | p99 ratio | updates to the watchers |"
echo "|---|---|---|---|---|---|---|---|---|"
i=0
for mode in none stalled reading none; do
  i=$((i + 1))
  args=()
  case $mode in
    stalled) args=(--extra-watchers "$WATCHERS") ;;
    reading) args=(--extra-watchers "$WATCHERS" --extra-watchers-read) ;;
  esac
  c0=$(cpu_s "$LOCD_PID")
  "$LOCCTL" --server "127.0.0.1:$PORT" --json simulate --vehicles "$VEHICLES" --duration "$DURATION" \
    --streams "$STREAMS" --tenant bench --site "tenants/bench/sites/w$i" "${args[@]}" > "$OUT/run$i.json" &
  sim=$!
  # The steady window: from a quarter of the run to 85 % of it, past provisioning and the
  # watchers' first sends (a stalled watcher's window fills then), before the streams end.
  sleep "$("$PY" -c "print($DURATION * 0.25)")"
  ca=$(cpu_s "$LOCD_PID"); ta=$(date +%s.%N)
  sleep "$("$PY" -c "print($DURATION * 0.6)")"
  cb=$(cpu_s "$LOCD_PID"); tb=$(date +%s.%N)
  wait "$sim"
  c1=$(cpu_s "$LOCD_PID")
  "$PY" - "$OUT/run$i.json" "$mode" "$c0" "$c1" "$OUT/base.json" "$ca" "$cb" "$ta" "$tb" <<'EOF'
import json, os, sys
d = json.load(open(sys.argv[1])); mode = sys.argv[2]
cpu = float(sys.argv[4]) - float(sys.argv[3])
events = d["events_accepted"] + d["duplicates"] + d["refused"]
us = 1e6 * cpu / max(events, 1)
# Steady state: locd's CPU in the window over the events of the window at the run's acked rate.
steady = 1e6 * (float(sys.argv[7]) - float(sys.argv[6])) / max(d["acked_events_per_s"] * (float(sys.argv[9]) - float(sys.argv[8])), 1)
p50, p99 = d["ack_latency_ms"]["p50"], d["ack_latency_ms"]["p99"]
base_path = sys.argv[5]
if not os.path.exists(base_path):
    json.dump({"us": us, "steady": steady, "p99": p99}, open(base_path, "w"))
b = json.load(open(base_path))
label = {"none": "no watchers", "stalled": "stalled watchers", "reading": "reading watchers"}[mode]
print(f"| {label} | {d['acked_events_per_s']:,.0f} | {us:.2f} | {us / b['us']:.2f} | {steady:.2f} | {steady / b['steady']:.2f} | "
      f"{p50:.1f} / {p99:.1f} | {p99 / b['p99']:.2f} | {d.get('extra_watcher_updates', 0):,} |")
EOF
done
rm -f "$OUT/base.json"
echo
echo "raw JSON: $OUT"
