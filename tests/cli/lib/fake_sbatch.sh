#!/usr/bin/env bash
# A stand-in for Slurm's sbatch (tests/cli/nn_experiment_slurm.sh): takes the arguments
# `lde experiment --executor slurm` gives sbatch, runs the job script at once (in submission order,
# which is a valid order: a stage is submitted after its inputs) and prints a job id as
# `sbatch --parsable` does. afterok is honoured: a job whose dependency failed is not run and
# counts as failed itself, as --kill-on-invalid-dep=yes has Slurm cancel it. The record of every
# call is $FAKE_SBATCH_DIR/calls (one line per job: id, exit status, dependencies, arguments).
set -uo pipefail
dir=${FAKE_SBATCH_DIR:?FAKE_SBATCH_DIR must name a directory}
mkdir -p "$dir"
out=/dev/null deps="" parsable=0 script=""
for a in "$@"; do
  case $a in
    --parsable) parsable=1 ;;
    --output=*) out=${a#--output=} ;;
    --dependency=afterok:*) deps=${a#--dependency=afterok:} ;;
    --dependency=*) echo "fake sbatch: unsupported $a" >&2; exit 1 ;;
    --*) ;;
    *) script=$a ;;
  esac
done
[[ -n $script && -x $script ]] || { echo "fake sbatch: no executable job script in: $*" >&2; exit 1; }
((parsable)) || { echo "fake sbatch: expected --parsable" >&2; exit 1; }
id=$(( $(cat "$dir/last_id" 2>/dev/null || echo 1000) + 1 ))
echo "$id" > "$dir/last_id"
status=0
for d in ${deps//:/ }; do
  s=$(awk -v d="$d" '$1 == d {print $2}' "$dir/calls")
  [[ -n $s ]] || { echo "fake sbatch: job $id depends on unknown job $d" >&2; exit 1; }
  [[ $s == 0 ]] || status=cancelled
done
if [[ $status == 0 ]]; then
  "$script" > "$out" 2>&1
  status=$?
fi
echo "$id $status ${deps:--} $*" >> "$dir/calls"
echo "$id"
