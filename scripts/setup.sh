#!/usr/bin/env bash
# Installs the system packages issgeo needs on Debian 12, only when missing.
# Called by both README commands and by .ci/run; safe to run again (it only
# checks when everything is present). Needs root or sudo for apt-get.
set -euo pipefail

# Debian package -> a file that proves it is installed.
need=()
check() { [ -e "$2" ] || need+=("$1"); }
check libgdal-dev   /usr/include/gdal/gdal.h
check gdal-bin      /usr/bin/gdalwarp
check pkg-config    /usr/bin/pkg-config
check libclang-dev  /usr/lib/llvm-14/lib/libclang.so
check clang         /usr/bin/clang
check gcc           /usr/bin/gcc
check g++           /usr/bin/g++
check valgrind      /usr/bin/valgrind
check python3       /usr/bin/python3
check make          /usr/bin/make
check binutils      /usr/bin/nm
check chromium      /usr/bin/chromium   # headless screenshot test of report/index.html

if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing ${need[*]}" >&2
  SUDO=""
  if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >&2
fi

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install the Rust toolchain (rustup) first" >&2
  exit 1
fi
