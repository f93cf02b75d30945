#!/usr/bin/env bash
# Durable ingest against memory-only ingest, in the same run (docs/performance.md, "Durable
# ingest"): for each fleet size, ROUNDS rounds of the same `locctl simulate` load against a fresh
# `--ephemeral` daemon and against a fresh `--data-dir DIR --sync MODE` daemon, alternated so the
# machine's noise falls on both. Prints per round the acknowledged rate, the ack latency and
# locd's CPU per acknowledged event, and the durable/ephemeral ratios of the round; then the
# median ratio. Below saturation both acknowledge what is offered, so the figure that tells the
# cost of the log is the CPU per event (and the ack latency); at saturation it is the rate.
#
#   deploy/bench-durable.sh                                   # 300 and 1000 vehicles, 3 rounds, 10 s
#   DEVICES="300" ROUNDS=5 DURATION=10 deploy/bench-durable.sh
#   SYNC="interval:100" deploy/bench-durable.sh
#   DEVICES=1500 TENANTS=2 deploy/bench-durable.sh          # past one tenant's 500 k/s ingest quota
#
# Environment: LOCD_BUILD_DIR (default build), VEHICLE_FILTER (deploy/lib.sh), DEVICES, ROUNDS, DURATION, STREAMS, SYNC (default
# always), TENANTS (default 1: generators in parallel, one tenant each, sharing the vehicles),
# OUT (default /tmp/locd-bench-durable). Everything listens on 127.0.0.1 only.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
DEVICES=${DEVICES:-"300 1000"}
ROUNDS=${ROUNDS:-3}
DURATION=${DURATION:-10}
STREAMS=${STREAMS:-4}
SYNC=${SYNC:-always}
TENANTS=${TENANTS:-1}
OUT=${OUT:-/tmp/locd-bench-durable}
LOCD=$BUILD/server/locd
LOCCTL=$BUILD/clients/locctl
. deploy/lib.sh
for b in "$LOCD" "$LOCCTL"; do
  [ -x "$b" ] || { echo "bench-durable: $b not built (cmake --build $BUILD --target locd locctl)" >&2; exit 1; }
done
mkdir -p "$OUT"

LOCD_PID=""
cleanup() { [ -n "$LOCD_PID" ] && kill "$LOCD_PID" 2>/dev/null; wait 2>/dev/null || true; }
trap cleanup EXIT

# run MODE N ROUND: one daemon, one generator per tenant; writes $OUT/MODE_N_ROUND.json with
# locd's CPU added.
run() {
  local mode=$1 n=$2 r=$3 state
  if [ "$mode" = ephemeral ]; then state=(--ephemeral); else rm -rf "$OUT/data"; state=(--data-dir "$OUT/data" --sync "$SYNC"); fi
  local port; port=$(free_port)
  "$LOCD" --listen "127.0.0.1:$port" --insecure-dev --log-level warn "${state[@]}" > "$OUT/locd.log" 2>&1 &
  LOCD_PID=$!
  wait_port "$port" || { echo "bench-durable: locd did not start" >&2; cat "$OUT/locd.log" >&2; exit 1; }
  local c0 c1 t0 t1 k
  rm -f "$OUT"/run_*.json
  c0=$(cpu_s "$LOCD_PID"); t0=$(date +%s.%N)
  # One generator per tenant, in parallel.
  simulate_tenants "$LOCCTL" "$port" "$TENANTS" "$n" bench "$OUT/run" --duration "$DURATION" \
    --streams $(((STREAMS + TENANTS - 1) / TENANTS))
  for k in "${SIM_PIDS[@]}"; do
    wait "$k" || { echo "bench-durable: locctl simulate failed ($mode, $n vehicles):" >&2; cat "$OUT"/run_*.json >&2; exit 1; }
  done
  t1=$(date +%s.%N); c1=$(cpu_s "$LOCD_PID")
  kill -TERM "$LOCD_PID"; wait "$LOCD_PID" || true; LOCD_PID=""
  "$PY" - "$OUT/${mode}_${n}_${r}.json" "$c0" "$c1" "$t0" "$t1" "$OUT"/run_*.json <<'EOF'
import json, sys
runs = [json.load(open(f)) for f in sys.argv[6:]]
keys = ("offered_events_per_s", "acked_events_per_s", "events_accepted", "duplicates", "refused")
d = {k: sum(x[k] for x in runs) for k in keys}
d["ack_latency_ms"] = {q: max(x["ack_latency_ms"][q] for x in runs) for q in ("p50", "p99")}  # the worst generator's
d["locd_cpu_s"] = float(sys.argv[3]) - float(sys.argv[2]); d["wall_s"] = float(sys.argv[5]) - float(sys.argv[4])
d["locd_cpu_us_per_event"] = 1e6 * d["locd_cpu_s"] / max(d["events_accepted"] + d["duplicates"] + d["refused"], 1)
json.dump(d, open(sys.argv[1], "w"))
EOF
}

echo "# Durable (--sync $SYNC) vs --ephemeral ingest, $(date -u +%Y-%m-%dT%H:%M:%SZ), $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg), ${DURATION}s per run, ${STREAMS} streams, ${TENANTS} tenant(s)"
echo
echo "| vehicles | round | offered ev/s | ephemeral acked ev/s | durable acked ev/s | rate ratio | ephemeral / durable µs CPU per event | CPU ratio | ephemeral / durable ack p50, p99 ms |"
echo "|---|---|---|---|---|---|---|---|---|"
for n in $DEVICES; do
  for r in $(seq "$ROUNDS"); do
    # Alternate which mode goes first, so a trend in the machine's load does not favour one.
    if [ $((r % 2)) = 1 ]; then run ephemeral "$n" "$r"; run durable "$n" "$r"
    else run durable "$n" "$r"; run ephemeral "$n" "$r"; fi
    "$PY" - "$OUT/ephemeral_${n}_${r}.json" "$OUT/durable_${n}_${r}.json" "$n" "$r" <<'EOF'
import json, sys
e = json.load(open(sys.argv[1])); d = json.load(open(sys.argv[2]))
f = lambda x: f"{x:,.0f}"
print(f"| {sys.argv[3]} | {sys.argv[4]} | {f(e['offered_events_per_s'])} | {f(e['acked_events_per_s'])} | {f(d['acked_events_per_s'])} | "
      f"{d['acked_events_per_s'] / e['acked_events_per_s']:.3f} | {e['locd_cpu_us_per_event']:.2f} / {d['locd_cpu_us_per_event']:.2f} | "
      f"{d['locd_cpu_us_per_event'] / e['locd_cpu_us_per_event']:.3f} | "
      f"{e['ack_latency_ms']['p50']:.1f}, {e['ack_latency_ms']['p99']:.1f} / {d['ack_latency_ms']['p50']:.1f}, {d['ack_latency_ms']['p99']:.1f} |")
EOF
  done
done
echo
"$PY" - "$OUT" "$DEVICES" "$ROUNDS" <<'EOF'
import json, statistics, sys
out, devices, rounds = sys.argv[1], sys.argv[2].split(), int(sys.argv[3])
for n in devices:
    rate, cpu = [], []
    for r in range(1, rounds + 1):
        e = json.load(open(f"{out}/ephemeral_{n}_{r}.json")); d = json.load(open(f"{out}/durable_{n}_{r}.json"))
        rate.append(d["acked_events_per_s"] / e["acked_events_per_s"])
        cpu.append(d["locd_cpu_us_per_event"] / e["locd_cpu_us_per_event"])
    print(f"{n} vehicles: median rate ratio durable/ephemeral {statistics.median(rate):.3f} "
          f"(min {min(rate):.3f}), median CPU-per-event ratio {statistics.median(cpu):.3f} over {rounds} rounds")
EOF
echo
echo "raw JSON: $OUT"
