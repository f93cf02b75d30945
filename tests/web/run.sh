#!/usr/bin/env bash
# Runs a node script of tests/web/ (map_test.js, bench_webmap.js) after installing its one npm
# dependency, puppeteer-core (it drives Debian's chromium and downloads no browser), from the
# committed package-lock.json into tests/web/node_modules (git-ignored) when it is missing or stale.
set -euo pipefail
cd "$(dirname "$0")"
command -v node >/dev/null || { echo "run.sh: node not found: deploy/install-deps.sh installs nodejs and npm" >&2; exit 1; }
if ! cmp -s package-lock.json node_modules/.locd-lock 2>/dev/null; then
  command -v npm >/dev/null || { echo "run.sh: npm not found: deploy/install-deps.sh installs it" >&2; exit 1; }
  echo "run.sh: npm ci (tests/web/node_modules)" >&2
  npm ci --no-audit --no-fund --loglevel=error >&2
  cp package-lock.json node_modules/.locd-lock
fi
script="$1"
shift
exec node "$script" "$@"
