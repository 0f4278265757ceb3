#!/usr/bin/env bash
# The CP model end to end on the tiny profile: simulate a few multi-agent frames, train-cp for a
# few steps from a single-agent checkpoint, detect with every sharing policy (accounting in each
# frame, budget held), late fusion, eval summarising the sharing; and the usage errors.
set -euo pipefail
lde=$1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$lde" simulate --preset v2xsim --sequences 2 --frames 2 --out "$tmp/data" >/dev/null
"$lde" train --data "$tmp/data" --profile tiny --epochs 1 --out "$tmp/model.pt" --threads 2 2>/dev/null >/dev/null
"$lde" train-cp --data "$tmp/data" --profile tiny --epochs 1 --init "$tmp/model.pt" --max-steps 2 \
  --out "$tmp/cp.pt" --threads 2 2>/dev/null | grep -q "CP checkpoint"

for share in all greedy random where2comm full; do
  budget=(--budget-ms 5); [[ $share == all || $share == full ]] && budget=()
  "$lde" detect --cp-model "$tmp/cp.pt" --share "$share" "${budget[@]}" --data "$tmp/data" --split test \
    --out "$tmp/$share.json" 2>/dev/null >/dev/null
  grep -q "\"share\": *\"$share\"" "$tmp/$share.json"
done
# Every frame of a planned run has its accounting; the budget is never exceeded.
python3 - "$tmp" <<'PY'
import json, sys
tmp = sys.argv[1]
for share in ["greedy", "random", "where2comm"]:
    d = json.load(open(f"{tmp}/{share}.json"))
    assert d["sharing"]["budget_ms"] == 5.0, d["sharing"]
    assert d["frames"], share
    for f in d["frames"]:
        s = f["sharing"]
        assert s["latency_ms"] <= 5.0 + 1e-9, (share, s["latency_ms"])
        assert len(s["cavs"]) >= 2, s  # v2xsim: 3-5 CAVs
        assert sum(c["packet_bytes"] for c in s["cavs"]) == s["packet_bytes"]
full = json.load(open(f"{tmp}/full.json"))
assert full["sharing"]["budget_ms"] is None
assert all(f["sharing"]["utility_captured"] >= f["sharing"]["utility_available"] - 1e-9 for f in full["frames"])
assert "sharing" not in json.load(open(f"{tmp}/all.json"))["frames"][0]
PY

"$lde" eval --pred "$tmp/greedy.json" --data "$tmp/data" --split test --visible-to any \
  --json "$tmp/eval.json" >"$tmp/eval.txt"
grep -q "sharing greedy, T = 5 ms" "$tmp/eval.txt"
python3 -c "import json,sys; j=json.load(open(sys.argv[1])); assert j['sharing']['frames_over_budget']==0" "$tmp/eval.json"

"$lde" detect --model "$tmp/model.pt" --share late --data "$tmp/data" --split test --out "$tmp/late.json" \
  2>/dev/null >/dev/null
grep -q '"share": *"late"' "$tmp/late.json"
# A CP checkpoint also runs under eval --model (every agent shares all).
"$lde" eval --model "$tmp/cp.pt" --data "$tmp/data" --split test --limit 1 >/dev/null 2>&1

# Usage errors (exit 2): both models, --share without a CP model, a bad budget.
for args in "--model $tmp/model.pt --cp-model $tmp/cp.pt" "--model $tmp/model.pt --share greedy" \
            "--cp-model $tmp/cp.pt --share greedy --budget-ms -3" "--cp-model $tmp/cp.pt --share late" \
            "--cp-model $tmp/cp.pt --share all --budget-ms 50" "--cp-model $tmp/cp.pt --share full --budget-ms 50" \
            "--model $tmp/model.pt --cell 8" "--model $tmp/model.pt --cp-model $tmp/cp.pt --share late"; do
  set +e
  # shellcheck disable=SC2086
  "$lde" detect $args --data "$tmp/data" --split test --out "$tmp/x.json" 2>"$tmp/err.txt"
  rc=$?
  set -e
  test "$rc" -eq 2 || { echo "expected exit 2 for: $args (got $rc)"; cat "$tmp/err.txt"; exit 1; }
done
test ! -e "$tmp/x.json"
echo "nn cp smoke ok"
