#!/usr/bin/env bash
# Data-parallel training through the CLI on 127.0.0.1 (tiny profile): `lde launch --nproc 2` trains
# and rank 0 alone writes the checkpoint; Ctrl-C to the launcher stops both ranks at the same step
# with a checkpoint (exit 130); two ranks started by hand with --dist-url, one killed mid-epoch: the
# other exits with a clear error within the timeout; the launcher stops every rank when one dies.
# Exit 77 (skipped) when lde was built without c10d/Gloo.
set -uo pipefail
lde=$1
T=$(mktemp -d)
fail=0
bg=()
cleanup() {
  for p in "${bg[@]}"; do kill -9 "$p" 2>/dev/null; done
  rm -rf "$T"
}
trap cleanup EXIT
# shellcheck source=lib/check.bash
source "$(dirname "${BASH_SOURCE[0]}")/lib/check.bash"

"$lde" launch --nproc 1 -- true 2>"$T/probe.log"
if grep -q "without c10d/Gloo" "$T/probe.log"; then
  echo "skipped: lde built without c10d/Gloo"
  exit 77
fi

"$lde" simulate --preset source --sequences 2 --frames 4 --out "$T/data" >/dev/null || exit 1
train=(lde train --data "$T/data" --profile tiny --threads 1 --no-augment)

check "launch --nproc 2 trains" 0 "after epoch 2/2" -- \
  "$lde" launch --nproc 2 --master-port 0 -- "${train[@]}" --epochs 2 --out "$T/m.pt"
grep -qE "gradient all-reduce .* ms and .* MB per step" "$T/out" || { echo "FAIL no all-reduce line"; fail=1; }
test "$(grep -c "trained to step" "$T/out")" -eq 1 || { echo "FAIL not rank 0 alone printed"; fail=1; }
test -s "$T/m.pt" && test -s "$T/m.pt.yaml" || { echo "FAIL no checkpoint"; fail=1; }
check "resume with the same world size" 0 "after epoch 3/3" -- \
  "$lde" launch --nproc 2 --master-port 0 -- "${train[@]}" --epochs 3 --out "$T/m.pt" --resume

# lde adapt is one process only: under the launcher every rank refuses with a usage error.
check "adapt refuses to run data-parallel" 2 "lde adapt does not train data-parallel yet" -- \
  "$lde" launch --nproc 2 --master-port 0 -- lde adapt --data "$T/data" --model "$T/m.pt" --method st \
  --out "$T/a.pt"

# Waits (at most 60 s) until FILE contains PATTERN.
wait_for() {
  for _ in $(seq 600); do
    grep -q "$2" "$1" 2>/dev/null && return 0
    sleep 0.1
  done
  echo "FAIL waiting for /$2/ in $1"; sed 's/^/    /' "$1"; fail=1; return 1
}
# Waits for PID with a watchdog of SECONDS; sets rc to its exit code (137 when the watchdog fired).
# Not through $(...): a subshell cannot wait for this shell's children.
wait_rc() {
  (sleep "$2"; kill -9 "$1" 2>/dev/null) &
  local dog=$!
  wait "$1"
  rc=$?
  kill "$dog" 2>/dev/null
  wait "$dog" 2>/dev/null
}

# Ctrl-C to the launcher: forwarded, both ranks stop after the same step, rank 0 saves, exit 130.
"$lde" launch --nproc 2 --master-port 0 -- "${train[@]}" --epochs 500 --out "$T/s.pt" >"$T/s.out" 2>"$T/s.err" &
pid=$!
bg+=("$pid")
if wait_for "$T/s.err" "training profile"; then
  sleep 1
  kill -INT "$pid"
  wait_rc "$pid" 60
  # The closing line (issue 18) on rank 0 alone: "interrupted at step N, in epoch E/500 ...".
  if [[ $rc -eq 130 ]] && test "$(grep -c "interrupted at step" "$T/s.out")" -eq 1 && test -s "$T/s.pt"; then
    echo "ok   SIGINT to launch stops every rank with a checkpoint"
  else
    echo "FAIL SIGINT: exit $rc"; sed 's/^/    /' "$T/s.out" "$T/s.err"; fail=1
  fi
fi

# Two ranks by hand; rank 1 killed mid-epoch: rank 0 fails with a clear error within the timeout.
port=$((20000 + RANDOM % 20000))
dist=(--dist-url "tcp://127.0.0.1:$port" --world-size 2 --dist-timeout 5)
"$lde" "${train[@]:1}" --epochs 500 --out "$T/k.pt" "${dist[@]}" --rank 0 >/dev/null 2>"$T/r0.err" &
r0=$!
"$lde" "${train[@]:1}" --epochs 500 --out "$T/k1.pt" "${dist[@]}" --rank 1 >/dev/null 2>"$T/r1.err" &
r1=$!
bg+=("$r0" "$r1")
if wait_for "$T/r0.err" "training profile"; then
  sleep 1
  kill -9 "$r1"
  start=$SECONDS
  wait_rc "$r0" 30
  took=$((SECONDS - start))
  if [[ $rc -eq 1 && $took -le 20 ]] && grep -q "rank 0 of 2" "$T/r0.err" &&
     grep -q "another rank died" "$T/r0.err"; then
    echo "ok   a killed rank fails the other in ${took} s: $(grep -m1 'lde: error' "$T/r0.err" | cut -c1-100)..."
  else
    echo "FAIL killed rank: rank 0 exit $rc after ${took} s"; sed 's/^/    /' "$T/r0.err"; fail=1
  fi
  test ! -e "$T/k1.pt" || { echo "FAIL rank 1 wrote a checkpoint"; fail=1; }
fi

# The launcher: one rank killed, every rank stopped, non-zero exit naming the rank.
"$lde" launch --nproc 2 --master-port 0 --grace 2 -- "${train[@]}" --epochs 500 --out "$T/l.pt" \
  --dist-timeout 30 >/dev/null 2>"$T/l.err" &
pid=$!
bg+=("$pid")
if wait_for "$T/l.err" "training profile"; then
  sleep 1
  children=$(pgrep -P "$pid")
  victim=$(echo "$children" | tail -n 1)
  kill -9 "$victim"
  wait_rc "$pid" 40
  alive=0
  for c in $children; do kill -0 "$c" 2>/dev/null && alive=1; done
  # (exit 137 is the killed rank's 128 + 9; "failed:" is printed only when the launcher ends by itself)
  if [[ $rc -ne 0 && $alive -eq 0 ]] && grep -q "lde launch: rank .* killed by signal 9" "$T/l.err" &&
     grep -q "lde launch: failed: rank" "$T/l.err"; then
    echo "ok   launch stops every rank when one dies (exit $rc)"
  else
    echo "FAIL launch with a dead rank: exit $rc, ranks alive $alive"; sed 's/^/    /' "$T/l.err"; fail=1
  fi
fi

exit $fail
