#!/usr/bin/env bash
# lde experiment end to end (docs/experiments.md): the tiny experiment config produces every table,
# results.json and a report with its pictures; a rerun recomputes nothing; a corrupted artefact is
# detected and recomputed; a run killed (-9) at a random moment resumes and ends with the same
# results.json; a bad config is reported with its key and line before any work.
set -uo pipefail
lde=$1
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
source "$here/lib/check.bash"
fail=0

# --- the tiny experiment: every method, every table ----------------------------------------------
check "tiny experiment" 0 "experiment tiny done" -- \
  "$lde" experiment --config "$root/configs/experiments/tiny.yaml" --out "$T/tiny" --threads 2
for t in "Table I:" "Table I-b:" "Table II:" "Table III:" "Table IV:" "Table V:" "Table L:"; do
  grep -q "### $t" "$T/tiny/tables.md" || { echo "FAIL tables.md lacks $t"; fail=1; }
done
python3 - "$T/tiny" <<'PY' || fail=1
import json, os, sys
d = sys.argv[1]
r = json.load(open(f"{d}/results.json"))
assert r["complete"], "results.json not complete"
methods = {x["method"] for x in r["runs"]}
assert len(methods) == 10, methods
assert all(x["test"] is not None and "ap50" in x["test"] for x in r["runs"])
assert any(len(x["val_curve"]) == 2 for x in r["runs"] if x["method"] == "lde")
assert {t["id"] for t in r["tables"]} >= {"I", "I-b", "II", "III", "IV", "V", "L"}
assert r["intervals"], "no bootstrap intervals"
L = next(t for t in r["tables"] if t["id"] == "L")
assert [row[0] for row in L["rows"]] == ["st", "cp4adaptation", "lde"], L["rows"]
assert all(c not in ("", "…") for row in L["rows"] for c in row[1:]), L["rows"]
assert {x["method"] for x in r["runs"] if x["variant"].get("lr") == 0.001} == {"st", "cp4adaptation", "lde"}
html = open(f"{d}/report.html").read()
assert html.count("data:image/png;base64,") >= 2 and "<svg" in html and "Table V" in html
assert "<script" not in html
for f in os.listdir(f"{d}/figures"):
    assert os.path.getsize(f"{d}/figures/{f}") > 1000, f
PY

# --- a rerun recomputes nothing ------------------------------------------------------------------
cp "$T/tiny/results.json" "$T/results_first.json"
check "rerun: all cached" 0 "0 to run" -- \
  "$lde" experiment --config "$root/configs/experiments/tiny.yaml" --out "$T/tiny" --threads 2
grep -q "done: 0 stages run" "$T/out" || { echo "FAIL rerun ran stages"; fail=1; }
cmp -s "$T/results_first.json" "$T/tiny/results.json" || { echo "FAIL rerun changed results.json"; fail=1; }

# --- a corrupted artefact is detected and recomputed, not used -------------------------------------
victim=$(ls -d "$T"/tiny/store/eval/* | head -1)
printf 'garbage' >> "$victim/detections.json"
check "corrupt artefact recomputed" 0 "done: 1 stages run" -- \
  "$lde" experiment --config "$root/configs/experiments/tiny.yaml" --out "$T/tiny" --threads 2
grep -q "is corrupt" "$T/out" || { echo "FAIL no corruption warning"; fail=1; }
cmp -s "$T/results_first.json" "$T/tiny/results.json" || { echo "FAIL recomputed artefact changed results.json"; fail=1; }

# --- kill -9 at a random moment, then resume: the same results.json ---------------------------------
cp "$here/lib/mini_experiment.yaml" "$T/mini.yaml"
check "mini uninterrupted" 0 "experiment mini done" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/mini_a" --threads 1
for round in 1 2; do
  rm -rf "$T/mini_b"
  delay=$(python3 -c "import random; print(round(random.uniform(1.0, 12.0), 1))")
  "$lde" experiment --config "$T/mini.yaml" --out "$T/mini_b" --threads 1 >"$T/killed.log" 2>&1 &
  pid=$!
  sleep "$delay"
  kill -9 $pid 2>/dev/null
  wait $pid 2>/dev/null
  finished=$(find "$T/mini_b/store" -name done.json 2>/dev/null | wc -l)
  echo "     killed after ${delay}s ($(grep -c '\] stage ' "$T/killed.log") stages started, $finished finished)"
  check "mini resumed (round $round)" 0 "experiment mini done" -- \
    "$lde" experiment --config "$T/mini.yaml" --out "$T/mini_b" --threads 1
  # Nothing finished before the kill is redone: the resumed plan counts them as cached.
  grep -qE "stages: $finished cached" "$T/out" || { echo "FAIL resumed run redid finished stages"; grep "stages:" "$T/out"; fail=1; }
  cmp -s "$T/mini_a/results.json" "$T/mini_b/results.json" || {
    echo "FAIL resumed results.json differs from the uninterrupted one"; diff <(python3 -m json.tool "$T/mini_a/results.json") \
      <(python3 -m json.tool "$T/mini_b/results.json") | head -20; fail=1; }
done

# --- bad configs: named key and line, nothing done -------------------------------------------------
sed 's/^adapt: {epochs: 3/adapt: {epoch: 3/' "$T/mini.yaml" > "$T/bad_key.yaml"
check "unknown key" 2 "adapt.epoch.*unknown key.*line 17" -- \
  "$lde" experiment --config "$T/bad_key.yaml" --out "$T/bad"
sed 's/lr: 0.0001}/lr: -1}/' "$T/mini.yaml" > "$T/bad_value.yaml"
check "bad value" 2 "adapt.lr.*must be > 0" -- "$lde" experiment --config "$T/bad_value.yaml" --out "$T/bad"
sed 's/methods: \[pretrained/methods: [pretrainedx/' "$T/mini.yaml" > "$T/bad_method.yaml"
check "unknown method" 2 "methods\[0\]" -- "$lde" experiment --config "$T/bad_method.yaml" --out "$T/bad"
test ! -e "$T/bad" || { echo "FAIL a bad config created the output directory"; fail=1; }
check "dry run" 0 "stages: .* to run" -- "$lde" experiment --config "$T/mini.yaml" --out "$T/dry" --dry-run
test ! -e "$T/dry/store" || { echo "FAIL --dry-run wrote the store"; fail=1; }
exit $fail
