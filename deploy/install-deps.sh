#!/usr/bin/env bash
# Installs the Debian 12 packages locd needs, only those that are missing.
set -euo pipefail
pkgs=(cmake g++ make pkg-config libeigen3-dev nlohmann-json3-dev libyaml-cpp-dev libspdlog-dev
      libfmt-dev libcli11-dev libgtest-dev libgmock-dev libbenchmark-dev
      libgrpc++-dev libssl-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc
      librocksdb-dev
      clang-14 libclang-rt-14-dev  # clang: tests/fuzz (libFuzzer), tests/thread_safety_check.sh
      python3-grpcio python3-protobuf python3-pytest python3-matplotlib)  # clients/python
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "install-deps: installing ${missing[*]}" >&2
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
