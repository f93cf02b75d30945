#!/usr/bin/env bash
# Prints the Debian packages that hold the shared libraries the given binaries load (ldd), one
# per line — the runtime stage of deploy/Dockerfile installs exactly these, so the image never
# lists libraries by hand and never drifts from what the build linked.
#   deploy/runtime-packages.sh build/server/locd build/clients/locctl
set -euo pipefail
(($#)) || { echo "usage: $0 BINARY..." >&2; exit 2; }
for bin in "$@"; do
  [ -x "$bin" ] || { echo "runtime-packages: '$bin' is not an executable" >&2; exit 2; }
  if ldd "$bin" | grep -q "not found"; then
    echo "runtime-packages: '$bin' has unresolved libraries:" >&2
    ldd "$bin" | grep "not found" >&2
    exit 1
  fi
  ldd "$bin" | awk '$2 == "=>" && $3 ~ /^\// {print $3} $1 ~ /^\// {print $1}'
done | sort -u | while read -r lib; do
  # Merged /usr: dpkg may know the file under /lib or /usr/lib, or only by its real path.
  real=$(readlink -f "$lib")
  for p in "$lib" "$real" "${lib#/usr}" "/usr$lib" "${real#/usr}" "/usr$real"; do
    if pkg=$(dpkg -S "$p" 2>/dev/null); then echo "${pkg%%:*}"; continue 2; fi
  done
  echo "runtime-packages: no package holds '$lib'" >&2
  exit 1
done | sort -u
