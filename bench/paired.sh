#!/usr/bin/env bash
# Two builds of a Google Benchmark binary (e.g. bench_nn of the commit before a change and of the
# change) timed in interleaved rounds on the same machine. This VM's speed drifts by up to 1.8×
# from one minute to the next (docs/results.md), so a column's median mixes fast and slow periods;
# the median of the paired ratios (after / before within a round: two runs a minute apart, their
# order alternating from round to round) is the figure to read. Usage:
#   bench/paired.sh BEFORE AFTER [ROUNDS=6] [FILTER=.] [OUT=runs/paired-<date>]
# $BENCH_ARGS: further arguments for both binaries. Writes OUT/{before,after}-<round>.json, the
# log and OUT/summary.md (per benchmark: medians [min–max] of real time, paired ratio).
set -euo pipefail
before=$(realpath "$1")
after=$(realpath "$2")
rounds=${3:-6}
filter=${4:-.}
out=${5:-runs/paired-$(date +%Y%m%d-%H%M%S)}
mkdir -p "$out"
read -r -a extra <<<"${BENCH_ARGS:-}"

run() {  # side binary round
  echo "round $3, $1: load average $(cut -d' ' -f1-3 /proc/loadavg)"
  "$2" --benchmark_filter="$filter" --benchmark_out="$out/$1-$3.json" --benchmark_out_format=json \
    "${extra[@]}" >>"$out/$1.log" 2>&1
}
for ((r = 1; r <= rounds; ++r)); do
  if ((r % 2)); then run before "$before" "$r"; run after "$after" "$r"
  else run after "$after" "$r"; run before "$before" "$r"; fi
done

python3 - "$out" "$rounds" <<'EOF' | tee "$out/summary.md"
import json, statistics as st, sys
out, rounds = sys.argv[1], int(sys.argv[2])
scale = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}
def times(side, r):  # benchmark name (without /min_time:…, /real_time) -> real time, ms
    runs = json.load(open(f"{out}/{side}-{r}.json"))["benchmarks"]
    name = lambda n: "/".join(p for p in n.split("/") if p != "real_time" and ":" not in p)
    return {name(b["name"]): b["real_time"] * scale[b["time_unit"]]
            for b in runs if b.get("run_type", "iteration") == "iteration"}
rows = {}
for r in range(1, rounds + 1):
    b, a = times("before", r), times("after", r)
    for name in b.keys() & a.keys():
        rows.setdefault(name, []).append((b[name], a[name]))
num = lambda x: f"{x:.0f}" if x >= 100 else f"{x:.1f}" if x >= 10 else f"{x:.2f}"
fmt = lambda xs: f"{num(st.median(xs))} [{num(min(xs))}–{num(max(xs))}]"
print(f"{rounds} interleaved rounds; real time, ms: median [min–max]\n")
print("| benchmark | before | after | paired after/before |\n|---|---|---|---|")
for name in sorted(rows):
    b, a = [p[0] for p in rows[name]], [p[1] for p in rows[name]]
    print(f"| {name} | {fmt(b)} | {fmt(a)} | {st.median(y / x for x, y in rows[name]):.2f} |")
EOF
