#!/usr/bin/env bash
# lde gt / lde eval end to end on the fixtures of tests/fixtures/eval: figures, exit codes, and that
# bad input names the file. Usage: eval_smoke.sh LDE_BINARY TESTS_DATA_DIR
set -u
LDE="$1"
D="$2/eval"
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
fail=0

# shellcheck source=lib/check.bash
source "$(dirname "${BASH_SOURCE[0]}")/lib/check.bash"

json_value() {  # json_value FILE KEY: the top-level number of KEY (first occurrence)
  grep -oE "^ \"$2\": [-0-9.e]+" "$1" | head -1 | awk '{print $2}'
}

# --- lde gt: the visibility rule on the tiny native dataset (see make_tiny_native.py) ----------
check "gt learner >=1"   0 "wrote 4 ground-truth boxes in 2 frames" -- "$LDE" gt --data "$D/tiny_native" --out "$T/g.json"
check "gt learner >=2"   0 "wrote 2 ground-truth boxes" -- "$LDE" gt --data "$D/tiny_native" --min-points 2 --out "$T/g2.json"
check "gt any agent"     0 "wrote 6 ground-truth boxes" -- "$LDE" gt --data "$D/tiny_native" --visible-to any --out "$T/g3.json"
check "gt all in range"  0 "wrote 6 ground-truth boxes" -- "$LDE" gt --data "$D/tiny_native" --split all --min-points 0 --out "$T/g4.json"
check "gt bad split"     2 "no split 'holdout'" -- "$LDE" gt --data "$D/tiny_native" --split holdout --out "$T/x.json"
check "gt bad rule"      2 "" -- "$LDE" gt --data "$D/tiny_native" --visible-to everyone --out "$T/x.json"
check "gt unknown data"  2 "no such file or directory" -- "$LDE" gt --data "$T/nope" --out "$T/x.json"
check "gt out dir gone"  3 "$T/none/g.json" -- "$LDE" gt --data "$D/tiny_native" --out "$T/none/g.json"

# --- lde eval: the OpenCOOD-reference fixture ------------------------------------------------------
check "eval fixture"     0 "^all +37\.30 +27\.72 +15\.39" -- "$LDE" eval --pred "$D/pred.json" --gt "$D/gt.json" --json "$T/e.json"
check "eval per-frame"   0 "per-frame" -- "$LDE" eval --pred "$D/pred.json" --gt "$D/gt.json" --per-frame-sort --json "$T/e2.json"
if command -v python3 >/dev/null; then
  check "reference global"    0 "agrees" -- python3 "$D/opencood_reference.py" --check "$T/e.json"
  check "reference per-frame" 0 "agrees" -- python3 "$D/opencood_reference.py" --check "$T/e2.json"
else
  echo "note: python3 not found; the 1e-9 agreement is still checked by test_eval (EvalFixture)"
fi
for k in ap30 ap50 ap70; do
  got="$(json_value "$T/e.json" "$k")"
  want="$(grep -A12 '"global"' "$D/expected.json" | grep -oE "\"$k\": [-0-9.e]+" | awk '{print $2}')"
  if awk -v a="$got" -v b="$want" 'BEGIN { d = a - b; if (d < 0) d = -d; exit !(a != "" && d < 1e-9) }'; then
    echo "ok   json $k = $got"
  else
    echo "FAIL json $k: lde '$got', reference '$want'"; fail=1
  fi
done
grep -q '"sort": "global"' "$T/e.json" || { echo "FAIL protocol sort not recorded"; fail=1; }
grep -q '"sort": "per-frame"' "$T/e2.json" || { echo "FAIL per-frame sort not recorded"; fail=1; }

# --- lde eval against a dataset, and against the GT file lde gt wrote -----------------------------
check "eval --data"      0 "^all +68\.75" -- "$LDE" eval --data "$D/tiny_native" --pred "$D/tiny_pred.json" --json "$T/e3.json"
check "eval --gt from gt" 0 "^all +68\.75" -- "$LDE" eval --gt "$T/g.json" --pred "$D/tiny_pred.json"
grep -q '"visible_to": "learner"' "$T/e3.json" || { echo "FAIL visibility rule not recorded"; fail=1; }
check "eval --data any"  0 "^all +45\.83" -- "$LDE" eval --data "$D/tiny_native" --visible-to any --pred "$D/tiny_pred.json"

# --- bad input ---------------------------------------------------------------------------------------
check "missing pred"     3 "$T/absent.json" -- "$LDE" eval --pred "$T/absent.json" --gt "$D/gt.json"
head -c 700 "$D/pred.json" > "$T/trunc.json"
check "truncated pred"   3 "$T/trunc.json.*malformed JSON" -- "$LDE" eval --pred "$T/trunc.json" --gt "$D/gt.json"
echo '{"format": "lde-detections", "version": 1, "coordinates": "learner", "frames": [{"sequence": "s0", "index": 0, "boxes": [{"x": 1, "y": 2, "z": 0, "l": 4, "w": 2, "h": 1.5, "yaw": 0, "class": "vehicle"}]}]}' > "$T/noscore.json"
check "pred without score" 3 "noscore.json: frames\[0\]\.boxes\[0\]\.score" -- "$LDE" eval --pred "$T/noscore.json" --data "$D/tiny_native"
# A label set (no scores) is scored for recall/precision with --labels (paper Table II).
check "labels = GT"      0 "IoU 0.5: recall 100.00  precision 100.00" -- "$LDE" eval --labels --pred "$D/gt.json" --gt "$D/gt.json" --json "$T/lq.json"
grep -q '"format": "lde-label-quality"' "$T/lq.json" || { echo "FAIL label-quality JSON"; fail=1; }
grep -q '"ap0.5"' "$T/lq.json" && { echo "FAIL label-quality JSON has an AP"; fail=1; }
check "labels no score"  0 "file order" -- "$LDE" eval --labels --pred "$T/noscore.json" --data "$D/tiny_native"
check "labels threshold" 2 "without a score" -- "$LDE" eval --labels --pred "$T/noscore.json" --data "$D/tiny_native" --score-threshold 0.5
sed 's/"index": 5,/"index": 6,/' "$D/pred.json" > "$T/extra_frame.json"
check "pred frame not in GT" 3 "extra_frame.json: frames\[1\].*not in the ground truth" -- "$LDE" eval --pred "$T/extra_frame.json" --gt "$D/gt.json"
sed 's/"version": 1/"version": 9/' "$D/gt.json" > "$T/v9.json"
check "wrong version"    3 "v9.json: version" -- "$LDE" eval --pred "$D/pred.json" --gt "$T/v9.json"
check "pred and model"   2 "" -- "$LDE" eval --pred "$D/pred.json" --model m.pt --gt "$D/gt.json"
check "no ground truth"  2 "exactly one of --gt" -- "$LDE" eval --pred "$D/pred.json"
check "gt with rule"     2 "" -- "$LDE" eval --pred "$D/pred.json" --gt "$D/gt.json" --min-points 3
"$LDE" eval --model m.pt --data "$D/tiny_native" >"$T/out" 2>&1
rc=$?
if grep -q "built without LibTorch" "$T/out"; then
  [[ $rc -eq 2 ]] && echo "ok   --model without LibTorch" || { echo "FAIL --model without LibTorch: exit $rc"; fail=1; }
else
  echo "note: this lde has a model predictor; --model m.pt exited $rc"
fi

exit $fail
