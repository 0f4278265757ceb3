#!/usr/bin/env bash
# The README's main job: the most complete LDE pipeline that exists today, on the built-in
# simulator, end to end. Installs the Debian packages (idempotent), builds, then:
#   1. the three simulated domains: visibility statistics (what collaborative perception can add)
#      and a rendered frame of each;
#   2. pretrains the learner's PointPillars (`quick`) on `source` (time-boxed, resumable);
#   3. evaluates it on the `source`, `v2xsim` and `dair` test splits: the domain gap;
#   4. trains the collaborative-perception model from it on `source` (time-boxed, a step decay of
#      the learning rate, resumable) and
#      compares single-agent, late fusion and CP with greedy feature sharing under T = 300 ms on
#      the `v2xsim` test split, against the learner's and any agent's ground truth;
#   5. CP pseudo labels on the v2xsim adaptation split through the FoV filter: label recall and
#      precision (tau = 0.25) of the learner's own detections, CP labels, filtered CP labels;
#   6. the greedy feature-sharing planner against its LP bound;
# and writes out/demo/summary.md (plus JSON and PNGs beside it).
#
# Environment: LDE_DEMO_OUT (default out/demo), LDE_DEMO_TRAIN_MINUTES (default 20),
# LDE_DEMO_CP_MINUTES (default 15), LDE_DEMO_EVAL_FRAMES (test frames per domain, default 75),
# LDE_DEMO_LABEL_FRAMES (adaptation frames for step 5, default 100). A rerun resumes the trainings.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${LDE_DEMO_OUT:-$root/out/demo}
minutes=${LDE_DEMO_TRAIN_MINUTES:-20}
cp_minutes=${LDE_DEMO_CP_MINUTES:-15}
eval_frames=${LDE_DEMO_EVAL_FRAMES:-75}
label_frames=${LDE_DEMO_LABEL_FRAMES:-100}

# LibTorch's OpenMP threads spin between parallel regions unless told to wait passively: on 2
# cores spinning competes with the data loader and pillarization threads (measured: CP inference
# 10 %, CP training 7 % faster with passive; docs/results.md).
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}

bash "$root/scripts/setup.sh"
LDE_BUILD_DIR=${LDE_BUILD_DIR:-$root/build} bash "$root/scripts/build.sh" -DLDE_BUILD_TESTS=OFF
lde=${LDE_BUILD_DIR:-$root/build}/lde
mkdir -p "$out"
step() { printf '\n== %s\n' "$*" >&2; }

step "1/6 simulated domains: who sees what"
for p in source v2xsim dair; do
  "$lde" info "sim:$p" --sim-sequences 4 --sim-frames 25 > "$out/info_$p.txt"
  scale=8; [[ $p == dair ]] && scale=5
  "$lde" render "sim:$p" --split test --frame 12 --scale $scale --out "$out/scene_$p.png"
done

step "2/6 pretraining PointPillars (quick) on source for up to $minutes min"
model=$out/pp_quick_source.pt
resume=(); [[ -f $model ]] && resume=(--resume)
"$lde" train --data sim:source --profile quick --epochs 200 --max-minutes "$minutes" \
  --out "$model" "${resume[@]}"

step "3/6 the domain gap: source-trained detector on each domain's test split"
for p in source v2xsim dair; do
  "$lde" eval --model "$model" --data "sim:$p" --split test --limit "$eval_frames" \
    --json "$out/eval_$p.json" > "$out/eval_$p.txt"
done
"$lde" detect --model "$model" --data sim:v2xsim --split test --limit 13 --out "$out/det_v2xsim.json"
"$lde" render sim:v2xsim --split test --frame 12 --pred "$out/det_v2xsim.json" --out "$out/det_v2xsim.png"

step "4/6 collaborative perception (quick) from that detector, for up to $cp_minutes min"
# A step decay (docs/results.md: at the pretraining rate throughout, CP training damaged the
# detector's boxes): two thirds of the time at the profile's lr 0.002 from the single-agent
# checkpoint, the last third resumed at 0.0002. A rerun continues at 0.0002.
cp=$out/cp_quick_source.pt
cp_train=("$lde" train-cp --data sim:source --profile quick --epochs 200 --out "$cp")
if [[ ! -f $cp ]]; then
  "${cp_train[@]}" --init "$model" --max-minutes "$(awk -v m="$cp_minutes" 'BEGIN { print m * 2 / 3 }')"
fi
"${cp_train[@]}" --resume --lr 0.0002 --max-minutes "$(awk -v m="$cp_minutes" 'BEGIN { print m / 3 }')"
v2x=(--data sim:v2xsim --split test --limit "$eval_frames")
"$lde" detect --model "$model" "${v2x[@]}" --out "$out/cp_single.json"
"$lde" detect --model "$model" --share late "${v2x[@]}" --out "$out/cp_late.json"
"$lde" detect --cp-model "$cp" --share greedy --budget-ms 300 "${v2x[@]}" --out "$out/cp_greedy.json"
for m in single late greedy; do
  for vis in learner any; do
    "$lde" eval --pred "$out/cp_$m.json" "${v2x[@]}" --visible-to $vis --json "$out/eval_cp_${m}_$vis.json" \
      > "$out/eval_cp_${m}_$vis.txt"
  done
done

step "5/6 CP pseudo labels through the FoV filter (v2xsim adaptation split, $label_frames frames)"
adapt=(--data sim:v2xsim --split train --limit "$label_frames")
"$lde" detect --model "$model" "${adapt[@]}" --out "$out/labels_own.json"
"$lde" detect --cp-model "$cp" --share greedy --budget-ms 300 "${adapt[@]}" --out "$out/labels_cp.json"
"$lde" filter --labels "$out/labels_cp.json" "${adapt[@]}" --min-score 0.25 --out "$out/labels_cp_filtered.json" \
  > "$out/filter.txt"
for l in own cp cp_filtered; do
  "$lde" eval --labels --pred "$out/labels_$l.json" "${adapt[@]}" --score-threshold 0.25 \
    --json "$out/label_quality_$l.json" > "$out/label_quality_$l.txt"
done

step "6/6 greedy feature sharing vs the LP bound"
"$lde" share-gap --instances 20 --cavs 5 --grid 256 256 --cell 4 --res-m 0.4 --json "$out/share_gap.json" > "$out/share_gap.txt"

python3 - "$out" <<'PY'
import json, sys, os
out = sys.argv[1]
def j(name): return json.load(open(os.path.join(out, name)))
def pct(v): return "n/a" if v is None else f"{100*v:.1f}"
lines = ["# LDE demo summary", "",
         "Source-trained PointPillars (`quick`), test splits (AP %, BEV IoU, DESIGN §11 rule):", "",
         "| domain | AP@0.3 | AP@0.5 | AP@0.7 |", "|---|---|---|---|"]
for p in ["source", "v2xsim", "dair"]:
    d = j(f"eval_{p}.json")
    lines.append(f"| {p} | {pct(d['ap30'])} | {pct(d['ap50'])} | {pct(d['ap70'])} |")
lines += ["", "Collaborative perception on the v2xsim test split (AP %; ground truth: objects with points",
          "in the learner's scan / in any agent's scan):", "",
          "| detector | AP@0.5 learner | AP@0.5 any | AP@0.3 any | bytes/frame |", "|---|---|---|---|---|"]
for m, name in [("single", "single agent"), ("late", "late fusion (boxes)"), ("greedy", "CP, greedy sharing, T = 300 ms")]:
    dl, da = j(f"eval_cp_{m}_learner.json"), j(f"eval_cp_{m}_any.json")
    sh = da.get("sharing")
    sent = "—" if sh is None else "%.0f" % sh["packet_bytes"]
    lines.append(f"| {name} | {pct(dl['ap50'])} | {pct(da['ap50'])} | {pct(da['ap30'])} | {sent} |")
lines += ["", "Pseudo labels on the v2xsim adaptation split (score >= 0.25) against the learner's own ground",
          "truth (recall / precision %):", "",
          "| labels | recall@0.3 | precision@0.3 | recall@0.5 | precision@0.5 |", "|---|---|---|---|---|"]
for name, l in [("learner's own detections", "own"), ("CP labels", "cp"), ("CP labels, FoV-filtered", "cp_filtered")]:
    d = j(f"label_quality_{l}.json")
    lines.append(f"| {name} | {pct(d['recall30'])} | {pct(d['precision30'])} | "
                 f"{pct(d['recall50'])} | {pct(d['precision50'])} |")
lines += ["", "Pictures: scene_source.png, scene_v2xsim.png, scene_dair.png, det_v2xsim.png",
          "(predictions red, ground truth green). Details: info_*.txt, eval_*.txt, filter.txt, share_gap.txt."]
open(os.path.join(out, "summary.md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
echo "demo: results in $out" >&2
