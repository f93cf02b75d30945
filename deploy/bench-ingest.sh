#!/usr/bin/env bash
# Daemon ingest figures (docs/performance.md, "Daemon ingest"): starts locd and the bare gRPC
# sink on loopback and runs `locctl simulate` against both in the same run, then measures the
# resident memory per device of each filter kind. Prints a Markdown summary; raw JSON stays in
# $OUT (default /tmp/locd-bench-ingest).
#
#   deploy/bench-ingest.sh                      # 100 and 1000 vehicles, 10 s each
#   DEVICES="100" DURATION=5 deploy/bench-ingest.sh
#   MEM_DEVICES=200 deploy/bench-ingest.sh      # devices per filter kind for the RSS figures
#   VEHICLE_FILTER=cekf deploy/bench-ingest.sh  # the vehicles' filter (default: the server's, cekf_mh)
#   WARMUP=10 deploy/bench-ingest.sh            # steady state: the first 10 s (the fleet's start-up) not counted
#
#   LOCD_STATE="--data-dir DIR --sync always" deploy/bench-ingest.sh   # durable (DIR is replaced)
#
# Environment: LOCD_BUILD_DIR (default build), LOCD_STATE, DEVICES, DURATION, WARMUP, STREAMS, VEHICLE_FILTER, MEM_DEVICES,
# SKIP_MEMORY=1. Everything listens on 127.0.0.1 only and stops by itself.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
DEVICES=${DEVICES:-"100 1000"}
DURATION=${DURATION:-10}
WARMUP=${WARMUP:-0}
STREAMS=${STREAMS:-4}
MEM_DEVICES=${MEM_DEVICES:-200}
OUT=${OUT:-/tmp/locd-bench-ingest}
LOCD=$BUILD/server/locd
LOCCTL=$BUILD/clients/locctl
SINK=$BUILD/clients/grpc_sink
. deploy/lib.sh
for b in "$LOCD" "$LOCCTL" "$SINK"; do
  [ -x "$b" ] || { echo "bench-ingest: $b not built (cmake --build $BUILD --target locd locctl grpc_sink)" >&2; exit 1; }
done
mkdir -p "$OUT"

rss_kb() { awk '/VmRSS/ {print $2}' "/proc/$1/status"; }

PIDS=()
cleanup() { for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT

start_locd() {
  LOCD_PORT=$(free_port)
  # LOCD_STATE: --ephemeral (default) or e.g. "--data-dir DIR --sync always" (a fresh DIR per start).
  local state=${LOCD_STATE:---ephemeral}
  if [[ "$state" == *--data-dir* ]]; then rm -rf "$OUT/data"; state="${state//DIR/$OUT/data}"; fi
  # shellcheck disable=SC2086
  "$LOCD" --listen "127.0.0.1:$LOCD_PORT" --insecure-dev --log-level warn $state "$@" > "$OUT/locd.log" 2>&1 &
  LOCD_PID=$!
  PIDS+=("$LOCD_PID")
  wait_port "$LOCD_PORT" || { echo "bench-ingest: locd did not start" >&2; cat "$OUT/locd.log" >&2; exit 1; }
}
stop_locd() { kill -TERM "$LOCD_PID"; wait "$LOCD_PID" || true; }

SINK_PORT=$(free_port)
"$SINK" --listen "127.0.0.1:$SINK_PORT" > "$OUT/sink.log" 2>&1 &
SINK_PID=$!
PIDS+=("$SINK_PID")
wait_port "$SINK_PORT"

echo "# Daemon ingest, $(date -u +%Y-%m-%dT%H:%M:%SZ), $(nproc) cores, duration ${DURATION}s after a ${WARMUP}s warm-up, ${STREAMS} streams, vehicle filter ${VEHICLE_FILTER:-(server default)}"
echo
echo "| devices | offered ev/s | locd acked ev/s | sink acked ev/s | ratio | locd ack p50/p99 ms | sink ack p50/p99 ms | ingest->watch p50/p99 ms | locd CPU % | generator CPU % (locd run) | max gen lag ms |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for n in $DEVICES; do
  start_locd
  c0=$(cpu_s "$LOCD_PID")
  t0=$(date +%s.%N)
  # locd's CPU from the end of the warm-up (approximately: provisioning comes before it).
  rm -f "$OUT/warm"
  if [ "$WARMUP" != 0 ]; then
    (sleep "$WARMUP"; echo "$(cpu_s "$LOCD_PID") $(date +%s.%N)" > "$OUT/warm") &
  fi
  "$LOCCTL" --server "127.0.0.1:$LOCD_PORT" --json simulate --vehicles "$n" --duration "$DURATION" \
    --warmup "$WARMUP" --streams "$STREAMS" --watch-latency "${VEHICLE_FILTER_ARGS[@]}" > "$OUT/locd_$n.json"
  t1=$(date +%s.%N)
  c1=$(cpu_s "$LOCD_PID")
  if [ -s "$OUT/warm" ]; then read -r c0 t0 < "$OUT/warm"; fi
  stop_locd
  locd_cpu=$("$PY" -c "print(round(100*($c1-$c0)/($t1-$t0)))")
  "$LOCCTL" --server "127.0.0.1:$SINK_PORT" --json simulate --vehicles "$n" --duration "$DURATION" \
    --warmup "$WARMUP" --streams "$STREAMS" --no-provision --site "tenants/bench/sites/sink-$n" > "$OUT/sink_$n.json"
  "$PY" - "$OUT/locd_$n.json" "$OUT/sink_$n.json" "$n" "$locd_cpu" <<'EOF'
import json, sys
d = json.load(open(sys.argv[1])); s = json.load(open(sys.argv[2]))
f = lambda x: f"{x:,.0f}"
lat = lambda j: f"{j['p50']:.1f} / {j['p99']:.1f}"
w = d.get("watch_latency_ms", {"p50": 0, "p99": 0})
print(f"| {sys.argv[3]} | {f(d['offered_events_per_s'])} | {f(d['acked_events_per_s'])} | {f(s['acked_events_per_s'])} | "
      f"{d['acked_events_per_s'] / s['acked_events_per_s']:.2f} | {lat(d['ack_latency_ms'])} | {lat(s['ack_latency_ms'])} | "
      f"{lat(w)} | {sys.argv[4]} | {d['generator_cpu_percent']:.0f} | {d['max_generator_lag_ms']:.0f} |")
EOF
done

if [ "${SKIP_MEMORY:-0}" != 1 ]; then
  echo
  echo "Resident memory per device (RSS delta of locd / $MEM_DEVICES devices): after creation, and after 5 s of streaming at native rates"
  echo
  echo "| filter | KiB/device created | KiB/device after 5 s |"
  echo "|---|---|---|"
  for spec in vehicle:cekf_mh vehicle:cekf_pass vehicle:cekf vehicle:qekf vehicle:odometry vehicle:pf:1000 vehicle:pf:100 handheld:ekf_wifi; do
    kind=${spec%%:*}; filter=${spec#*:}
    start_locd
    sleep 0.5
    r0=$(rss_kb "$LOCD_PID")
    if [ "$kind" = vehicle ]; then
      args=(--vehicles "$MEM_DEVICES" --handhelds 0 --vehicle-filter "$filter")
    else
      args=(--vehicles 0 --handhelds "$MEM_DEVICES" --handheld-filter "$filter")
    fi
    "$LOCCTL" --server "127.0.0.1:$LOCD_PORT" --json simulate "${args[@]}" --duration 0 --keep \
      --site tenants/mem/sites/m > /dev/null
    sleep 0.5
    r1=$(rss_kb "$LOCD_PID")
    "$LOCCTL" --server "127.0.0.1:$LOCD_PORT" --json simulate "${args[@]}" --duration 5 --keep --no-provision \
      --site tenants/mem/sites/m > "$OUT/mem_${filter//:/_}.json"
    sleep 0.5
    r2=$(rss_kb "$LOCD_PID")
    stop_locd
    "$PY" -c "print(f'| $filter ($kind) | {($r1-$r0)/$MEM_DEVICES:.1f} | {($r2-$r0)/$MEM_DEVICES:.1f} |')"
  done
fi
echo
echo "raw JSON: $OUT"
