#!/usr/bin/env bash
# The README's test command: installs the Debian packages (idempotent), builds with the tests and
# runs every test through CTest.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/setup.sh"
LDE_BUILD_DIR=${LDE_BUILD_DIR:-$root/build} bash "$root/scripts/build.sh" -DLDE_BUILD_TESTS=ON "$@"
cd "${LDE_BUILD_DIR:-$root/build}"
ctest --output-on-failure --timeout 900 -j "$(nproc)"
