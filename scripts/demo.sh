#!/usr/bin/env bash
# The README's main job: the most complete LDE pipeline that exists today, on the built-in
# simulator, end to end. Installs the Debian packages (idempotent), builds, then:
#   1. the three simulated domains: visibility statistics (what collaborative perception can add)
#      and a rendered frame of each;
#   2. pretrains the learner's PointPillars (`quick`) on `source` (time-boxed, resumable);
#   3. evaluates it on the `source`, `v2xsim` and `dair` test splits: the domain gap;
#   4. the FoV filter on labels holding every vehicle any agent sees (v2xsim adaptation split):
#      label recall/precision against the learner's own ground truth, before and after;
#   5. the greedy feature-sharing planner against its LP bound;
# and writes out/demo/summary.md (plus JSON and PNGs beside it).
#
# Environment: LDE_DEMO_OUT (default out/demo), LDE_DEMO_TRAIN_MINUTES (default 20),
# LDE_DEMO_EVAL_FRAMES (test frames per domain, default 75). A rerun resumes the training.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${LDE_DEMO_OUT:-$root/out/demo}
minutes=${LDE_DEMO_TRAIN_MINUTES:-20}
eval_frames=${LDE_DEMO_EVAL_FRAMES:-75}

bash "$root/scripts/setup.sh"
LDE_BUILD_DIR=${LDE_BUILD_DIR:-$root/build} bash "$root/scripts/build.sh" -DLDE_BUILD_TESTS=OFF
lde=${LDE_BUILD_DIR:-$root/build}/lde
mkdir -p "$out"
step() { printf '\n== %s\n' "$*" >&2; }

step "1/5 simulated domains: who sees what"
for p in source v2xsim dair; do
  "$lde" info "sim:$p" --sim-sequences 4 --sim-frames 25 > "$out/info_$p.txt"
  scale=8; [[ $p == dair ]] && scale=5
  "$lde" render "sim:$p" --split test --frame 12 --scale $scale --out "$out/scene_$p.png"
done

step "2/5 pretraining PointPillars (quick) on source for up to $minutes min"
model=$out/pp_quick_source.pt
resume=(); [[ -f $model ]] && resume=(--resume)
"$lde" train --data sim:source --profile quick --epochs 200 --max-minutes "$minutes" \
  --out "$model" "${resume[@]}"

step "3/5 the domain gap: source-trained detector on each domain's test split"
for p in source v2xsim dair; do
  "$lde" eval --model "$model" --data "sim:$p" --split test --limit "$eval_frames" \
    --json "$out/eval_$p.json" > "$out/eval_$p.txt"
done
"$lde" detect --model "$model" --data sim:v2xsim --split test --limit 13 --out "$out/det_v2xsim.json"
"$lde" render sim:v2xsim --split test --frame 12 --pred "$out/det_v2xsim.json" --out "$out/det_v2xsim.png"

step "4/5 FoV filter on any-agent labels (v2xsim adaptation split)"
"$lde" gt --data sim:v2xsim --split train --limit 100 --visible-to any --out "$out/labels_any.json"
"$lde" gt --data sim:v2xsim --split train --limit 100 --visible-to learner --out "$out/gt_learner.json"
python3 "$root/scripts/jitter_labels.py" "$out/labels_any.json" "$out/labels_any_scored.json" \
  --pos-sigma 0.3 --size-sigma 0.05 --yaw-sigma 0.05 --seed 1
"$lde" filter --labels "$out/labels_any_scored.json" --data sim:v2xsim --split train --limit 100 \
  --out "$out/labels_filtered.json" > "$out/filter.txt"
"$lde" eval --pred "$out/labels_any_scored.json" --gt "$out/gt_learner.json" --json "$out/labels_unfiltered_eval.json" > /dev/null
"$lde" eval --pred "$out/labels_filtered.json" --gt "$out/gt_learner.json" --json "$out/labels_filtered_eval.json" > /dev/null

step "5/5 greedy feature sharing vs the LP bound"
"$lde" share-gap --instances 20 --cavs 5 --grid 256 256 --cell 4 --res-m 0.4 --json "$out/share_gap.json" > "$out/share_gap.txt"

python3 - "$out" <<'PY'
import json, sys, os
out = sys.argv[1]
def j(name): return json.load(open(os.path.join(out, name)))
def ap(d, k):
    v = d.get(k)
    return "n/a" if v is None else f"{100*v:.1f}"
lines = ["# LDE demo summary", "",
         "Source-trained PointPillars (`quick`), test splits (AP %, BEV IoU, DESIGN §11 rule):", "",
         "| domain | AP@0.3 | AP@0.5 | AP@0.7 |", "|---|---|---|---|"]
for p in ["source", "v2xsim", "dair"]:
    d = j(f"eval_{p}.json")
    lines.append(f"| {p} | {ap(d,'ap30')} | {ap(d,'ap50')} | {ap(d,'ap70')} |")
lines += ["", "FoV filter on labels of every vehicle any agent sees (jittered), against the learner's own",
          "ground truth (v2xsim adaptation split, 100 frames):", "",
          "| labels | recall@0.3 | precision@0.3 | recall@0.5 | precision@0.5 |", "|---|---|---|---|---|"]
def pct(v): return "n/a" if v is None else f"{100*v:.1f}"
for name, f in [("unfiltered", "labels_unfiltered_eval.json"), ("FoV-filtered", "labels_filtered_eval.json")]:
    d = j(f)
    lines.append(f"| {name} | {pct(d['recall30'])} | {pct(d['precision30'])} | "
                 f"{pct(d['recall50'])} | {pct(d['precision50'])} |")
lines += ["", "Pictures: scene_source.png, scene_v2xsim.png, scene_dair.png, det_v2xsim.png",
          "(predictions red, ground truth green). Details: info_*.txt, eval_*.txt, filter.txt, share_gap.txt."]
open(os.path.join(out, "summary.md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
echo "demo: results in $out" >&2
