#!/usr/bin/env bash
# Installs everything r2dlidar needs to build, run and test, from Debian 12 packages only:
#   bash scripts/setup.sh [--tests]
# Idempotent: packages already present are left alone, so a second run costs a dpkg query.
# Run as root on a fresh Debian 12 (bookworm) machine.
set -euo pipefail

packages=(
  build-essential cmake g++ pkg-config ninja-build
  libeigen3-dev libboost-dev libnlopt-cxx-dev libnlopt-dev libnanoflann-dev
  libspdlog-dev libfmt-dev catch2 libsystemd-dev libtomlplusplus-dev
  nlohmann-json3-dev libcli11-dev libusb-1.0-0-dev libexpected-dev
  # MRPT's independent SCIP 2.0 client, used by the interoperability tests.
  libmrpt-hwdrivers-dev
)
# With --tests: clang with libFuzzer, the sanitizer runtimes and llvm-symbolizer for their stacks
# (scripts/fuzz.sh, scripts/sanitize.sh; scripts/test.sh passes it). The demo does not need them.
if [ "${1:-}" = "--tests" ]; then
  packages+=(clang-16 libclang-rt-16-dev llvm-16)
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages already installed"
  exit 0
fi

as_root=()
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then
    as_root=(sudo)
  else
    echo "setup: missing packages: ${missing[*]}" >&2
    echo "setup: run this script as root to install them" >&2
    exit 1
  fi
fi

echo "setup: installing ${missing[*]}"
"${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq
"${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
