#!/usr/bin/env bash
# Crash safety of `lde train`, `lde train-cp` and `lde adapt` (issue 15): kill -9 at seeded random moments, then
# `--resume` (or a fresh rerun when the kill came before the first checkpoint). The finished
# checkpoint must hold exactly the tensors of an uninterrupted run (model and Adam state), and a
# checkpoint left by a kill must be loadable (the resume loads it; a torn file would be exit 3).
# Tiny profile, one thread, seeded, a checkpoint after every step so kills land between them.
# Prints one table row per kill. Usage: nn_crash_train.sh LDE_BINARY TESTS_DATA_DIR [KILLS]
set -u
LDE="$1"
kills=${3:-${LDE_CRASH_KILLS:-4}}  # per command
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
fail=0
RANDOM=${LDE_CRASH_SEED:-15}
now_ms() { echo $(( $(date +%s%N) / 1000000 )); }

"$LDE" simulate --preset v2xsim --sequences 2 --frames 2 --seed 3 --threads 1 --out "$T/data" \
  >/dev/null 2>&1 || { echo "FAIL simulate"; exit 1; }
profile=$(dirname "${BASH_SOURCE[0]}")/../../configs/profiles/tiny.yaml
sed 's/checkpoint_every_steps: [0-9]*/checkpoint_every_steps: 1/' "$profile" >"$T/tiny1.yaml"
grep -q "checkpoint_every_steps: 1$" "$T/tiny1.yaml" || { echo "FAIL profile edit"; exit 1; }

# The tensors of a checkpoint as a sorted list of digests: Adam's state is keyed by tensor address,
# so its order in the archive (and the pickle) differs between any two runs; the values may not.
tensors() {
  python3 - "$1" <<'PY'
import hashlib, sys, zipfile
z = zipfile.ZipFile(sys.argv[1])
print("\n".join(sorted(hashlib.sha256(z.read(n)).hexdigest()
                       for n in z.namelist() if "/data/" in n and not n.endswith(".pkl"))))
PY
}

common=(--data "$T/data" --profile "$T/tiny1.yaml" --epochs 2 --batch-size 1 --threads 1)
run_kills() {  # run_kills NAME ARGS...: reference run, then $kills killed-and-resumed runs
  local name=$1; shift
  local t0 dur i at pid found how result
  t0=$(now_ms)
  "$LDE" "$@" --out "$T/$name-ref.pt" >"$T/log" 2>&1 || { echo "FAIL $name reference"; cat "$T/log"; fail=1; return; }
  dur=$(( $(now_ms) - t0 ))
  tensors "$T/$name-ref.pt" >"$T/$name-ref.sum"
  echo "$name reference run: ${dur} ms"
  for ((i = 1; i <= kills; i++)); do
    # Startup (LibTorch, the dataset) takes the first part of a run; the moments fall in its later
    # two thirds, where the checkpoints are written.
    at=$(( dur / 3 + RANDOM % (dur * 2 / 3 + 1) ))
    rm -f "$T/run.pt"*
    "$LDE" "$@" --out "$T/run.pt" >"$T/log" 2>&1 &
    pid=$!
    sleep "$(printf '%d.%03d' $((at / 1000)) $((at % 1000)))"
    kill -9 "$pid" 2>/dev/null
    wait "$pid" 2>/dev/null
    if [[ -e $T/run.pt ]]; then
      found="checkpoint"; how="--resume"
      # A resumed run continues from its checkpoint: --init is for fresh runs only.
      local resume_args=() skip=0 a
      for a in "$@"; do
        if ((skip)); then skip=0; continue; fi
        if [[ $a == --init ]]; then skip=1; continue; fi
        resume_args+=("$a")
      done
      "$LDE" "${resume_args[@]}" --out "$T/run.pt" --resume >"$T/log" 2>&1
    else
      found="no checkpoint"; how="rerun"
      "$LDE" "$@" --out "$T/run.pt" >"$T/log" 2>&1
    fi
    local rc=$?
    tensors "$T/run.pt" >"$T/run.sum" 2>/dev/null
    if [[ $rc -eq 0 ]] && cmp -s "$T/run.sum" "$T/$name-ref.sum"; then
      result=identical
    else
      result="DIFFERENT (exit $rc)"; fail=1; sed 's/^/    /' "$T/log"
    fi
    printf 'kill %d  %-9s at %5d ms  found: %-14s %-9s -> %s\n' "$i" "$name" "$at" "$found" "$how" "$result"
  done
}

run_kills train train "${common[@]}"
# train-cp starts from the single-agent model trained above.
run_kills train-cp train-cp "${common[@]}" --init "$T/train-ref.pt"
# lde adapt from that detector (its config checkpoints every step): self-training, whose labels are
# regenerated during the run (OUT.st.json), and LDE on the CP model above (its labels made first).
adapt_common=(--model "$T/train-ref.pt" --data "$T/data" --epochs 3 --batch-size 1 --threads 1 --lr 1e-4 --no-val)
run_kills adapt-st adapt --method st "${adapt_common[@]}"
run_kills adapt-lde adapt --method lde --cp-model "$T/train-cp-ref.pt" "${adapt_common[@]}"
exit $fail
