#!/usr/bin/env bash
# Cost of moving one tenant between data dirs with locd-tenant (docs/operations.md "Moving
# tenants between replicas"; figures in docs/performance.md): one locd on a fresh data dir,
# VEHICLES vehicles of one tenant driven by `locctl simulate` for DURATION s (their histories
# fill), a Backup of the running daemon (the copy the procedure exports from), then
# `locd-tenant export` from the copy, `locd-tenant import` into a new data dir, and a locd
# started on it: seconds for each step, the transfer file's size, the records moved, and a check
# that the target serves the tenant's devices exactly as the source (locctl --json list).
#
#   deploy/bench-tenant-move.sh                     # 1000 vehicles, 20 s
#   VEHICLES=200 DURATION=5 deploy/bench-tenant-move.sh
#
# Environment: LOCD_BUILD_DIR (default build), VEHICLES, DURATION, OUT (default a fresh temporary
# directory). Everything listens on 127.0.0.1 and stops by itself. Exit 0 iff the check passed.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
LOCD=$BUILD/server/locd
LOCCTL=$BUILD/clients/locctl
LOCD_TENANT=$BUILD/server/locd-tenant
VEHICLES=${VEHICLES:-1000}
DURATION=${DURATION:-20}
OUT=${OUT:-$(mktemp -d /tmp/locd-tenant-move.XXXXXX)}
KEY=tenant-move-admin-key-0123456789
. deploy/lib.sh
for b in "$LOCD" "$LOCCTL" "$LOCD_TENANT"; do
  [ -x "$b" ] || { echo "bench-tenant-move: $b missing (cmake --build $BUILD --target locd locctl locd-tenant)" >&2; exit 1; }
done
mkdir -p "$OUT"
now() { date +%s.%N; }
secs() { /usr/bin/python3 -c "print(f'{$2 - $1:.2f}')"; }
PID=
trap '[ -n "$PID" ] && kill "$PID" 2> /dev/null; wait 2> /dev/null || true' EXIT
start() {  # data dir -> PID, PORT; waits until SERVING
  PORT=$(free_port)
  "$LOCD" --listen "127.0.0.1:$PORT" --data-dir "$1" --admin-key "$KEY" --log-level warn >> "$OUT/locd.log" 2>&1 &
  PID=$!
  for _ in $(seq 600); do
    [ "$("$LOCCTL" --server "127.0.0.1:$PORT" --timeout 1 health 2> /dev/null)" = SERVING ] && return 0
    sleep 0.1
  done
  echo "bench-tenant-move: locd on $1 did not start" >&2
  exit 1
}
stop() { kill -TERM "$PID"; wait "$PID" || true; PID=; }
lc() { "$LOCCTL" --server "127.0.0.1:$PORT" --key "$KEY" "$@"; }

echo "# Tenant move, $(date -u +%Y-%m-%dT%H:%M:%SZ), $(nproc) cores (load average $(cut -d' ' -f1-3 /proc/loadavg)), $VEHICLES vehicles, ${DURATION} s of ingest"
start "$OUT/source"
lc --json simulate --tenant big --site tenants/big/sites/hall --vehicles "$VEHICLES" --duration "$DURATION" --keep \
  > "$OUT/simulate.json" 2> "$OUT/simulate.err"
lc --json list --devices tenants/big/sites/hall > "$OUT/source-devices.json"
t0=$(now)
lc backup "$OUT/backup" > /dev/null
t1=$(now)
stop  # not part of the move (the source keeps serving its other tenants): not timed
t1=$(now)
"$LOCD_TENANT" export --data-dir "$OUT/backup" --tenant big --out "$OUT/big.transfer" > "$OUT/export.log"
t2=$(now)
"$LOCD_TENANT" import --data-dir "$OUT/target" --in "$OUT/big.transfer" > "$OUT/import.log"
t3=$(now)
start "$OUT/target"
t4=$(now)
lc --json list --devices tenants/big/sites/hall > "$OUT/target-devices.json"
stop
cmp -s "$OUT/source-devices.json" "$OUT/target-devices.json" \
  || { echo "bench-tenant-move: FAIL: the target's devices differ from the source's ($OUT/*-devices.json)" >&2; exit 1; }
bytes=$(stat -c %s "$OUT/big.transfer")
echo
cat "$OUT/export.log"
echo
echo "| vehicles | events ingested | backup s | export s | transfer file MB | import s | target start to SERVING s | devices identical |"
echo "|---|---|---|---|---|---|---|---|"
events=$(/usr/bin/python3 -c "import json; print(json.load(open('$OUT/simulate.json'))['events_accepted'])" 2> /dev/null || echo "?")
echo "| $VEHICLES | $events | $(secs "$t0" "$t1") | $(secs "$t1" "$t2") | $(/usr/bin/python3 -c "print(f'{$bytes / 1e6:.1f}')") | $(secs "$t2" "$t3") | $(secs "$t3" "$t4") | yes (locctl --json list, byte for byte) |"
echo "($OUT)"
