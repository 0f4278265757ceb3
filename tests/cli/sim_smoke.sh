#!/usr/bin/env bash
# lde simulate / info / render end to end: output independent of the thread count, pictures, and
# bad arguments give a clear error and leave nothing half-written.
# Usage: sim_smoke.sh LDE_BINARY TESTS_DATA_DIR
set -u
LDE="$1"
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
fail=0

# shellcheck source=lib/check.bash
source "$(dirname "${BASH_SOURCE[0]}")/lib/check.bash"
expect() {  # expect NAME CONDITION...
  local name="$1"; shift
  if "$@"; then echo "ok   $name"; else echo "FAIL $name"; fail=1; fi
}

# --- simulate: same files on 1 and 2 threads ---------------------------------------------------
check "simulate 1 thread" 0 "wrote 2 frames \(2 sequences × 1, preset v2xsim, seed 7\)" -- \
  "$LDE" simulate --preset v2xsim --sequences 2 --frames 1 --seed 7 --threads 1 --out "$T/a"
check "simulate 2 threads" 0 "wrote 2 frames" -- \
  "$LDE" simulate --preset v2xsim --sequences 2 --frames 1 --seed 7 --threads 2 --out "$T/b"
expect "thread count does not change a byte" diff -r "$T/a" "$T/b"
expect "no partial output left" test ! -e "$T/a.partial"
expect "dataset.yaml records the simulator" grep -q "lde-sim" "$T/a/dataset.yaml"

# --- info (tests/data/test_sim_native.cpp checks that written frames equal on-the-fly ones) -----
check "info dir" 0 "learner/any = " -- "$LDE" info "$T/a"
check "info dir json" 0 "\"learner_over_any\"" -- "$LDE" info "$T/a" --json
check "info on the fly" 0 "\"frames\": 1" -- "$LDE" info sim:v2xsim:7 --json --split train --max-frames 1
check "info unknown split" 2 "split 'nope'" -- "$LDE" info "$T/a" --split nope

# --- render --------------------------------------------------------------------------------------
check "render dir" 0 "wrote .*r.png \(seq0000 frame 0" -- "$LDE" render "$T/a" --frame 0 --out "$T/r.png"
expect "png signature" bash -c "head -c 8 '$T/r.png' | od -An -tx1 | grep -q '89 50 4e 47 0d 0a 1a 0a'"
cat >"$T/pred.json" <<'EOF'
{"format": "lde-detections", "version": 1, "coordinates": "learner",
 "frames": [{"sequence": "seq0000", "index": 0,
             "boxes": [{"x": 10.0, "y": 2.0, "z": 0.8, "l": 4.5, "w": 1.9, "h": 1.6, "yaw": 0.2,
                        "score": 0.8, "class": "vehicle"}]}]}
EOF
check "render with predictions" 0 "1 predictions" -- \
  "$LDE" render "$T/a" --frame 0 --pred "$T/pred.json" --out "$T/rp.png"
check "render sim spec" 0 "wrote" -- "$LDE" render sim:dair:1 --split test --frame 0 --out "$T/d.png"
check "render frame out of range" 2 "out of range" -- "$LDE" render "$T/a" --frame 99 --out "$T/x.png"
expect "no picture for a bad frame" test ! -e "$T/x.png"

# --- bad arguments: clear error, nothing written -------------------------------------------------
check "unknown preset" 2 "unknown simulator preset 'carla'" -- "$LDE" simulate --preset carla --out "$T/c"
expect "nothing for an unknown preset" test ! -e "$T/c" -a ! -e "$T/c.partial"
check "zero frames" 2 "frames per sequence must be > 0" -- "$LDE" simulate --frames 0 --out "$T/z"
check "negative frames" 2 "frames per sequence must be > 0" -- "$LDE" simulate --frames -3 --out "$T/z"
check "too many frames" 2 "at most 50 frames per sequence" -- "$LDE" simulate --frames 51 --out "$T/z"
check "zero sequences" 2 "sequences must be > 0" -- "$LDE" simulate --sequences 0 --out "$T/z"
expect "nothing for bad sizes" test ! -e "$T/z" -a ! -e "$T/z.partial"
check "unwritable output" 3 "/dev/null/x" -- "$LDE" simulate --sequences 1 --frames 1 --out /dev/null/x
check "existing output kept" 3 "already exists" -- "$LDE" simulate --sequences 1 --frames 1 --out "$T/a"
expect "existing output untouched" diff -r "$T/a" "$T/b"

exit $fail
