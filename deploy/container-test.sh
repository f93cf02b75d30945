#!/usr/bin/env bash
# Builds the locd image (deploy/Dockerfile) with podman and smoke-tests it: health SERVING on the
# published port, apply + ingest, SIGTERM, restart on the same volume -> the state is there.
# Prints which way it ran, the image size and the times. Not part of ctest (it builds locd from
# scratch inside the image: see docs/testing.md for how long that takes).
#
#   deploy/container-test.sh                 # build + test
#   SKIP_BUILD=1 deploy/container-test.sh    # test the image already built
#
# podman: `podman build --isolation=chroot` works where no container engine runs. The base
# debian:bookworm-slim is made locally (debootstrap --variant=minbase + podman import) when it is
# not there (registries may be unreachable). `podman run` is tried first; where it fails (cgroups,
# no network namespace), the image's own root filesystem (`podman image mount`) is run with chroot
# as the image's user, with the image's entrypoint and environment, on loopback ports.
#
# Environment: IMAGE (default localhost/locd:test), WORK (default /var/tmp/locd-container-test),
# JOBS (compile jobs in the build stage, default nproc), MODE=run|chroot to force one way.
set -euo pipefail
cd "$(dirname "$0")/.."
IMAGE=${IMAGE:-localhost/locd:test}
BASE=docker.io/library/debian:bookworm-slim
WORK=${WORK:-/var/tmp/locd-container-test}
JOBS=${JOBS:-$(nproc)}
KEY=container-test-admin-key-0123456789
t_start=$(date +%s)
for tool in podman debootstrap curl; do
  command -v "$tool" > /dev/null || { echo "container-test: needs $tool (apt-get install podman debootstrap curl)" >&2; exit 1; }
done
[ "$(id -u)" -eq 0 ] || { echo "container-test: run as root (podman image mount, chroot)" >&2; exit 1; }

. deploy/lib.sh
log() { echo "container-test: $*" >&2; }
fail() { log "FAIL: $*"; exit 1; }

# --- 1. the base image --------------------------------------------------------------------
if ! podman image exists "$BASE"; then
  log "no $BASE: making it with debootstrap --variant=minbase bookworm"
  rm -rf "$WORK/rootfs"
  mkdir -p "$WORK"
  debootstrap --variant=minbase bookworm "$WORK/rootfs" http://deb.debian.org/debian > "$WORK/debootstrap.log" 2>&1 ||
    { tail -20 "$WORK/debootstrap.log" >&2; fail "debootstrap"; }
  rm -rf "$WORK"/rootfs/var/cache/apt/archives/*.deb "$WORK"/rootfs/var/lib/apt/lists/* \
    "$WORK"/rootfs/usr/share/doc/* "$WORK"/rootfs/usr/share/man/* "$WORK"/rootfs/usr/share/locale/*
  tar -C "$WORK/rootfs" -c . | podman import - "$BASE" > /dev/null
  rm -rf "$WORK/rootfs"
fi

# --- 2. the build -------------------------------------------------------------------------
t_build=$(date +%s)
if [ "${SKIP_BUILD:-0}" != 1 ]; then
  log "podman build --isolation=chroot --format docker -f deploy/Dockerfile -t $IMAGE (JOBS=$JOBS)"
  podman build --isolation=chroot --format docker --build-arg JOBS="$JOBS" -f deploy/Dockerfile -t "$IMAGE" . \
    > "$WORK.build.log" 2>&1 ||
    { tail -30 "$WORK.build.log" >&2; fail "podman build (log: $WORK.build.log)"; }
fi
build_s=$(($(date +%s) - t_build))
size=$(podman image inspect --format '{{.Size}}' "$IMAGE")
user=$(podman image inspect --format '{{.Config.User}}' "$IMAGE")
[ -n "$user" ] && [ "${user%%:*}" != 0 ] && [ "${user%%:*}" != root ] || fail "the image runs as '$user', not a non-root user"
entrypoint=$(podman image inspect --format '{{json .Config.Entrypoint}}' "$IMAGE")
[ "$entrypoint" = '["/usr/bin/locd"]' ] || fail "entrypoint is $entrypoint, not exec-form [\"/usr/bin/locd\"]"

# --- 3. run it: podman run, or the image's root with chroot --------------------------------
GRPC_PORT=$(free_port)
HTTP_PORT=$(free_port)
rm -rf "$WORK/data" "$WORK/share"
mkdir -p "$WORK/data" "$WORK/share"
chown 10001:10001 "$WORK/data"
printf '%s\n' "$KEY" > "$WORK/share/admin.key"
chmod 0644 "$WORK/share/admin.key"
cp deploy/examples/warehouse.yaml "$WORK/share/warehouse.yaml"
MODE=${MODE:-}
MNT=""
PID=""
CONTAINER=locd-container-test

cleanup() {
  set +e
  [ -n "$PID" ] && kill -TERM "$PID" 2> /dev/null && wait "$PID" 2> /dev/null
  podman rm -f "$CONTAINER" > /dev/null 2>&1
  if [ -n "$MNT" ]; then
    for m in mnt var/lib/locd dev proc; do umount "$MNT/$m" 2> /dev/null; done
    podman image unmount "$IMAGE" > /dev/null 2>&1
  fi
}
trap cleanup EXIT

start_run() {
  podman run -d --name "$CONTAINER" -p "127.0.0.1:$GRPC_PORT:50051" -p "127.0.0.1:$HTTP_PORT:9464" \
    -v "$WORK/data:/var/lib/locd" -v "$WORK/share:/mnt:ro" \
    -e LOCD_ALLOW_PLAINTEXT=true -e LOCD_ADMIN_KEY_FILE=/mnt/admin.key "$IMAGE" > /dev/null
}
stop_run() { podman stop -t 30 "$CONTAINER" > /dev/null; rc=$(podman inspect --format '{{.State.ExitCode}}' "$CONTAINER"); podman rm "$CONTAINER" > /dev/null; }

start_chroot() {
  # The image's environment (LOCD_DATA_DIR, LOCD_LOG_FORMAT ...) plus what `podman run -e`
  # would add; the listeners on loopback, as the chroot shares the host's network.
  local -a env
  mapfile -t env < <(podman image inspect --format '{{range .Config.Env}}{{println .}}{{end}}' "$IMAGE" | grep .)
  env+=(LOCD_LISTEN="127.0.0.1:$GRPC_PORT" LOCD_HTTP_LISTEN="127.0.0.1:$HTTP_PORT" LOCD_ALLOW_PLAINTEXT=true
        LOCD_ADMIN_KEY_FILE=/mnt/admin.key)
  env -i "${env[@]}" chroot --userspec="$user" "$MNT" /usr/bin/locd > "$WORK/locd.log" 2>&1 &
  PID=$!
}
stop_chroot() { kill -TERM "$PID"; rc=0; wait "$PID" || rc=$?; PID=""; }

# Runs the image's locctl against the daemon.
locctl() {
  if [ "$MODE" = run ]; then
    podman exec "$CONTAINER" /usr/bin/locctl --server 127.0.0.1:50051 "$@"
  else
    chroot --userspec="$user" "$MNT" /usr/bin/locctl --server "127.0.0.1:$GRPC_PORT" "$@"
  fi
}
start() { if [ "$MODE" = run ]; then start_run; else start_chroot; fi; }
stop() { if [ "$MODE" = run ]; then stop_run; else stop_chroot; fi; }
wait_serving() {
  for _ in $(seq 150); do
    if out=$(locctl --timeout 2 health 2> /dev/null); then echo "$out"; return 0; fi
    [ "$MODE" = chroot ] && ! kill -0 "$PID" 2> /dev/null && { cat "$WORK/locd.log" >&2; fail "locd exited"; }
    sleep 0.2
  done
  return 1
}

if [ -z "$MODE" ]; then
  if start_run 2> "$WORK/run.err" && sleep 1 && [ "$(podman inspect --format '{{.State.Running}}' "$CONTAINER" 2> /dev/null)" = true ]; then
    MODE=run
  else
    log "podman run failed ($(tail -1 "$WORK/run.err")); running the image's root filesystem with chroot"
    podman rm -f "$CONTAINER" > /dev/null 2>&1 || true
    MODE=chroot
  fi
elif [ "$MODE" = run ]; then
  start_run
fi
if [ "$MODE" = chroot ]; then
  MNT=$(podman image mount "$IMAGE")
  mount --bind /proc "$MNT/proc"
  mount --bind /dev "$MNT/dev"
  mount --bind "$WORK/data" "$MNT/var/lib/locd"
  mount --bind "$WORK/share" "$MNT/mnt"
  start_chroot
fi
log "mode: $MODE (gRPC 127.0.0.1:$GRPC_PORT, HTTP 127.0.0.1:$HTTP_PORT)"

# --- 4. the smoke test --------------------------------------------------------------------
t_test=$(date +%s)
health=$(wait_serving) || fail "health not SERVING within 30 s"
[ "$health" = SERVING ] || fail "health: '$health'"
log "health: $health"
locctl --key "$KEY" apply /mnt/warehouse.yaml > /dev/null || fail "locctl apply"
locctl --key "$KEY" --json simulate --tenant ct --site tenants/ct/sites/hall --vehicles 2 --duration 2 --keep \
  > "$WORK/simulate.json" || fail "locctl simulate"
stat() { echo "$1" | /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)[sys.argv[1]])' "$2"; }
before=$(locctl --key "$KEY" --json get tenants/ct/sites/hall/devices/veh-0001 --stats)
applied_before=$(stat "$before" events_applied)
accepted_before=$(stat "$before" accepted_seq)
[ "$applied_before" -gt 0 ] || fail "no events applied: $before"
metrics=$(curl -sS --max-time 5 "http://127.0.0.1:$HTTP_PORT/metrics") || fail "GET /metrics"
echo "$metrics" | grep -q '^locd_events_applied_total{tenant="ct"} [1-9]' || fail "/metrics shows no applied events of tenant ct"
log "applied $applied_before events to veh-0001; /metrics answers"

stop
[ "$rc" = 0 ] || fail "locd exited $rc after SIGTERM (expected 0)"
log "SIGTERM: exit 0; restarting on the same volume"
start
health=$(wait_serving) || fail "health not SERVING after the restart"
after=$(locctl --key "$KEY" --json get tenants/ct/sites/hall/devices/veh-0001 --stats)
applied_after=$(stat "$after" events_applied)
accepted_after=$(stat "$after" accepted_seq)
# Everything acknowledged is there; the events the reorder buffer held at SIGTERM were applied
# by the shutdown flush, so every accepted event is applied now.
[ "$accepted_after" = "$accepted_before" ] || fail "after the restart veh-0001 has accepted_seq $accepted_after, not $accepted_before"
[ "$applied_after" -ge "$applied_before" ] && [ "$applied_after" = "$accepted_after" ] ||
  fail "after the restart veh-0001 has $applied_after events applied (before: $applied_before, accepted: $accepted_after)"
locctl --key "$KEY" get tenants/acme/sites/dortmund > /dev/null || fail "the applied site is gone after the restart"
stop
[ "$rc" = 0 ] || fail "locd exited $rc after the second SIGTERM"
test_s=$(($(date +%s) - t_test))

echo "container-test: OK (mode: $MODE)"
echo "  image $IMAGE: $((size / 1000000)) MB ($(podman image inspect --format '{{.Size}}' "$BASE" | awk '{printf "%d", $1/1000000}') MB of it the base), user $user"
echo "  build ${build_s} s, smoke test ${test_s} s, total $(($(date +%s) - t_start)) s"
echo "  state kept across the restart: veh-0001 accepted_seq $accepted_after, $applied_after events applied ($applied_before before SIGTERM; the rest were in the reorder buffer), tenants ct and acme"
