#!/usr/bin/env bash
# Configures and builds LDE into build/ (or $LDE_BUILD_DIR). Extra arguments go to CMake's configure
# step, e.g. scripts/build.sh -DLDE_BUILD_BENCH=ON.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${LDE_BUILD_DIR:-$root/build}
jobs=${LDE_JOBS:-$(nproc)}
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release "$@" >/dev/null
cmake --build "$build" --parallel "$jobs"
