#!/usr/bin/env bash
# lde experiment --executor slurm against a real single-node Slurm (opt-in: LDE_TEST_SLURM=1; needs
# root and Debian's slurmctld, slurmd, slurm-client and munge — scripts/test.sh --slurm installs
# them). Starts munged, slurmctld and slurmd on this machine with a configuration of its own (in a
# scratch directory, ports 6917/6918, no cgroups, no accounting), submits the mini experiment,
# waits for the report job and compares results.json with a local run's; then shuts Slurm down.
# Exit 77 (skipped) when not asked for or when Slurm cannot run here.
set -uo pipefail
lde=$1
here=$(cd "$(dirname "$0")" && pwd)
[[ ${LDE_TEST_SLURM:-0} == 1 ]] || { echo "skipped: set LDE_TEST_SLURM=1 to test against a real Slurm"; exit 77; }
for b in slurmctld slurmd sbatch squeue scontrol munged; do
  command -v "$b" >/dev/null || { echo "skipped: $b not installed (scripts/test.sh --slurm installs it)"; exit 77; }
done
[[ $(id -u) -eq 0 ]] || { echo "skipped: starting slurmd needs root"; exit 77; }
T=$(mktemp -d)
chmod 755 "$T"
source "$here/lib/check.bash"
fail=0
host=$(hostname -s)
cpus=$(nproc)
mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 / 2 ))
mkdir -p "$T/state" "$T/spool"
cat > "$T/slurm.conf" <<CONF
ClusterName=lde-test
SlurmctldHost=$host
SlurmctldPort=6917
SlurmdPort=6918
SlurmUser=root
AuthType=auth/munge
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/slurmctld.log
SlurmdLogFile=$T/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MpiDefault=none
MinJobAge=600
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$T/slurm.conf
started_munge=0
cleanup() {
  scontrol shutdown >/dev/null 2>&1
  for p in "$T/slurmd.pid" "$T/slurmctld.pid"; do [[ -s $p ]] && kill "$(cat "$p")" 2>/dev/null; done
  ((started_munge)) && pkill -x munged
  sleep 1
  rm -rf "$T"
}
trap cleanup EXIT
if ! pgrep -x munged >/dev/null; then
  mkdir -p /run/munge && chown munge:munge /run/munge 2>/dev/null
  if id munge >/dev/null 2>&1; then runuser -u munge -- munged || munged --force; else munged --force; fi
  started_munge=1
fi
slurmctld -i || { echo "skipped: slurmctld does not start here"; cat "$T/slurmctld.log"; exit 77; }
slurmd || { echo "skipped: slurmd does not start here"; cat "$T/slurmd.log"; exit 77; }
for _ in $(seq 60); do
  sinfo -h -o %T 2>/dev/null | grep -qE '^idle' && break
  sleep 1
done
sinfo -h -o %T | grep -qE '^idle' || { echo "FAIL the node did not come up"; sinfo; tail "$T"/slurm*.log; exit 1; }
echo "ok   single-node Slurm up ($(sinfo -h -o '%N %c CPUs %T'))"

cp "$here/lib/mini_experiment.yaml" "$T/mini.yaml"
check "local run" 0 "experiment mini done: 15 stages run" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/local" --threads 1
check "submitted to Slurm" 0 "16 Slurm jobs submitted" -- \
  "$lde" experiment --config "$T/mini.yaml" --out "$T/slurm" --threads 1 --executor slurm --sbatch-arg=--cpus-per-task=1
report=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['report']['job'])" "$T/slurm/slurm/jobs.json")
t0=$(date +%s)
while squeue -h | grep -q .; do
  (( $(date +%s) - t0 > 600 )) && { echo "FAIL jobs still queued after 600 s"; squeue; fail=1; break; }
  sleep 2
done
echo "     all jobs left the queue after $(( $(date +%s) - t0 )) s"
state=$(scontrol show job "$report" 2>/dev/null | grep -o 'JobState=[A-Z_]*')
[[ $state == JobState=COMPLETED ]] || { echo "FAIL report job $report: $state"; tail -5 "$T"/slurm/slurm/*.log; fail=1; }
bad=$(for j in $(python3 -c "import json,sys; print(' '.join(v['job'] for v in json.load(open(sys.argv[1])).values()))" "$T/slurm/slurm/jobs.json"); do
  scontrol show job "$j" | grep -o 'JobState=[A-Z_]*' | grep -v COMPLETED; done)
[[ -z $bad ]] && echo "ok   all 16 jobs COMPLETED" || { echo "FAIL jobs not completed: $bad"; fail=1; }
cmp -s "$T/local/results.json" "$T/slurm/results.json" && echo "ok   results.json equals the local run's" || {
  echo "FAIL results.json of the Slurm run differs from the local run's"; fail=1; }
exit $fail
