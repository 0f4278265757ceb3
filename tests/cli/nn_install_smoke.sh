#!/usr/bin/env bash
# Installed like a C++ tool (issue 14): `cmake --install BUILD --prefix P` puts lde, the profiles,
# the experiment configs and the shipped models under P, and the installed lde, run from a
# directory outside the checkout, finds its profiles and the experiment its shipped models.
set -uo pipefail
lde=$1
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
source "$(dirname "$0")/lib/check.bash"
fail=0
build=$(dirname "$lde")

check "cmake --install" 0 "" -- cmake --install "$build" --prefix "$T/p"
for f in bin/lde share/lde/configs/profiles/tiny.yaml share/lde/configs/experiments/demo.yaml share/lde/models/manifest.json; do
  test -e "$T/p/$f" || { echo "FAIL not installed: $f"; fail=1; }
done
cd "$T"  # outside the checkout
"$T/p/bin/lde" simulate --preset source --sequences 1 --frames 1 --out "$T/d" >/dev/null 2>&1
check "installed lde finds --profile tiny" 0 "trained to step" -- \
  "$T/p/bin/lde" train --data "$T/d" --profile tiny --epochs 1 --out "$T/m.pt" --threads 1
check "installed experiment finds the shipped models" 0 "shipped +source" -- \
  "$T/p/bin/lde" experiment --config "$T/p/share/lde/configs/experiments/demo.yaml" --out "$T/e" --dry-run
exit $fail
