#!/usr/bin/env bash
# PointPillars end to end on the tiny profile: simulate a few frames, train 1 epoch, resume to 2,
# detect, eval --model; and the errors: a corrupt model (exit 3), an unknown profile (exit 2).
set -euo pipefail
lde=$1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$lde" simulate --preset source --sequences 2 --frames 2 --out "$tmp/data" >/dev/null
"$lde" train --data "$tmp/data" --profile tiny --epochs 1 --out "$tmp/model.pt" --threads 2 2>"$tmp/train.log"
test -s "$tmp/model.pt"
test -s "$tmp/model.pt.yaml"
grep -q "name: tiny" "$tmp/model.pt.yaml"
"$lde" train --data "$tmp/data" --profile tiny --epochs 2 --out "$tmp/model.pt" --resume 2>>"$tmp/train.log" \
  | grep -q "after epoch 2"
grep -q "resuming" "$tmp/train.log"

"$lde" detect --model "$tmp/model.pt" --data "$tmp/data" --split test --out "$tmp/pred.json" --limit 2
grep -q '"lde-detections"' "$tmp/pred.json"
grep -q '"profile": *"tiny"' "$tmp/pred.json"

"$lde" eval --model "$tmp/model.pt" --data "$tmp/data" --split test --json "$tmp/eval.json" >"$tmp/eval.txt"
grep -qi "ap" "$tmp/eval.txt"
test -s "$tmp/eval.json"

# A corrupt checkpoint is bad data (exit 3) with a message naming the file.
echo "not a model" >"$tmp/bad.pt"
set +e
"$lde" detect --model "$tmp/bad.pt" --data "$tmp/data" --split test --out "$tmp/p2.json" 2>"$tmp/err.txt"
rc=$?
set -e
test "$rc" -eq 3
grep -q "bad.pt" "$tmp/err.txt"
test ! -e "$tmp/p2.json"

# An unknown profile is a usage error (exit 2).
set +e
"$lde" train --data "$tmp/data" --profile nonexistent --epochs 1 --out "$tmp/m2.pt" 2>/dev/null
rc=$?
set -e
test "$rc" -eq 2
echo "nn smoke ok"
