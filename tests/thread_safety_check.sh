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
status=0
for f in server/*.cc; do
  if ! "$CXX" -std=c++20 -fsyntax-only -Wthread-safety -Werror=thread-safety -Wno-unknown-warning-option \
      -I. -I"$GEN" -I/usr/include/eigen3 "$f" 2> /tmp/locd_tsa_$$.log; then
    if grep -q "thread-safety" /tmp/locd_tsa_$$.log; then
      cat /tmp/locd_tsa_$$.log >&2
      status=1
    else
      echo "thread-safety: $f does not compile with clang (not a lock error):" >&2
      head -5 /tmp/locd_tsa_$$.log >&2
      status=1
    fi
  fi
done
rm -f /tmp/locd_tsa_$$.log
[ $status -eq 0 ] && echo "thread-safety: server/*.cc clean"
exit $status
