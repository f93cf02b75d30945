#!/usr/bin/env bash
# Metrics overhead (docs/performance.md "Metrics overhead"): deploy/bench-ingest.sh against the
# same locd binary without and with --http-listen (metrics recorded, /metrics scraped every
# second), alternating A B A B ... in one run so that both see the same machine. Prints each
# run and the ratios with/without of acked events/s and of locd's CPU per acked event.
#
#   deploy/bench-metrics.sh                       # 1000 vehicles, 10 s, 2 rounds
#   DEVICES=300 ROUNDS=3 deploy/bench-metrics.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${ROUNDS:-2}
export DEVICES=${DEVICES:-1000} DURATION=${DURATION:-10} SKIP_MEMORY=1 SKIP_SINK=1
OUT=${OUT:-/tmp/locd-bench-metrics}
mkdir -p "$OUT"
echo "# Metrics overhead, $(date -u +%Y-%m-%dT%H:%M:%SZ), $(nproc) cores, $DEVICES vehicles, ${DURATION}s, $ROUNDS rounds"
echo
echo "| run | metrics | acked ev/s | locd CPU % | ack p50/p99 ms |"
echo "|---|---|---|---|---|"
for r in $(seq "$ROUNDS"); do
  for m in 0 1; do
    row=$(METRICS=$m OUT="$OUT/r$r-m$m" deploy/bench-ingest.sh | grep "^| $DEVICES |")
    echo "$row" > "$OUT/r$r-m$m.row"
    awk -F'|' -v r="$r" -v m="$m" '{gsub(/ /, "", $4); gsub(/ /, "", $10); print "| " r " | " (m ? "on" : "off") " | " $4 " | " $10 " | " $7 " |"}' "$OUT/r$r-m$m.row"
  done
done
/usr/bin/python3 - "$OUT" "$ROUNDS" <<'PY'
import sys
out, rounds = sys.argv[1], int(sys.argv[2])
def read(r, m):
    f = open(f"{out}/r{r}-m{m}.row").read().split("|")
    return float(f[3].replace(",", "")), float(f[9])
acked = [read(r, 1)[0] / read(r, 0)[0] for r in range(1, rounds + 1)]
cpu_per_ev = [(read(r, 1)[1] / read(r, 1)[0]) / (read(r, 0)[1] / read(r, 0)[0]) for r in range(1, rounds + 1)]
print()
print("acked ev/s with / without metrics, per round:", ", ".join(f"{x:.3f}" for x in acked),
      f"(mean {sum(acked) / len(acked):.3f})")
print("locd CPU per acked event with / without, per round:", ", ".join(f"{x:.3f}" for x in cpu_per_ev),
      f"(mean {sum(cpu_per_ev) / len(cpu_per_ev):.3f})")
PY
