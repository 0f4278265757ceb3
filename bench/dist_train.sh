#!/usr/bin/env bash
# Data-parallel training on this machine (docs/distributed.md): steps/s and frames/s of `lde train`
# for 1 rank x T threads against R ranks x T/R threads at the same total batch and steps, with
# SyncBN (the default) and with --local-bn, and the all-reduce time and bytes per step (gradients;
# SyncBN's statistics and gradient sums). Usage:
#   bench/dist_train.sh LDE [PROFILE=quick] [STEPS=20] [TOTAL_BATCH=2] [THREADS=2]
# Simulates a small `source` dataset into a scratch directory first (not timed).
set -euo pipefail
lde=$(realpath "$1")
profile=${2:-quick}
steps=${3:-20}
batch=${4:-2}
threads=${5:-2}
ranks=2
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT

"$lde" simulate --preset source --sequences 4 --frames 10 --out "$T/data" >/dev/null
common=(--data "$T/data" --profile "$profile" --epochs 1000 --max-steps "$steps" --no-augment)
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"

# Training seconds from the closing line ("... (last loss L, 41.2s); ..." or "..., 2m05s); ..." or
# "..., 1h02m); ...": format_duration, issue 18).
seconds() {
  sed -nE 's/.*\(last loss [^,]*, ([0-9hms.]+)\); .*/\1/p' "$1" | tail -n 1 |
    awk '{ t = $0; s = 0
           if (match(t, /^[0-9]+h/)) { s += 3600 * substr(t, 1, RLENGTH - 1); t = substr(t, RLENGTH + 1) }
           if (match(t, /^[0-9]+m/)) { s += 60 * substr(t, 1, RLENGTH - 1); t = substr(t, RLENGTH + 1) }
           if (match(t, /^[0-9.]+s/)) { s += substr(t, 1, RLENGTH - 1) }
           print s }'
}

"$lde" train "${common[@]}" --batch-size "$batch" --threads "$threads" --out "$T/one.pt" >"$T/one.out" 2>"$T/one.err"
s1=$(seconds "$T/one.out")
"$lde" launch --nproc "$ranks" --master-port 0 -- lde train "${common[@]}" --batch-size $((batch / ranks)) \
  --threads $((threads / ranks)) --out "$T/two.pt" >"$T/two.out" 2>"$T/two.err"
s2=$(seconds "$T/two.out")
ar=$(grep -oE "gradient all-reduce [0-9.]+ ms and [0-9.]+ MB per step; BatchNorm .*" "$T/two.err" | tail -n 1)
"$lde" launch --nproc "$ranks" --master-port 0 -- lde train "${common[@]}" --batch-size $((batch / ranks)) \
  --threads $((threads / ranks)) --local-bn --out "$T/local.pt" >"$T/local.out" 2>"$T/local.err"
s3=$(seconds "$T/local.out")
ar3=$(grep -oE "gradient all-reduce [0-9.]+ ms and [0-9.]+ MB per step" "$T/local.err" | tail -n 1)

awk -v s1="$s1" -v s2="$s2" -v s3="$s3" -v ar3="$ar3" -v n="$steps" -v b="$batch" -v t="$threads" -v r="$ranks" -v ar="$ar" 'BEGIN {
  printf "1 rank  x %d threads, batch %d:          %6.1f s  %.3f steps/s  %.2f frames/s\n", t, b, s1, n / s1, n * b / s1;
  printf "%d ranks x %d thread(s), batch %d per rank, SyncBN:   %6.1f s  %.3f steps/s  %.2f frames/s\n", r, t / r, b / r, s2, n / s2, n * b / s2;
  printf "  %s (rank 0)\n", ar;
  printf "%d ranks x %d thread(s), batch %d per rank, local BN: %6.1f s  %.3f steps/s  %.2f frames/s\n", r, t / r, b / r, s3, n / s3, n * b / s3;
  printf "  %s (rank 0)\n", ar3;
}'
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
