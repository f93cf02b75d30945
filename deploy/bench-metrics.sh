#!/usr/bin/env bash
# Metrics overhead (docs/performance.md "Metrics overhead"): the same locd binary without and
# with --http-listen (metrics recorded, /metrics scraped every second — Prometheus' default is
# 15 s), alternating off/on for ROUNDS rounds in one run so that both see the same machine.
# Load: TENANTS parallel `locctl simulate` runs of VEHICLES vehicles each (one tenant each,
# 250 vehicles = 96 k events/s: the load of several tenants, as in production). Prints each run and the ratios on/off of acked events/s and of locd CPU per event.
#
#   deploy/bench-metrics.sh                                   # 4 x 250 vehicles, 10 s, 3 rounds
#   TENANTS=2 VEHICLES=250 ROUNDS=5 deploy/bench-metrics.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
LOCD=$BUILD/server/locd
LOCCTL=$BUILD/clients/locctl
ROUNDS=${ROUNDS:-3}
TENANTS=${TENANTS:-4}
VEHICLES=${VEHICLES:-250}
DURATION=${DURATION:-10}
OUT=${OUT:-/tmp/locd-bench-metrics}
mkdir -p "$OUT"
for b in "$LOCD" "$LOCCTL"; do [ -x "$b" ] || { echo "bench-metrics: $b not built" >&2; exit 1; }; done
. deploy/lib.sh
PIDS=()
cleanup() { for p in "${PIDS[@]}"; do kill "$p" 2> /dev/null || true; done; wait 2> /dev/null || true; }
trap cleanup EXIT

echo "# Metrics overhead, $(date -u +%Y-%m-%dT%H:%M:%SZ), $(nproc) cores, $TENANTS tenants x $VEHICLES vehicles, ${DURATION}s, $ROUNDS rounds"
echo
echo "| round | metrics | acked ev/s | locd CPU % | CPU µs per event | ack p50 / p99 ms (mean of tenants) |"
echo "|---|---|---|---|---|---|"
for r in $(seq "$ROUNDS"); do
  for m in 0 1; do
    port=$(free_port)
    args=(--listen "127.0.0.1:$port" --insecure-dev --ephemeral --log-level warn)
    if [ "$m" = 1 ]; then http=$(free_port); args+=(--http-listen "127.0.0.1:$http"); fi
    "$LOCD" "${args[@]}" > "$OUT/locd.log" 2>&1 &
    pid=$!
    PIDS+=("$pid")
    wait_port "$port" || { cat "$OUT/locd.log" >&2; exit 1; }
    scraper=""
    if [ "$m" = 1 ]; then
      (while kill -0 "$pid" 2> /dev/null; do curl -s --max-time 5 -o "$OUT/metrics.txt" "http://127.0.0.1:$http/metrics" || true; sleep 1; done) &
      scraper=$!
      PIDS+=("$scraper")
    fi
    c0=$(cpu_s "$pid")
    t0=$(date +%s.%N)
    jobs=()
    for t in $(seq "$TENANTS"); do
      "$LOCCTL" --server "127.0.0.1:$port" --json simulate --tenant "b$t" --vehicles "$VEHICLES" --duration "$DURATION" \
        --streams 1 > "$OUT/r$r-m$m-t$t.json" &
      jobs+=($!)
    done
    for j in "${jobs[@]}"; do wait "$j"; done
    t1=$(date +%s.%N)
    c1=$(cpu_s "$pid")
    kill -TERM "$pid"; wait "$pid" || true
    [ -n "$scraper" ] && { kill "$scraper" 2> /dev/null || true; wait "$scraper" 2> /dev/null || true; }
    /usr/bin/python3 - "$OUT" "$r" "$m" "$TENANTS" "$c0" "$c1" "$t0" "$t1" <<'PY'
import json, sys
out, r, m, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
c0, c1, t0, t1 = map(float, sys.argv[5:9])
runs = [json.load(open(f"{out}/r{r}-m{m}-t{t}.json")) for t in range(1, n + 1)]
for d in runs:
    if d.get("error"): sys.exit(f"bench-metrics: simulate failed: {d['error']}")
acked = sum(d["acked_events_per_s"] for d in runs)
cpu = (c1 - c0) / (t1 - t0)
us = 1e6 * cpu / acked
p50 = sum(d["ack_latency_ms"]["p50"] for d in runs) / n
p99 = sum(d["ack_latency_ms"]["p99"] for d in runs) / n
json.dump({"acked": acked, "cpu": cpu, "us": us}, open(f"{out}/r{r}-m{m}.sum", "w"))
print(f"| {r} | {'on' if m == '1' else 'off'} | {acked:,.0f} | {100 * cpu:.0f} | {us:.2f} | {p50:.1f} / {p99:.1f} |")
PY
  done
done
/usr/bin/python3 - "$OUT" "$ROUNDS" <<'PY'
import json, sys
out, rounds = sys.argv[1], int(sys.argv[2])
s = lambda r, m: json.load(open(f"{out}/r{r}-m{m}.sum"))
acked = [s(r, 1)["acked"] / s(r, 0)["acked"] for r in range(1, rounds + 1)]
us = [s(r, 1)["us"] / s(r, 0)["us"] for r in range(1, rounds + 1)]
print()
print("acked ev/s, on / off, per round:", ", ".join(f"{x:.3f}" for x in acked), f"(mean {sum(acked) / len(acked):.3f})")
print("locd CPU per acked event, on / off, per round:", ", ".join(f"{x:.3f}" for x in us), f"(mean {sum(us) / len(us):.3f})")
PY
