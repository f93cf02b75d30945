#!/usr/bin/env bash
# Clang thread-safety analysis of server/: compiles every server source with clang++
# -Wthread-safety -Werror=thread-safety (syntax only), so a field annotated LOCD_GUARDED_BY
# (server/thread_annotations.h) that is touched without its lock fails the check. Needs the
# generated protobuf headers of a build dir (default build). Registered as a ctest test when
# clang++ is available.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${1:-${LOCD_BUILD_DIR:-build}}
CXX=$(command -v clang++-14 || command -v clang++ || true)
[ -n "$CXX" ] || { echo "thread-safety: no clang++; skipped"; exit 0; }
GEN=$BUILD/proto/gen
[ -d "$GEN/locd/v1" ] || { echo "thread-safety: $GEN has no generated headers (build first)" >&2; exit 1; }
# One clang per file, as many in parallel as there are cores.
check() {
  local f=$1 log
  log=$(mktemp)
  if ! "$CXX" -std=c++20 -fsyntax-only -Wthread-safety -Werror=thread-safety -Wno-unknown-warning-option \
      -I. -I"$GEN" -I/usr/include/eigen3 "$f" 2> "$log"; then
    if grep -q "thread-safety" "$log"; then
      cat "$log" >&2
    else
      echo "thread-safety: $f does not compile with clang (not a lock error):" >&2
      head -5 "$log" >&2
    fi
    rm -f "$log"
    return 1
  fi
  rm -f "$log"
}
export -f check
export CXX GEN
if ls server/*.cc | xargs -P "$(nproc)" -n 1 bash -c 'check "$0"'; then
  echo "thread-safety: server/*.cc clean"
  exit 0
fi
exit 1
