#!/usr/bin/env bash
# lde filter end to end on a small simulated v2xsim dataset: labels that hold everything any agent
# sees are filtered against the learner's own cloud; each ablation switch changes what is removed;
# extra keys and the filter's options survive; bad input gives the documented exit codes.
# Usage: filter_smoke.sh LDE_BINARY TESTS_DATA_DIR
set -u
LDE="$1"
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
fail=0

# shellcheck source=lib/check.bash
source "$(dirname "${BASH_SOURCE[0]}")/lib/check.bash"
count() {  # count PATTERN: the first number after PATTERN in $T/out
  grep -oE -- "$1[0-9]+" "$T/out" | head -1 | grep -oE '[0-9]+$'
}

# A small dataset: 3 sequences of 1 frame (train/val/test one each).
check "simulate" 0 "wrote 3 frames" -- "$LDE" simulate --preset v2xsim --sequences 3 --frames 1 --seed 3 --out "$T/ds"
check "gt any" 0 "ground-truth boxes" -- "$LDE" gt --data "$T/ds" --split all --visible-to any --out "$T/any.json"
n_any=$(count "wrote ")
check "gt learner" 0 "ground-truth boxes" -- "$LDE" gt --data "$T/ds" --split all --out "$T/learner.json"
n_learner=$(count "wrote ")
if [[ -z "$n_any" || -z "$n_learner" || "$n_any" -le "$n_learner" ]]; then
  echo "FAIL fixture: expected more boxes seen by any agent ($n_any) than by the learner ($n_learner)"; fail=1
fi

# --- the filter with every rule ------------------------------------------------------------------
check "filter" 0 "fov filter: 3 frames, $n_any boxes in" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/f.json"
kept=$(count "boxes in, ")
los=$(count "not visible \(line of sight\): ")
if [[ -z "$kept" || "$kept" -ge "$n_any" || "$los" -eq 0 ]]; then
  echo "FAIL filter removed nothing by line of sight (kept $kept of $n_any, los $los)"; fail=1
else
  echo "ok   filter removes boxes the learner cannot see (kept $kept of $n_any)"
fi
grep -q '"learner_points"' "$T/f.json" || { echo "FAIL extra box keys not kept"; fail=1; }
grep -q '"fov_filter"' "$T/f.json" || { echo "FAIL filter options not recorded"; fail=1; }
grep -q '"ground_truth"' "$T/f.json" || { echo "FAIL top-level extra keys not kept"; fail=1; }

# --- each switch ---------------------------------------------------------------------------------
check "no rules" 0 "$n_any boxes in, $n_any kept" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/f0.json" --no-los --no-occlusion --no-range
check "no los" 0 "not visible \(line of sight\): 0 .*rule off" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/f1.json" --no-los
check "no los-points" 0 "by occupied voxels" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/f2.json" --no-los-points
grep -qE "rays blocked: [0-9]+ by closer accepted boxes, 0 by occupied voxels" "$T/out" || { echo "FAIL --no-los-points still blocked rays by voxels"; fail=1; }
check "range 10 m" 0 "out of range: [1-9]" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/f3.json" --range 10
check "no range" 0 "out of range: 0 .*rule off" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/f4.json" --range 10 --no-range
check "beam-gap auto" 0 "boxes in" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/fg.json" --beam-gap-auto
kept_gap=$(count "boxes in, ")
if [[ -z "$kept_gap" || "$kept_gap" -gt "$kept" ]]; then
  echo "FAIL --beam-gap-auto kept more ($kept_gap) than the plain occupancy ($kept)"; fail=1
fi
grep -q "learner LidarSpec mean beam spacing" "$T/fg.json" || { echo "FAIL --beam-gap-auto not recorded"; fail=1; }
check "limit 1" 0 "fov filter: 1 frames" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/f5.json" --limit 1
grep -q "not among the frames filtered" "$T/out" || { echo "FAIL --limit: dropped frames not reported"; fail=1; }
check "train split" 0 "fov filter: 1 frames" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --out "$T/f6.json"

# --- label quality: filtering raises precision against the learner's ground truth ------------------
if command -v python3 >/dev/null; then
  root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
  python3 "$root/scripts/jitter_labels.py" "$T/any.json" "$T/any_s.json"
  python3 "$root/scripts/jitter_labels.py" "$T/f.json" "$T/f_s.json"
  p_before=$("$LDE" eval --pred "$T/any_s.json" --gt "$T/learner.json" | awk '$1 == "all" {print $6}')
  p_after=$("$LDE" eval --pred "$T/f_s.json" --gt "$T/learner.json" | awk '$1 == "all" {print $6}')
  if awk -v a="$p_before" -v b="$p_after" 'BEGIN { exit !(a != "" && b != "" && b > a) }'; then
    echo "ok   precision@0.3 vs the learner's GT: $p_before -> $p_after"
  else
    echo "FAIL precision did not rise: $p_before -> $p_after"; fail=1
  fi
else
  echo "note: python3 not found; the precision check is skipped"
fi

# --- bad input -------------------------------------------------------------------------------------
check "missing labels" 3 "$T/absent.json" -- "$LDE" filter --labels "$T/absent.json" --data "$T/ds" --out "$T/x.json"
head -c 300 "$T/any.json" > "$T/trunc.json"
check "truncated labels" 3 "trunc.json" -- "$LDE" filter --labels "$T/trunc.json" --data "$T/ds" --out "$T/x.json"
sed 's/"coordinates": "learner"/"coordinates": "world"/' "$T/any.json" > "$T/world.json"
check "world coordinates" 3 "world.json: coordinates" -- "$LDE" filter --labels "$T/world.json" --data "$T/ds" --split all --out "$T/x.json"
python3 - "$T/any.json" "$T/dup.json" <<'PY' 2>/dev/null || echo '{}' > "$T/dup.json"
import json, sys
d = json.load(open(sys.argv[1])); d["frames"].append(d["frames"][0]); json.dump(d, open(sys.argv[2], "w"))
PY
if command -v python3 >/dev/null; then
  check "duplicate frame" 3 "dup.json: frames\[3\]" -- "$LDE" filter --labels "$T/dup.json" --data "$T/ds" --split all --out "$T/x.json"
fi
# --min-score (LDE's tau) drops low-confidence labels before the filter sees them.
python3 - "$T/any.json" "$T/scored.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
k = 0
for f in d["frames"]:
    for b in f["boxes"]:
        b["score"] = 0.1 if k % 2 == 0 else 0.9
        k += 1
json.dump(d, open(sys.argv[2], "w"))
PY
n_low=$(python3 -c "import json,sys; print(sum(1 for f in json.load(open(sys.argv[1]))['frames'] for b in f['boxes'] if b['score'] < 0.5))" "$T/scored.json")
check "min-score" 0 "dropped $n_low labels with score < 0.5" -- "$LDE" filter --labels "$T/scored.json" --data "$T/ds" --split all --out "$T/fs.json" --min-score 0.5
grep -q '"below_min_score": *'"$n_low" "$T/fs.json" || { echo "FAIL below_min_score not recorded"; fail=1; }
check "min-score unscored" 3 "needs scored labels" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/x.json" --min-score 0.5
check "bad min-score" 2 "--min-score" -- "$LDE" filter --labels "$T/scored.json" --data "$T/ds" --out "$T/x.json" --min-score 1.5
check "bad eps" 2 "eps.eps_min" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --out "$T/x.json" --eps-min 0.99
check "bad voxel" 2 "voxel_size_m" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --out "$T/x.json" --voxel 0
check "bad range" 2 "--range" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --out "$T/x.json" --range -5
check "bad split" 2 "holdout" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split holdout --out "$T/x.json"
check "out dir gone" 3 "$T/none/f.json" -- "$LDE" filter --labels "$T/any.json" --data "$T/ds" --split all --out "$T/none/f.json"
[[ ! -e "$T/x.json" ]] || { echo "FAIL a failed run left $T/x.json"; fail=1; }

exit $fail
