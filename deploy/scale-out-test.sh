#!/usr/bin/env bash
# Tenant-sharded scale-out on nginx, on loopback (docs/operations.md "Scale-out"): three locd
# replicas, each on its own data dir, behind nginx with deploy/k8s/nginx.conf (its upstream
# addresses rewritten to 127.0.0.1). Checks:
#   1. TENANTS tenants (default 24) are provisioned and fed (locctl simulate) through the proxy;
#   2. each tenant lives on exactly one replica (ListTenants on each replica directly), and more
#      than one replica owns tenants;
#   3. queries (locctl get) and Watch (locctl watch) of every tenant work through the proxy;
#   4. one replica killed (SIGKILL): exactly its tenants answer UNAVAILABLE through the proxy,
#      the others still answer;
#   5. that replica restarted on its data dir: its tenants answer again, with their devices;
#   6. growing to four replicas (docs/operations.md "Moving tenants between replicas"): nginx
#      reloaded with a fourth upstream that is not started yet -> the tenants the hash now gives
#      it answer UNAVAILABLE (and only they); each old replica is backed up (locctl backup), the
#      moved tenants exported from the copies and imported into the new replica's data dir
#      (locd-tenant); the new replica started -> every tenant answers through the proxy, each
#      moved tenant's devices exactly as the old replica held them (locctl --json get); the
#      moved tenants deleted from the old replicas -> each tenant on exactly one of four.
# MEASURE=1 then drives MEASURE_VEHICLES vehicles per replica (one tenant each) through the
# proxy for MEASURE_SECONDS and prints each replica's CPU use and vehicles per core.
#
#   deploy/scale-out-test.sh
#   TENANTS=20 deploy/scale-out-test.sh        # the ctest version (tests/deploy.cmake)
#   MEASURE=1 MEASURE_VEHICLES=250 deploy/scale-out-test.sh   # <= 250: the per-tenant ingest quota (100 k ev/s)
#
# Environment: LOCD_BUILD_DIR (default build), VEHICLE_FILTER (MEASURE vehicles' filter, deploy/lib.sh),
# OUT (default a fresh temporary directory),
# TENANTS, MEASURE, MEASURE_VEHICLES, MEASURE_SECONDS. Everything listens on 127.0.0.1 and stops
# by itself. Exit 0 iff every check passed.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${LOCD_BUILD_DIR:-build}
LOCD=$BUILD/server/locd
LOCCTL=$BUILD/clients/locctl
LOCD_TENANT=$BUILD/server/locd-tenant
TENANTS=${TENANTS:-24}
KEY=scale-out-admin-key-0123456789
NGINX=$(command -v nginx || echo /usr/sbin/nginx)
for b in "$LOCD" "$LOCCTL" "$LOCD_TENANT" "$NGINX"; do
  [ -x "$b" ] || { echo "scale-out-test: $b missing (cmake --build $BUILD --target locd locctl locd-tenant; apt-get install nginx)" >&2; exit 1; }
done
OUT=${OUT:-$(mktemp -d /tmp/locd-scale-out.XXXXXX)}
mkdir -p "$OUT"
t0=$(date +%s.%N)

log() { echo "scale-out-test: $*" >&2; }
fail() { log "FAIL: $*"; exit 1; }
. deploy/lib.sh

PIDS=()
cleanup() {
  for p in "${PIDS[@]}"; do kill "$p" 2> /dev/null || true; done
  wait 2> /dev/null || true
}
trap cleanup EXIT

PORT=() HTTP=() RPID=()
start_replica() {
  local i=$1
  "$LOCD" --listen "127.0.0.1:${PORT[$i]}" --http-listen "127.0.0.1:${HTTP[$i]}" --data-dir "$OUT/replica-$i" \
    --admin-key "$KEY" --log-level warn --workers 1 >> "$OUT/replica-$i.log" 2>&1 &
  RPID[$i]=$!
  PIDS+=("${RPID[$i]}")
}
wait_serving() {  # address
  for _ in $(seq 150); do
    [ "$("$LOCCTL" --server "$1" --timeout 1 health 2> /dev/null)" = SERVING ] && return 0
    sleep 0.2
  done
  return 1
}
lc() { "$LOCCTL" --server "127.0.0.1:$PROXY" --key "$KEY" "$@"; }
# The field FIELD of every item of a locctl --json list ({"tenants": [...]}, {"devices": [...]}).
json_items() {
  /usr/bin/python3 -c 'import json, sys
for items in json.load(sys.stdin).values():
  for it in items: print(it[sys.argv[1]])' "$1"
}

for i in 0 1 2; do
  PORT[$i]=$(free_port)
  HTTP[$i]=$(free_port)
  start_replica "$i"
done
for i in 0 1 2; do wait_serving "127.0.0.1:${PORT[$i]}" || { cat "$OUT/replica-$i.log" >&2; fail "replica $i not SERVING"; }; done

# nginx with the shipped proxy configuration, addresses rewritten for loopback.
PROXY=$(free_port)
mkdir -p "$OUT/nginx"
# render_nginx N: the shipped config for replicas 0..N-1 (N > 3: more server lines like locd-2's).
render_nginx() {
  local extra=""
  for ((i = 3; i < $1; ++i)); do extra+="    server 127.0.0.1:${PORT[$i]} max_fails=0;\n"; done
  sed -e "s#server locd-0:50051#server 127.0.0.1:${PORT[0]}#" \
      -e "s#server locd-1:50051#server 127.0.0.1:${PORT[1]}#" \
      -e "s#^\( *\)server locd-2:50051\(.*\)\$#\1server 127.0.0.1:${PORT[2]}\2\n$extra#" \
      -e "s#listen 50051 http2#listen 127.0.0.1:$PROXY http2#" \
      -e "s#/tmp/#$OUT/nginx/#g" deploy/k8s/nginx.conf > "$OUT/nginx/nginx.conf"
  grep -q "127.0.0.1:${PORT[$(($1 - 1))]} " "$OUT/nginx/nginx.conf" || fail "could not rewrite deploy/k8s/nginx.conf"
}
render_nginx 3
"$NGINX" -p "$OUT/nginx" -c "$OUT/nginx/nginx.conf" -g 'daemon off;' > "$OUT/nginx.log" 2>&1 &
NGINX_PID=$!
PIDS+=($NGINX_PID)
wait_serving "127.0.0.1:$PROXY" || { cat "$OUT/nginx.log" >&2; fail "no health through nginx"; }
log "3 replicas (127.0.0.1:${PORT[0]}, ${PORT[1]}, ${PORT[2]}) behind nginx on 127.0.0.1:$PROXY; $OUT"

# 1. Tenants provisioned and fed through the proxy, 6 at a time.
tenant() { printf 't%02d' "$1"; }
t_prov=$(date +%s.%N)
for ((k = 0; k < TENANTS; k += 6)); do
  jobs=()
  for ((j = k; j < k + 6 && j < TENANTS; ++j)); do
    t=$(tenant "$j")
    lc --json simulate --tenant "$t" --site "tenants/$t/sites/hall" --vehicles 2 --duration 1 --keep \
      > "$OUT/simulate-$t.json" 2> "$OUT/simulate-$t.err" &
    jobs+=($!)
  done
  for p in "${jobs[@]}"; do wait "$p" || fail "locctl simulate through the proxy failed: $(cat "$OUT"/simulate-*.err)"; done
done
log "$TENANTS tenants provisioned and fed through the proxy in $(/usr/bin/python3 -c "print(round($(date +%s.%N) - $t_prov, 1))") s"

# 2. Each tenant on exactly one replica.
declare -A OWNER
for i in 0 1 2; do
  owned=$("$LOCCTL" --server "127.0.0.1:${PORT[$i]}" --key "$KEY" --json list | json_items name | cut -d/ -f2)
  n=0
  for t in $owned; do
    [ -z "${OWNER[$t]:-}" ] || fail "tenant $t is on replica ${OWNER[$t]} and on replica $i"
    OWNER[$t]=$i
    n=$((n + 1))
  done
  COUNT[$i]=$n
done
owners=0
for i in 0 1 2; do [ "${COUNT[$i]}" -gt 0 ] && owners=$((owners + 1)); done
for ((j = 0; j < TENANTS; ++j)); do
  t=$(tenant "$j")
  [ -n "${OWNER[$t]:-}" ] || fail "tenant $t is on no replica"
done
[ "$owners" -ge 2 ] || fail "all tenants on one replica: the proxy does not spread them"
log "each tenant on exactly one replica: ${COUNT[0]} / ${COUNT[1]} / ${COUNT[2]}"

# 3. Queries and Watch through the proxy.
for ((j = 0; j < TENANTS; ++j)); do
  t=$(tenant "$j")
  lc get "tenants/$t/sites/hall/devices/veh-0001" > /dev/null 2> "$OUT/get.err" || fail "get $t through the proxy: $(cat "$OUT/get.err")"
done
for ((j = 0; j < TENANTS; j += 5)); do
  t=$(tenant "$j")
  n=$(lc watch "tenants/$t/sites/hall" --lines --count 2 --duration 10 | grep -c veh- || true)
  [ "$n" -ge 1 ] || fail "watch $t through the proxy gave no pose"
done
log "get of every tenant and watch of every 5th tenant through the proxy: OK"

# 4. One replica down: only its tenants UNAVAILABLE.
victim=0
for i in 0 1 2; do [ "${COUNT[$i]}" -gt "${COUNT[$victim]}" ] && victim=$i; done
kill -KILL "${RPID[$victim]}"
wait "${RPID[$victim]}" 2> /dev/null || true
unavailable=0
for ((j = 0; j < TENANTS; ++j)); do
  t=$(tenant "$j")
  if lc --timeout 5 get "tenants/$t/sites/hall/devices/veh-0001" > /dev/null 2> "$OUT/get.err"; then
    [ "${OWNER[$t]}" != "$victim" ] || fail "tenant $t of the killed replica $victim still answers"
  else
    [ "${OWNER[$t]}" = "$victim" ] || fail "tenant $t (replica ${OWNER[$t]}) failed while replica $victim is down: $(cat "$OUT/get.err")"
    grep -q UNAVAILABLE "$OUT/get.err" || fail "tenant $t of the killed replica: not UNAVAILABLE: $(cat "$OUT/get.err")"
    unavailable=$((unavailable + 1))
  fi
done
[ "$unavailable" = "${COUNT[$victim]}" ] || fail "$unavailable tenants unavailable, replica $victim owns ${COUNT[$victim]}"
log "replica $victim killed: its ${COUNT[$victim]} tenants UNAVAILABLE, the other $((TENANTS - unavailable)) answer"

# 5. Restarted on its data dir: its tenants are back.
start_replica "$victim"
wait_serving "127.0.0.1:${PORT[$victim]}" || { tail "$OUT/replica-$victim.log" >&2; fail "replica $victim did not restart"; }
for ((j = 0; j < TENANTS; ++j)); do
  t=$(tenant "$j")
  n=""
  for _ in $(seq 50); do  # nginx reconnects to the restarted upstream on the next call
    n=$(lc --json list --devices "tenants/$t/sites/hall" 2> "$OUT/get.err" | json_items name | wc -l || true)
    [ "$n" -ge 2 ] && break
    sleep 0.2
  done
  [ "$n" -ge 2 ] || fail "tenant $t after the restart of replica $victim: $(cat "$OUT/get.err")"
done
log "replica $victim restarted on its data dir: all $TENANTS tenants answer with their devices"

# 6. Grow to four replicas, moving the tenants the hash gives the new one with their data.
PORT[3]=$(free_port)
HTTP[3]=$(free_port)
declare -A BEFORE
for ((j = 0; j < TENANTS; ++j)); do  # what each tenant's replica holds, read directly
  t=$(tenant "$j")
  BEFORE[$t]=$("$LOCCTL" --server "127.0.0.1:${PORT[${OWNER[$t]}]}" --key "$KEY" --json get "tenants/$t/sites/hall/devices/veh-0001")
done
render_nginx 4
old_workers=$(pgrep -P "$NGINX_PID" | tr '\n' ' ')
"$NGINX" -p "$OUT/nginx" -c "$OUT/nginx/nginx.conf" -s reload 2>> "$OUT/nginx.log" || fail "nginx reload"
for _ in $(seq 100); do  # the reload is done when every worker of the old configuration has exited
  left=0
  for w in $old_workers; do kill -0 "$w" 2> /dev/null && left=1; done
  [ "$left" = 0 ] && break
  sleep 0.1
done
[ "$left" = 0 ] || fail "nginx's old workers still run 10 s after the reload"
MOVED=()
for ((j = 0; j < TENANTS; ++j)); do
  t=$(tenant "$j")
  if ! lc --timeout 3 get "tenants/$t/sites/hall/devices/veh-0001" > /dev/null 2> "$OUT/get.err"; then
    grep -q UNAVAILABLE "$OUT/get.err" || fail "tenant $t after the reload: not UNAVAILABLE: $(cat "$OUT/get.err")"
    MOVED+=("$t")
  fi
done
if [ "${#MOVED[@]}" = 0 ]; then
  log "growing to 4 replicas: the hash gives the new replica none of the $TENANTS tenants (rare); the move is not exercised"
else
  log "nginx reloaded with a 4th (not yet started) replica: ${#MOVED[@]} tenants routed to it answer UNAVAILABLE (${MOVED[*]})"
  tm0=$(date +%s.%N)
  for i in 0 1 2; do
    "$LOCCTL" --server "127.0.0.1:${PORT[$i]}" --key "$KEY" backup "$OUT/backup-$i" > /dev/null || fail "backup of replica $i"
  done
  for t in "${MOVED[@]}"; do
    "$LOCD_TENANT" export --data-dir "$OUT/backup-${OWNER[$t]}" --tenant "$t" --out "$OUT/$t.transfer" > "$OUT/export-$t.log" \
      || fail "locd-tenant export $t: $(cat "$OUT/export-$t.log")"
    "$LOCD_TENANT" import --data-dir "$OUT/replica-3" --in "$OUT/$t.transfer" > "$OUT/import-$t.log" \
      || fail "locd-tenant import $t: $(cat "$OUT/import-$t.log")"
  done
  start_replica 3
  wait_serving "127.0.0.1:${PORT[3]}" || { tail "$OUT/replica-3.log" >&2; fail "replica 3 did not start"; }
  tm1=$(date +%s.%N)
  for ((j = 0; j < TENANTS; ++j)); do
    t=$(tenant "$j")
    got=""
    for _ in $(seq 50); do
      got=$(lc --json get "tenants/$t/sites/hall/devices/veh-0001" 2> "$OUT/get.err") && break
      sleep 0.2
    done
    [ -n "$got" ] || fail "tenant $t with 4 replicas: $(cat "$OUT/get.err")"
    [ "$got" = "${BEFORE[$t]}" ] || fail "tenant $t: its device differs after the move (before: ${BEFORE[$t]}; after: $got)"
  done
  for t in "${MOVED[@]}"; do
    "$LOCCTL" --server "127.0.0.1:${PORT[${OWNER[$t]}]}" --key "$KEY" delete --yes "tenants/$t" > /dev/null 2>&1 \
      || fail "delete of moved tenant $t on replica ${OWNER[$t]}"
  done
  declare -A OWNER4
  for i in 0 1 2 3; do
    for t in $("$LOCCTL" --server "127.0.0.1:${PORT[$i]}" --key "$KEY" --json list | json_items name | cut -d/ -f2); do
      [ -z "${OWNER4[$t]:-}" ] || fail "after the move tenant $t is on replica ${OWNER4[$t]} and on replica $i"
      OWNER4[$t]=$i
    done
  done
  for t in "${MOVED[@]}"; do [ "${OWNER4[$t]:-}" = 3 ] || fail "moved tenant $t is not (only) on replica 3"; done
  [ "${#OWNER4[@]}" = "$TENANTS" ] || fail "${#OWNER4[@]} tenants on 4 replicas, want $TENANTS"
  for ((j = 0; j < TENANTS; ++j)); do  # and the proxy still finds every one where it now is
    t=$(tenant "$j")
    lc get "tenants/$t/sites/hall/devices/veh-0001" > /dev/null 2> "$OUT/get.err" \
      || fail "tenant $t through the proxy after the old copies were deleted: $(cat "$OUT/get.err")"
  done
  log "grown to 4 replicas: ${#MOVED[@]} tenants moved with their data (backup + export + import + start: $(/usr/bin/python3 -c "print(round($tm1 - $tm0, 1))") s), every tenant answers exactly as before, each on one replica"
fi

if [ "${MEASURE:-0}" = 1 ]; then
  V=${MEASURE_VEHICLES:-250}
  S=${MEASURE_SECONDS:-10}
  # One tenant per replica (found by the hash: the first tN of each owner).
  declare -A PICK
  for ((j = 0; j < TENANTS; ++j)); do t=$(tenant "$j"); [ -n "${PICK[${OWNER[$t]}]:-}" ] || PICK[${OWNER[$t]}]=$t; done
  declare -A C0
  for i in 0 1 2; do C0[$i]=$(cpu_s "${RPID[$i]}"); done
  m0=$(date +%s.%N)
  jobs=()
  for i in "${!PICK[@]}"; do
    t=${PICK[$i]}
    lc --json simulate --tenant "$t" --site "tenants/$t/sites/load" --vehicles "$V" --duration "$S" --streams 2 \
      "${VEHICLE_FILTER_ARGS[@]}" > "$OUT/measure-$i.json" 2> "$OUT/measure-$i.err" &
    jobs+=($!)
  done
  for p in "${jobs[@]}"; do wait "$p" || fail "measure: locctl simulate failed"; done
  m1=$(date +%s.%N)
  echo
  echo "| replica | vehicles | offered ev/s | acked ev/s | CPU % (of one core) | vehicles per core |"
  echo "|---|---|---|---|---|---|"
  for i in "${!PICK[@]}"; do
    c1=$(cpu_s "${RPID[$i]}")
    /usr/bin/python3 - "$OUT/measure-$i.json" "$i" "$V" "${C0[$i]}" "$c1" "$m0" "$m1" <<'EOF'
import json, sys
d = json.load(open(sys.argv[1])); i, v = sys.argv[2], int(sys.argv[3])
c0, c1, t0, t1 = map(float, sys.argv[4:8])
cpu = (c1 - c0) / (t1 - t0)
print(f"| {i} | {v} | {d['offered_events_per_s']:,.0f} | {d['acked_events_per_s']:,.0f} | {100 * cpu:.0f} | "
      f"{v / cpu if cpu > 0 else float('nan'):,.0f} |")
EOF
  done
  echo
  echo "(the generator, nginx and the three replicas share $(nproc) cores; CPU % includes the provisioning)"
fi

log "OK in $(/usr/bin/python3 -c "print(round($(date +%s.%N) - $t0, 1))") s"
