#!/usr/bin/env bash
# The fuzz campaign (docs/reliability.md), separate from the README's test command: builds the
# libFuzzer harnesses of fuzz/ with clang-14 (ASan + UBSan + libFuzzer) into build-fuzz/ and runs
# each one at nice 19 (idle CPU only). CI does not run this; it runs the committed corpora and crash
# inputs through the same harnesses built with GCC (ctest -L fuzz).
#
#   scripts/fuzz.sh [--seconds S] [--runs N] [--parallel] [--minimize] [--seeds] [HARNESS...]
#     --seconds S   per harness (default 600); --runs N stops a harness after N executions instead
#                   (LDE_FUZZ_NICE: the harnesses' nice level, default 19 = idle CPU only)
#     --parallel    run the harnesses at the same time (all at nice 19: they share the idle CPU)
#     --no-build    use the harnesses already in build-fuzz/ (e.g. while another build runs there)
#     --seeds       regenerate fuzz/corpus/* seeds from tests/fixtures (fuzz_make_seeds) first
#     --minimize    afterwards, replace fuzz/corpus/<h> by a minimal set with the same coverage
#     HARNESS       pcd packet detections profile native opv2v dair v2xsim checkpoint (default: all)
# Per harness: build-fuzz/campaign/<h>.log (libFuzzer's output, final stats), new crash inputs in
# build-fuzz/campaign/artifacts/<h>/, the grown corpus in build-fuzz/campaign/corpus/<h>/.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${LDE_FUZZ_BUILD_DIR:-$root/build-fuzz}
seconds=600 runs=-1 minimize=0 seeds=0 parallel=0 build_it=1 harnesses=()
while (($#)); do
  case $1 in
    --seconds) seconds=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --minimize) minimize=1; shift ;;
    --parallel) parallel=1; shift ;;
    --no-build) build_it=0; shift ;;
    --seeds) seeds=1; shift ;;
    -h|--help) sed -n '2,17p' "$0"; exit 0 ;;
    *) harnesses+=("$1"); shift ;;
  esac
done
((${#harnesses[@]})) || harnesses=(pcd packet detections profile native opv2v dair v2xsim checkpoint)

if ((build_it)); then
# The fuzz build also needs Debian's clang-14 and its runtime (libFuzzer, ASan, UBSan).
bash "$root/scripts/setup.sh" clang-14 libclang-rt-14-dev

cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_COMPILER=clang++-14 -DLDE_BUILD_FUZZ=ON -DLDE_BUILD_TESTS=OFF >/dev/null
targets=()
for h in "${harnesses[@]}"; do targets+=("fuzz_$h"); done
((seeds)) && targets+=(fuzz_make_seeds)
cmake --build "$build" --parallel "${LDE_JOBS:-$(nproc)}" --target "${targets[@]}"
fi
((seeds)) && "$build/fuzz/fuzz_make_seeds" "$root/fuzz/corpus"

camp=$build/campaign
mkdir -p "$camp"
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
[[ -f $camp/summary.txt ]] || printf '%-11s %12s %8s %8s %s\n' harness execs cov ft crashes >"$camp/summary.txt"
run_one() {
  local h=$1 work art dict inputs execs last cov ft crashes min
  work=$camp/corpus/$h art=$camp/artifacts/$h
  mkdir -p "$work" "$art"
  dict=()
  [[ -f $root/fuzz/dict/$h.dict ]] && dict=(-dict="$root/fuzz/dict/$h.dict")
  inputs=("$work" "$root/fuzz/corpus/$h")
  [[ -d $root/fuzz/crashes/$h ]] && inputs+=("$root/fuzz/crashes/$h")
  echo "fuzz: $h for ${seconds}s" >&2
  # -fork is not used: one process at nice 19 is what this machine can spare. libFuzzer's timeout
  # is wall time, and at nice 19 on a busy machine an input can wait that long for a CPU: 60 s
  # (LDE_FUZZ_TIMEOUT); a reported timeout is rerun alone before it counts as a hang.
  nice -n "${LDE_FUZZ_NICE:-19}" "$build/fuzz/fuzz_$h" "${dict[@]}" -max_total_time="$seconds" -runs="$runs" \
    -timeout="${LDE_FUZZ_TIMEOUT:-60}" -rss_limit_mb=2048 -malloc_limit_mb=1024 -max_len=65536 -print_final_stats=1 \
    -artifact_prefix="$art/" "${inputs[@]}" >"$camp/$h.log" 2>&1 || true
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$camp/$h.log" | grep -o '[0-9]*$' || echo '?')
  last=$(grep -E '#[0-9]+.*(cov|ft):' "$camp/$h.log" | tail -1 || true)
  cov=$(grep -o 'cov: [0-9]*' <<<"$last" | grep -o '[0-9]*' || echo '?')
  ft=$(grep -o 'ft: [0-9]*' <<<"$last" | grep -o '[0-9]*' || echo '?')
  crashes=$(find "$art" -type f | wc -l)
  printf '%-11s %12s %8s %8s %s\n' "$h" "$execs" "$cov" "$ft" "$crashes" | tee -a "$camp/summary.txt"
  if ((minimize)); then
    min=$camp/min/$h
    rm -rf "$min"; mkdir -p "$min"
    nice -n 19 "$build/fuzz/fuzz_$h" -merge=1 -timeout=10 "$min" "$work" "$root/fuzz/corpus/$h" \
      >>"$camp/$h.log" 2>&1
    rm -rf "$root/fuzz/corpus/$h"; cp -r "$min" "$root/fuzz/corpus/$h"
  fi
}
for h in "${harnesses[@]}"; do
  if ((parallel)); then run_one "$h" & else run_one "$h"; fi
done
wait
cat "$camp/summary.txt"
