# Helpers of the deploy/ scripts (sourced: `. deploy/lib.sh` from the repository root).
PY=/usr/bin/python3
[ -x "$PY" ] || PY=python3
# A free TCP port on 127.0.0.1 (the kernel's pick; free when printed).
free_port() { "$PY" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
# CPU seconds (user + system) of a process.
cpu_s() { awk -v hz="$(getconf CLK_TCK)" '{print ($14 + $15) / hz}' "/proc/$1/stat"; }
# Waits up to 10 s until 127.0.0.1:PORT accepts connections; false if it never does.
wait_port() { for _ in $(seq 100); do (echo > "/dev/tcp/127.0.0.1/$1") 2> /dev/null && return 0; sleep 0.1; done; return 1; }
# simulate_tenants LOCCTL PORT TENANTS VEHICLES PREFIX OUT [SIMULATE ARGS...]: splits VEHICLES
# over TENANTS tenants PREFIX-1..PREFIX-T and starts one `locctl simulate` per tenant in the
# background (one tenant's ingest quota is 500 k events/s), each writing OUT_k.json; their pids
# are in SIM_PIDS.
# VEHICLE_FILTER (a filter spec, e.g. cekf): the vehicles' filter of the load scripts; unset,
# the server's default (cekf_mh since 2026-12-24; the older figures in performance.md are cekf).
VEHICLE_FILTER_ARGS=()
if [ -n "${VEHICLE_FILTER:-}" ]; then VEHICLE_FILTER_ARGS=(--vehicle-filter "$VEHICLE_FILTER"); fi
simulate_tenants() {
  local locctl=$1 port=$2 tenants=$3 vehicles=$4 prefix=$5 out=$6 k
  shift 6
  SIM_PIDS=()
  for k in $(seq "$tenants"); do
    "$locctl" --server "127.0.0.1:$port" --json simulate --vehicles $((vehicles / tenants)) "${VEHICLE_FILTER_ARGS[@]}" "$@" \
      --tenant "$prefix-$k" > "${out}_$k.json" &
    SIM_PIDS+=($!)
  done
}
