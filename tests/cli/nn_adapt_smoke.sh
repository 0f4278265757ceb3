#!/usr/bin/env bash
# lde labels / lde adapt end to end on the tiny profile: a source detector and a CP model trained
# for a few steps, then every method's labels and adaptation on a small v2xsim domain, resume, the
# per-epoch record; and the errors (exit codes of docs/architecture.md, no half-written output).
set -uo pipefail
lde=$1
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
source "$(dirname "$0")/lib/check.bash"
fail=0

set -e
"$lde" simulate --preset source --sequences 2 --frames 2 --out "$T/src" >/dev/null 2>&1
"$lde" simulate --preset v2xsim --sequences 10 --frames 1 --out "$T/tgt" >/dev/null 2>&1
"$lde" train --data "$T/src" --profile tiny --epochs 1 --out "$T/pp.pt" --threads 2 >/dev/null 2>&1
"$lde" train-cp --data "$T/tgt" --profile tiny --epochs 1 --init "$T/pp.pt" --max-steps 2 --out "$T/cp.pt" \
  --threads 2 >/dev/null 2>&1
set +e

common=(--model "$T/pp.pt" --data "$T/tgt" --threads 2)
check "labels lde" 0 "wrote [0-9]+ labels" -- \
  "$lde" labels --method lde --cp-model "$T/cp.pt" "${common[@]}" --out "$T/labels_lde.json"
grep -q '"provenance"' "$T/labels_lde.json" && grep -q '"fov_filter": *true' "$T/labels_lde.json" &&
  grep -q '"recall30"' "$T/labels_lde.json" || { echo "FAIL provenance"; fail=1; }
check "labels cache hit" 0 "cached" -- \
  "$lde" labels --method lde --cp-model "$T/cp.pt" "${common[@]}" --out "$T/labels_lde2.json"

for m in pretrained adabn st sn cpd dota upper-bound cp4adaptation lde lde-full; do
  extra=()
  case $m in cp4adaptation|lde|lde-full) extra=(--cp-model "$T/cp.pt");; sn) extra=(--source-data "$T/src");; esac
  check "adapt $m" 0 "val AP@0.3/0.5/0.7 after epoch" -- \
    "$lde" adapt --method "$m" "${extra[@]}" "${common[@]}" --epochs 2 --lr 1e-4 --out "$T/$m.pt"
  test -s "$T/$m.pt" && test -s "$T/$m.json" || { echo "FAIL $m outputs"; fail=1; }
done
python3 - "$T" <<'PY' || fail=1
import json, sys
t = sys.argv[1]
for m in ["st", "sn", "cpd", "dota", "upper-bound", "lde"]:
    r = json.load(open(f"{t}/{m}.json"))
    assert r["method"] == m and r["finished"] and len(r["history"]) == 2, (m, r.get("history"))
    for e in r["history"]:
        assert e["val"] is not None and "ap50" in e["val"], e
r = json.load(open(f"{t}/lde.json"))
assert [e["tau"] for e in r["history"]] == [0.75, 0.75], r["history"]
sn = json.load(open(f"{t}/sn.json"))["sn"]
assert sn["delta_lwh_m"][0] > 0, sn  # v2xsim vehicles are longer than source's
assert json.load(open(f"{t}/dota.json"))["labels"]["method"] == "dota"
PY

# Ablation switches and a label file made by lde labels.
check "adapt lde --labels --no-curriculum" 0 "adapted" -- \
  "$lde" adapt --method lde --labels "$T/labels_lde.json" "${common[@]}" --epochs 1 --no-curriculum --out "$T/nc.pt"
check "adapt --sharing random --no-fov-filter" 0 "adapted" -- \
  "$lde" adapt --method lde --cp-model "$T/cp.pt" --sharing random --no-fov-filter "${common[@]}" --epochs 1 --out "$T/abl.pt"
# Interrupted, then resumed to the end.
check "adapt stopped" 0 "continue with --resume" -- \
  "$lde" adapt --method upper-bound "${common[@]}" --epochs 2 --max-steps 3 --out "$T/res.pt"
check "adapt resumed" 0 "adapted" -- \
  "$lde" adapt --method upper-bound "${common[@]}" --epochs 2 --resume --out "$T/res.pt"

# Errors: usage (2) for a missing CP model or an unknown method, bad data (3) for labels of
# another dataset; nothing written.
check "lde without --cp-model" 2 "needs --cp-model" -- "$lde" adapt --method lde "${common[@]}" --out "$T/e1.pt"
check "unknown method" 2 "unknown method" -- "$lde" adapt --method nope "${common[@]}" --out "$T/e2.pt"
check "labels of another dataset" 3 "labels are for" -- \
  "$lde" adapt --method lde --labels "$T/labels_lde.json" --model "$T/pp.pt" --data "$T/src" --out "$T/e3.pt"
check "sn without source" 2 "needs --source-data" -- "$lde" adapt --method sn "${common[@]}" --out "$T/e5.pt"
check "cp model for st" 2 "does not use a CP model" -- \
  "$lde" labels --method st --cp-model "$T/cp.pt" "${common[@]}" --out "$T/e4.json"
for f in e1.pt e2.pt e3.pt e4.json e5.pt; do test ! -e "$T/$f" || { echo "FAIL $f written"; fail=1; }; done
exit $fail
