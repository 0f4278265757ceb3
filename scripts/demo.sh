#!/usr/bin/env bash
# The README's main job: the demo experiment on the built-in simulator. Installs the Debian
# packages (idempotent), builds, then runs `lde experiment --config configs/experiments/demo.yaml`:
# Table I for v2xsim · setup 2 (pretrained, st, cp4adaptation, lde, lde-full, upper-bound) from the
# shipped models (models/, docs/models.md) on a reduced v2xsim domain, with label quality,
# bootstrap intervals, results.json and report.html. About 11 minutes on 2 cores after the build;
# a rerun continues where a killed one stopped and recomputes nothing finished.
#
# Environment: LDE_DEMO_OUT (default out/demo), LDE_DEMO_CONFIG (default
# configs/experiments/demo.yaml; configs/experiments/paper.yaml is the full matrix, tens of hours),
# LDE_DEMO_MINUTES (a time box; default none: the run stops resumably when it is reached),
# LDE_DEMO_JOBS (stages run side by side in worker processes; default: the number of cores).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${LDE_DEMO_OUT:-$root/out/demo}
config=${LDE_DEMO_CONFIG:-$root/configs/experiments/demo.yaml}
minutes=${LDE_DEMO_MINUTES:-0}
jobs=${LDE_DEMO_JOBS:-$(nproc)}  # stages side by side, one LibTorch thread each (docs/experiments.md)

# LibTorch's OpenMP threads spin between parallel regions unless told to wait passively: on 2
# cores spinning competes with the data loader and pillarization threads (measured before issue
# 17: CP inference 10 %, CP training 7 % faster with passive; re-measured after it: within ±3 % on
# single commands, this demo 3 min 44 s vs 3 min 59 s — never slower; docs/results.md).
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}

bash "$root/scripts/setup.sh"
LDE_BUILD_DIR=${LDE_BUILD_DIR:-$root/build} bash "$root/scripts/build.sh" -DLDE_BUILD_TESTS=OFF
lde=${LDE_BUILD_DIR:-$root/build}/lde

start=$(date +%s)
"$lde" experiment --config "$config" --out "$out" --max-minutes "$minutes" --jobs "$jobs"
echo "demo: $(( $(date +%s) - start )) s after the build; tables $out/tables.md, report $out/report.html"
