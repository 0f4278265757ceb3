#!/usr/bin/env bash
# lde experiment's executors besides the default: --jobs 2 (worker processes) gives the same
# results.json as one by one; --executor slurm (docs/experiments.md#executors) against a stand-in
# sbatch (lib/fake_sbatch.sh, which runs each job as it is submitted): one job per stage to run,
# each depending (afterok) on the jobs of its inputs, a last job writing the tables; the results
# equal a local run's; submitting again submits only the report; --only-stage refuses a stage whose
# inputs are missing. A real Slurm (slurmctld + slurmd + munge on this machine) is the opt-in
# tests/cli/nn_slurm_real.sh.
set -uo pipefail
lde=$1
here=$(cd "$(dirname "$0")" && pwd)
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
source "$here/lib/check.bash"
fail=0

cp "$here/lib/mini_experiment.yaml" "$T/mini.yaml"
check "local run" 0 "experiment mini done: 15 stages run" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/local" --threads 1

# The local executor with worker processes: two stages at a time, the same results.
check "local, 2 workers" 0 "experiment mini done: 15 stages run" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/jobs" --threads 2 --jobs 2
cmp -s "$T/local/results.json" "$T/jobs/results.json" || { echo "FAIL results.json with --jobs 2 differs"; fail=1; }
test "$(ls "$T/jobs/logs" | wc -l)" -eq 15 || { echo "FAIL expected one worker log per stage"; ls "$T/jobs/logs"; fail=1; }

export FAKE_SBATCH_DIR="$T/sbatch"
check "submitted" 0 "16 Slurm jobs submitted" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/slurm" --threads 1 --executor slurm \
  --sbatch "$here/lib/fake_sbatch.sh" --sbatch-arg=--time=10
python3 - "$T" <<'PY' || fail=1
import json, sys
T = sys.argv[1]
calls = [l.split() for l in open(f"{T}/sbatch/calls")]
assert len(calls) == 16, len(calls)
assert all(c[1] == "0" for c in calls), [c[:3] for c in calls if c[1] != "0"]
assert all("--time=10" in c and "--kill-on-invalid-dep=yes" in c for c in calls)
jobs = json.load(open(f"{T}/slurm/slurm/jobs.json"))
assert len(jobs) == 16 and "report" in jobs
ids = {v["job"] for v in jobs.values()}
# Every stage after its inputs; the data and source stages need nothing, an eval needs its adapt.
order = [c[0] for c in calls]
for k, v in jobs.items():
    for d in v["after"]:
        assert d in ids and order.index(d) < order.index(v["job"]), (k, d)
assert sorted(jobs["report"]["after"]) == sorted(v["job"] for k, v in jobs.items() if k != "report")
adapt = [v for k, v in jobs.items() if k.startswith("adapt/")]
assert adapt and all(v["after"] for v in adapt), "an adapt job without dependencies"
assert all(not v["after"] for k, v in jobs.items() if k.startswith("data/"))
PY
cmp -s "$T/local/results.json" "$T/slurm/results.json" || {
  echo "FAIL results.json of the Slurm run differs from the local run's"
  diff <(python3 -m json.tool "$T/local/results.json") <(python3 -m json.tool "$T/slurm/results.json") | head; fail=1; }
test -s "$T/slurm/report.html" || { echo "FAIL no report"; fail=1; }

stage=$(python3 -c "import json,sys; print(next(k for k in json.load(open(sys.argv[1])) if k.startswith('eval/')))" "$T/slurm/slurm/jobs.json")

# Everything complete: only the report job again.
check "resubmitted: nothing to run" 0 "1 Slurm jobs submitted" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/slurm" --threads 1 --executor slurm --sbatch "$here/lib/fake_sbatch.sh"

# A job whose inputs are not there (e.g. run by hand out of order): a usage error naming the input.
check "only-stage without its inputs" 2 "input adapt/[0-9a-f]{16} .* is not complete" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/empty" --threads 1 --only-stage "$stage"
check "only-stage unknown" 2 "no such stage" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/empty" --threads 1 --only-stage eval/0123456789abcdef
# A failing sbatch is a clear error, not a half-submitted silence.
printf '#!/bin/sh\necho "sbatch: error: invalid partition" >&2\nexit 1\n' > "$T/bad_sbatch"; chmod +x "$T/bad_sbatch"
check "sbatch fails" 1 "sbatch failed for lde-data-.*invalid partition" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/bad" --threads 1 --executor slurm --sbatch "$T/bad_sbatch"
exit $fail
