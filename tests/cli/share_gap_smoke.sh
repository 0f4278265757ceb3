#!/usr/bin/env bash
# lde share-gap end to end: the summary and JSON are written, greedy never beats the exact optimum
# nor the LP bound, the same seed gives the same JSON, and bad flags are usage errors (exit 2).
# Usage: share_gap_smoke.sh LDE_BINARY TESTS_DATA_DIR
set -u
LDE="$1"
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
fail=0

# shellcheck source=lib/check.bash
source "$(dirname "${BASH_SOURCE[0]}")/lib/check.bash"

check "small instances" 0 "greedy / exact +mean" -- \
  "$LDE" share-gap --instances 12 --cavs 3 --grid 32 32 --cell 8 --res-m 3.2 --seed 4 --json "$T/a.json"
check "same seed, same result" 0 "" -- \
  "$LDE" share-gap --instances 12 --cavs 3 --grid 32 32 --cell 8 --res-m 3.2 --seed 4 --json "$T/b.json"
# Timings differ between runs; everything else must not.
if ! diff <(grep -v '"mean"\|"min"\|_ms"' "$T/a.json" | grep -v '^ *[0-9.e-]*,\?$') \
          <(grep -v '"mean"\|"min"\|_ms"' "$T/b.json" | grep -v '^ *[0-9.e-]*,\?$') >/dev/null; then
  echo "FAIL same seed gave different instances"; fail=1
fi
# Per instance: greedy ≤ exact ≤ LP bound (tolerance for rounding).
if ! python3 - "$T/a.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
assert j["exact_solved"] == 12, j["exact_solved"]
for r in j["per_instance"]:
    assert r["greedy"] <= r["exact"] * (1 + 1e-9) + 1e-12, r
    assert r["exact"] <= r["lp_bound"] * (1 + 1e-9) + 1e-12, r
    assert r["greedy_latency_ms"] <= r["budget_ms"] * (1 + 1e-12), r
    assert r["random"] <= r["exact"] * (1 + 1e-9) + 1e-12, r
PY
then
  echo "FAIL per-instance bounds"; fail=1
else
  echo "ok   greedy <= exact <= LP, budget held"
fi
check "fixed budget, fp16, LP only" 0 "greedy / LP bound +mean" -- \
  "$LDE" share-gap --instances 3 --cavs 5 --grid 96 80 --cell 4 --res-m 0.8 --budget-ms 2 --dtype fp16 --exact off
check "bad grid" 2 "--grid" -- "$LDE" share-gap --grid 0 4
check "bad dtype" 2 "dtype" -- "$LDE" share-gap --dtype bf16 --instances 1
check "bad exact" 2 "--exact" -- "$LDE" share-gap --exact maybe
exit $fail
