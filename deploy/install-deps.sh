#!/usr/bin/env bash
# Installs the Debian 12 packages locd needs, only those that are missing.
#   LOCD_DEPS=build  deploy/install-deps.sh   # what compiling locd and locctl needs (deploy/Dockerfile)
#   deploy/install-deps.sh                    # everything: build + tests, benchmarks, fuzzing, scripts
set -euo pipefail
build=(cmake g++ make pkg-config libeigen3-dev nlohmann-json3-dev libyaml-cpp-dev libspdlog-dev
       libfmt-dev libcli11-dev
       libgrpc++-dev libssl-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc
       librocksdb-dev
       prometheus-cpp-dev   # /metrics: prometheus-cpp core + civetweb (server/http_server.cc)
       libcpp-httplib-dev)  # webhooks: the HTTP(S) client of zone deliveries (server/webhooks.cc)
test=(libgtest-dev libgmock-dev libbenchmark-dev
      clang-14 libclang-rt-14-dev  # clang: tests/fuzz (libFuzzer), tests/thread_safety_check.sh
      curl                         # tests/server/server_metrics_test.cc scrapes /metrics with it
      openssl                      # TLS tests make their certificates with the openssl CLI
      python3-yaml                 # tests/deploy/k8s_manifests_test.py
      python3-grpcio python3-protobuf python3-pytest  # tests/python: the Python client (clients/python)
      nginx                        # deploy/scale-out-test.sh: the tenant-routing proxy (grpc_pass)
      chromium fonts-dejavu-core)  # tests/web: the web map in headless chromium (web_map_browser_test)
case "${LOCD_DEPS:-all}" in
  build) pkgs=("${build[@]}") ;;
  all) pkgs=("${build[@]}" "${test[@]}") ;;
  *) echo "install-deps: LOCD_DEPS must be build or all, not '${LOCD_DEPS}'" >&2; exit 2 ;;
esac
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# tests/web/run.sh: node and npm (npm ci installs puppeteer-core, which drives chromium). By
# command, not by package: a node from elsewhere (e.g. with its own npm) is kept as it is.
if [ "${LOCD_DEPS:-all}" = all ]; then
  command -v node >/dev/null || missing+=(nodejs)
  command -v npm >/dev/null || missing+=(npm)
fi
if ((${#missing[@]})); then
  echo "install-deps: installing ${missing[*]}" >&2
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
