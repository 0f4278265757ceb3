#!/usr/bin/env bash
# The README's test command: installs the Debian packages (idempotent), builds with the tests and
# runs every test through CTest.
#   scripts/test.sh --sanitize   instead: the torch-free modules and their tests (the fuzz
#                                regression runs and the CLI tests included) under ASan + UBSan
#                                (-DLDE_SANITIZE=ON) in build-san/. Not part of the default run:
#                                its cold build alone is ~105 CPU-minutes here (docs/reliability.md).
#   scripts/test.sh --slurm      instead: installs Debian's Slurm (slurmctld, slurmd, slurm-client,
#                                munge), builds, and runs tests/cli/nn_slurm_real.sh: a single-node
#                                Slurm started on this machine runs a small experiment (needs root).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/setup.sh"
if [[ ${1:-} == --sanitize ]]; then
  shift
  build=${LDE_BUILD_DIR:-$root/build-san}
  LDE_BUILD_DIR=$build bash "$root/scripts/build.sh" -DLDE_BUILD_TESTS=ON -DLDE_SANITIZE=ON "$@"
  cd "$build"
  # Leaks are reported too; UBSan stops at the first finding (-fno-sanitize-recover).
  ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1} UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1} \
    ctest --output-on-failure --timeout 900 -j "$(nproc)"
  exit
fi
if [[ ${1:-} == --slurm ]]; then
  shift
  bash "$root/scripts/setup.sh" slurmctld slurmd slurm-client munge
  LDE_BUILD_DIR=${LDE_BUILD_DIR:-$root/build} bash "$root/scripts/build.sh" -DLDE_BUILD_TESTS=ON "$@"
  cd "${LDE_BUILD_DIR:-$root/build}"
  LDE_TEST_SLURM=1 ctest --output-on-failure --timeout 900 -R '^cli\.nn_slurm_real$'
  exit
fi
LDE_BUILD_DIR=${LDE_BUILD_DIR:-$root/build} bash "$root/scripts/build.sh" -DLDE_BUILD_TESTS=ON "$@"
cd "${LDE_BUILD_DIR:-$root/build}"
ctest --output-on-failure --timeout 900 -j "$(nproc)"
