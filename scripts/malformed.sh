#!/usr/bin/env bash
# Malformed files through the CLI (issue 15, docs/reliability.md): generates N malformed files per
# input format (scripts/malformed_gen.py: truncations, bit flips, byte insertions/deletions, wrong
# types, huge counts, negative sizes, NaN/Inf/1e400, missing and duplicated keys, deep nesting),
# runs each through the lde command that reads that format, one at a time under `timeout`, and
# sorts the outcomes:
#   accepted   exit 0 (the mutation left a valid file)
#   clear      exit 2 or 3 with a message naming the changed file
#   FAILURES   exit 1 (internal error), a signal, a timeout that a rerun confirms (more than
#              --timeout seconds of CPU, or no end within --rerun-timeout), more than --rss-mb of
#              resident memory, exit 2/3 whose message does not name the changed file (its last
#              two path components, or its name where that is unique in the fixture), any other
#              exit code
# Failing inputs are kept, with the command, its output and a repro.sh, in OUT/<format>/failures/.
#
#   nice -n 10 bash scripts/malformed.sh [--out DIR] [--lde PATH] [--count N] [--seed S]
#        [--timeout S] [--rerun-timeout S] [--rss-mb M] [--plain] [--keep] [FORMAT...]
#     --out DIR        outputs (default build/malformed; never inside the source tree)
#     --lde PATH       the CLI (default build/lde); it is copied to OUT/bin first, so a rebuild
#                      during the campaign does not change it
#     --count N        files per format (default 1000); --seed S (default 15): file i of a format
#                      depends on S, the format and i only
#     --timeout S      wall seconds per run (default 10); a run that takes longer is rerun alone
#                      with --rerun-timeout (default 120) and is a hang only if it needs more than
#                      S seconds of CPU or does not end
#     --rss-mb M       a run using more resident memory is killed and fails (default 2048; the
#                      largest legitimate run here needs ~400 MB). --plain uses ulimit -v 4×M
#                      instead of a watchdog, so there a blow-up ends as whatever the command
#                      makes of the bad_alloc, and only the resident peak above M counts
#     --plain          exec lde for every run (default: a fork server, see below)
#     --keep           keep the inputs that passed too (default: only failing ones)
#     FORMAT           pcd native detections profile experiment opv2v dair v2xsim checkpoint labels
#                      (default: all, one after the other)
# The fork server (scripts/malformed_forkserver.c, built here with cc): lde built with LibTorch
# spends ~1.6 s of CPU starting (dynamic linking, LibTorch's operator registration) before main;
# the server runs that once and forks a child per file that calls lde's main with the file's
# arguments. Exit codes, signals and messages are the child's; --plain checks that on a sample.
# Outputs: OUT/<format>/results.tsv (one line per file), OUT/summary.tsv, the table on stdout.
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=$root/build/malformed lde=$root/build/lde count=1000 seed=15 timeout_s=10 rerun_s=120 rss_mb=2048
plain=0 keep=0 formats=()
all_formats=(pcd native detections profile experiment opv2v dair v2xsim checkpoint labels)
while (($#)); do
  case $1 in
    --out) out=$2; shift 2 ;;
    --lde) lde=$2; shift 2 ;;
    --count) count=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --timeout) timeout_s=$2; shift 2 ;;
    --rerun-timeout) rerun_s=$2; shift 2 ;;
    --rss-mb) rss_mb=$2; shift 2 ;;
    --plain) plain=1; shift ;;
    --keep) keep=1; shift ;;
    -h|--help) sed -n '2,40p' "$0"; exit 0 ;;
    -*) echo "malformed.sh: unknown option $1" >&2; exit 2 ;;
    *) formats+=("$1"); shift ;;
  esac
done
((${#formats[@]})) || formats=("${all_formats[@]}")
for f in "${formats[@]}"; do
  [[ " ${all_formats[*]} " == *" $f "* ]] || { echo "malformed.sh: unknown format $f" >&2; exit 2; }
done

# --- Prerequisites ----------------------------------------------------------------------------
if ! command -v python3 >/dev/null; then
  echo "malformed.sh: needs python3 (standard library only): sudo apt-get install python3" >&2
  exit 2
fi
command -v timeout >/dev/null || { echo "malformed.sh: needs timeout (coreutils)" >&2; exit 2; }
cc=$(command -v cc || command -v gcc || true)
if ((!plain)) && [[ -z $cc ]]; then
  echo "malformed.sh: no C compiler for the fork server (sudo apt-get install gcc); running --plain" >&2
  plain=1
fi
[[ -x $lde ]] || { echo "malformed.sh: $lde is not an executable (build it: scripts/build.sh)" >&2; exit 2; }
mkdir -p "$out"
out=$(cd "$out" && pwd)
if [[ $out == "$root" || $out == "$root"/* ]] && ! git -C "$root" check-ignore -q "$out" 2>/dev/null; then
  echo "malformed.sh: --out $out is inside the source tree and not ignored by git" >&2
  exit 2
fi
data=$root/tests/fixtures
bin=$out/bin run=$out/run setup=$out/setup
mkdir -p "$bin" "$run"
cp "$lde" "$bin/lde.new" && mv "$bin/lde.new" "$bin/lde"
lde_sum=$(sha256sum "$bin/lde" | cut -c1-16)
ulimit -c 0  # an abort must not leave core files around
# LibTorch's OpenBLAS starts a thread pool while loading, before main; the fork server needs a
# single-threaded process to fork from, and every run here needs one BLAS thread at most.
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1

server_pid=
stop_server() {
  [[ -n $server_pid ]] && kill "$server_pid" 2>/dev/null && wait "$server_pid" 2>/dev/null
  server_pid=
}
trap stop_server EXIT
if ((!plain)); then
  "$cc" -O2 -Wall -shared -fPIC -o "$bin/forkserver.so" "$root/scripts/malformed_forkserver.c" -ldl || exit 2
  "$cc" -O2 -Wall -DLDE_FORKSERVER_CLIENT -o "$bin/lde-client" "$root/scripts/malformed_forkserver.c" || exit 2
  export LDE_FORKSERVER=$run/sock
  rm -f "$LDE_FORKSERVER"
  # `env` sets LD_PRELOAD for lde alone (not for a wrapper in between); the children get the
  # server's nice value, environment (without these two variables) and limits.
  env LDE_FORKSERVER="$LDE_FORKSERVER" LD_PRELOAD="$bin/forkserver.so" LDE_FORKSERVER_CPU_S=$((rerun_s + 10)) \
    LDE_FORKSERVER_RSS_MB=$rss_mb \
    "$bin/lde" 2>"$run/server.log" &
  server_pid=$!
  for _ in $(seq 1 600); do [[ -S $LDE_FORKSERVER ]] && break; kill -0 "$server_pid" 2>/dev/null || break; sleep 0.2; done
  [[ -S $LDE_FORKSERVER ]] || { echo "malformed.sh: the fork server did not start:" >&2; cat "$run/server.log" >&2; exit 2; }
  runner=("$bin/lde-client")
else
  runner=("$bin/lde")
fi

# run_lde WALL_S OUTDIR ARGS...: one command; sets rc, cpu_ms, wall_ms, rss_kb, over_memory;
# stdout/stderr in OUTDIR.
# Bash builtins wherever possible: at nice 10 on a loaded machine every extra process per run
# costs more than the run itself.
run_lde() {
  local wall=$1 dir=$2 t0 cpu rss over
  shift 2
  : >"$run/ru"
  t0=${EPOCHREALTIME/./}
  if ((plain)); then
    (ulimit -v $((rss_mb * 4096)); exec timeout -k 2 "$wall" /usr/bin/time -q -f '%e %U %S %M' -o "$run/ru.time" \
      "${runner[@]}" "$@") </dev/null >"$dir/stdout" 2>"$dir/stderr"
    rc=$?
    local _e u sy
    [[ -s $run/ru.time ]] && read -r _e u sy rss <"$run/ru.time" &&
      printf '%s %s 0\n' "$(( (10#${u/./} + 10#${sy/./}) * 10 ))" "$rss" >"$run/ru"
  else
    LDE_FORKSERVER_RUSAGE=$run/ru timeout -k 2 "$wall" "${runner[@]}" "$@" </dev/null >"$dir/stdout" 2>"$dir/stderr"
    rc=$?
    if ((rc == 125)); then
      echo "malformed.sh: the fork server failed: $(<"$dir/stderr")" >&2
      exit 2
    fi
    # The client writes "CPU_SECONDS MAXRSS_KB OVER", CPU with 3 decimals: milliseconds.
    [[ -s $run/ru ]] && read -r cpu rss over <"$run/ru" && printf '%s %s %s\n' "$((10#${cpu/./}))" "$rss" "$over" >"$run/ru"
  fi
  wall_ms=$(( (${EPOCHREALTIME/./} - t0) / 1000 ))
  cpu_ms=-1 rss_kb=0 over_memory=0
  [[ -s $run/ru ]] && read -r cpu_ms rss_kb over_memory <"$run/ru"
}

# scan_stderr FILE NEEDLE [NEEDLE2]: sets msg (main()'s "lde: ..." report, else the last line) and
# named (1 when the report, or what follows it, contains NEEDLE or NEEDLE2).
scan_stderr() {
  # Bytes, not characters: a message that quotes a malformed file may hold invalid UTF-8, on which
  # bash's read gives up in a UTF-8 locale.
  local LC_ALL=C
  local line k=0 in_report=0
  msg= named=0
  local last=
  while IFS= read -r line && ((k < 400)); do
    k=$((k + 1))
    [[ $line == "lde: "* ]] && { in_report=1; [[ -z $msg ]] && msg=${line:0:400}; }
    ((in_report)) && [[ $line == *"$2"* || ( -n $3 && $line == *"$3"* ) ]] && named=1
    [[ -n $line ]] && last=$line
  done <"$1"
  [[ -z $msg ]] && msg=${last:0:400}
  msg=${msg//$'\t'/ }
  msg=${msg//$'\r'/ }
}

# --- Setup: a small target dataset, a PointPillars and a CP checkpoint, label files -------------
need_setup=0
for f in "${formats[@]}"; do [[ $f == profile || $f == checkpoint || $f == labels ]] && need_setup=1; done
if ((need_setup)) && [[ ! -f $setup/done.$lde_sum ]]; then
  echo "malformed.sh: setup in $setup (a simulated target, tiny checkpoints, label files)" >&2
  rm -rf "$setup"
  mkdir -p "$setup/log"
  steps=(
    "simulate --preset v2xsim --sequences 6 --frames 1 --out $setup/tgt"
    "train --data $setup/tgt --profile tiny --epochs 1 --max-steps 1 --threads 1 --out $setup/pp.pt"
    "train-cp --data $setup/tgt --profile tiny --epochs 1 --init $setup/pp.pt --max-steps 1 --threads 1 --out $setup/cp.pt"
    "labels --method upper-bound --model $setup/pp.pt --data $setup/tgt --threads 1 --no-cache --out $setup/labels_upper.json"
    "labels --method lde --cp-model $setup/cp.pt --model $setup/pp.pt --data $setup/tgt --threads 1 --no-cache --out $setup/labels_lde.json"
  )
  for s in "${steps[@]}"; do
    # shellcheck disable=SC2086  # word lists (an OUT with spaces is not supported)
    run_lde 600 "$setup/log" $s
    ((rc == 0)) || { echo "malformed.sh: setup step failed (exit $rc): lde $s" >&2; cat "$setup/log/stderr" >&2; exit 2; }
  done
  touch "$setup/done.$lde_sum"
fi

# --- The command per format and variant -------------------------------------------------------
# Sets `tree` (fixture directory under tests/fixtures copied to WORK, or empty) for a format.
tree_of() {
  case $1 in
    native) echo eval/tiny_native ;;
    opv2v) echo io/opv2v ;;
    dair) echo io/dair ;;
    v2xsim) echo io/v2xsim ;;
    *) echo "" ;;
  esac
}
# command_for FORMAT VARIANT INPUT WORK OUTDIR: sets cmd (array), needle (what the message must name).
command_for() {
  local fmt=$1 variant=$2 input=$3 work=$4 o=$5
  needle=${input##*/}
  case $fmt/$variant in
    pcd/opv2v) cmd=(info "$work/opv2v") ;;
    pcd/dair) cmd=(info "$work/dair") ;;
    native/info|opv2v/info|dair/info|v2xsim/info) cmd=(info "$work/${tree##*/}") ;;
    native/gt) cmd=(gt --data "$work/tiny_native" --split all --out "$o.gt.json") ;;
    opv2v/convert) cmd=(convert --from opv2v "$work/opv2v" --out "$o.conv") ;;
    v2xsim/convert) cmd=(convert --from v2xsim "$work/v2xsim" --out "$o.conv") ;;
    dair/*) cmd=(convert --from dair "$work/dair" --dair-split "$work/dair/split.json" --dair-labels "$variant" --out "$o.conv") ;;
    detections/pred) cmd=(eval --pred "$input" --gt "$data/eval/gt.json") ;;
    detections/gt) cmd=(eval --pred "$data/eval/pred.json" --gt "$input") ;;
    detections/tiny) cmd=(eval --pred "$input" --data "$data/eval/tiny_native") ;;
    detections/labels) cmd=(eval --labels --pred "$input" --gt "$data/eval/gt.json") ;;
    profile/train) cmd=(train --profile "$input" --data "$setup/tgt" --split train --limit 1 --epochs 1 --max-steps 1 --threads 1 --out "$o.t.pt") ;;
    experiment/dry-run) cmd=(experiment --config "$input" --out "$o.exp" --dry-run) ;;
    checkpoint/weights) cmd=(weights --checkpoint "$input" --out "$o.w.pt") ;;
    checkpoint/detect-pp) cmd=(detect --model "$input" --data "$setup/tgt" --split train --limit 1 --threads 1 --out "$o.d.json") ;;
    checkpoint/detect-cp) cmd=(detect --cp-model "$input" --share all --data "$setup/tgt" --split train --limit 1 --threads 1 --out "$o.d.json") ;;
    labels/adapt) cmd=(adapt --method lde --labels "$input" --model "$setup/pp.pt" --data "$setup/tgt" --epochs 1 --max-steps 1 --no-val --no-cache --threads 1 --out "$o.a.pt") ;;
    labels/eval) cmd=(eval --labels --pred "$input" --data "$setup/tgt" --split train) ;;
    *) echo "malformed.sh: no command for $fmt/$variant" >&2; exit 2 ;;
  esac
}

# --- The campaign -----------------------------------------------------------------------------
summary=$out/summary.tsv
summary_header=$'format\tfiles\taccepted\tclear\tfailures\tinternal\tsignal\thang\tmemory\tunnamed\tother_exit\tslow_reruns\tmax_cpu_ms\tmax_rss_kb\twall_s\tseed\tmode\tlde'
# One row per format: a format run again replaces its row; a summary of another layout is replaced.
[[ -f $summary && $(head -1 "$summary") == "$summary_header" ]] || printf '%s\n' "$summary_header" >"$summary"
printf '%-11s %6s %9s %7s %9s   %s\n' format files accepted clear failures "(internal/signal/hang/memory/unnamed/other)"
t_all=$(date +%s)
for fmt in "${formats[@]}"; do
  t_fmt=$(date +%s)
  d=$out/$fmt
  rm -rf "$d"
  mkdir -p "$d/work/out" "$d/failures" "$d/run"
  python3 "$root/scripts/malformed_gen.py" "$fmt" --count "$count" --seed "$seed" --out "$d" \
    --data "$data" --setup "$setup" || { echo "malformed.sh: generator failed for $fmt" >&2; exit 2; }
  # Directory formats: a private copy of the fixture tree(s); each input replaces one file, put
  # back afterwards from the pristine copy.
  tree=$(tree_of "$fmt")
  trees=()
  case $fmt in
    pcd) trees=(io/opv2v io/dair) ;;
    native|opv2v|dair|v2xsim) trees=("$(tree_of "$fmt")") ;;
  esac
  declare -A name_count=()
  for t in "${trees[@]}"; do
    cp -r "$data/$t" "$d/work/"
    cp -r "$data/$t" "$d/work/pristine-${t##*/}"
    while IFS= read -r -d '' p; do
      name_count[${p##*/}]=$((${name_count[${p##*/}]:-0} + 1))
    done < <(find "$data/$t" -type f -print0)
  done
  n=0 acc=0 clear=0 internal=0 sig=0 hang=0 memory=0 unnamed=0 other=0 slow=0 max_cpu=0 max_rss=0
  results=$d/results.tsv
  printf 'id\tfile\ttarget\tvariant\texit\tclass\tcpu_ms\twall_ms\trss_kb\tmessage\tmutation\n' >"$results"
  pending_rm=()
  while IFS=$'\t' read -r id file target variant mutation; do
    input=$d/inputs/$file
    # Outputs are named after the run (OUT/<format>/work/out/<id>.*), removed in batches: one
    # process per 50 runs instead of two a run.
    o=$d/work/out/$id
    placed=
    if [[ $target != - ]]; then
      tname=$variant
      [[ $fmt == pcd ]] || tname=${tree##*/}
      placed=$d/work/$tname/$target
      cp "$input" "$placed"
    fi
    command_for "$fmt" "$variant" "$input" "$d/work" "$o"
    # For a replaced file the message must name it: its last two path components, or its name
    # alone where no other file of the tree has that name (a cross-reference error names the
    # table that lacks the row as "sensor.json").
    needle2=
    if [[ -n $placed ]]; then
      needle=${placed%/*}; needle=${needle##*/}/${placed##*/}
      ((${name_count[${placed##*/}]:-0} == 1)) && needle2=${placed##*/}
    fi
    run_lde "$timeout_s" "$d/run" "${cmd[@]}"
    note=
    if ((rc == 124 || rc == 137)); then
      # Over the wall limit: on a loaded machine that may be waiting for a CPU. Rerun alone.
      first_wall=$wall_ms
      run_lde "$rerun_s" "$d/run" "${cmd[@]}"
      note="rerun after ${first_wall} ms: "
      # It ended, but on more CPU than the limit: a hang all the same.
      ((rc != 124 && rc != 137 && cpu_ms > timeout_s * 1000)) && rc=124
      ((rc == 124 || rc == 137)) || slow=$((slow + 1))
    fi
    scan_stderr "$d/run/stderr" "$needle" "$needle2"
    if ((over_memory || rss_kb > rss_mb * 1024)); then
      class=MEMORY; memory=$((memory + 1)); rc_class=memory
    else
      rc_class=$rc
    fi
    case $rc_class in
      memory) ;;
      0) class=accepted; acc=$((acc + 1)) ;;
      2|3) if ((named)); then class=clear; clear=$((clear + 1)); else class=UNNAMED; unnamed=$((unnamed + 1)); fi ;;
      1) class=INTERNAL; internal=$((internal + 1)) ;;
      124|137) class=HANG; hang=$((hang + 1)) ;;
      *) if ((rc > 128)); then class=SIGNAL$((rc - 128)); sig=$((sig + 1));
         else class=EXIT$rc; other=$((other + 1)); fi ;;
    esac
    ((cpu_ms > max_cpu)) && max_cpu=$cpu_ms
    ((rss_kb > max_rss)) && max_rss=$rss_kb
    printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$id" "$file" "$target" "$variant" "$rc" "$class" \
      "$cpu_ms" "$wall_ms" "$rss_kb" "$note$msg" "$mutation" >>"$results"
    if [[ $class != accepted && $class != clear ]]; then
      f=$d/failures/$id
      mkdir -p "$f"
      cp "$input" "$d/run/stdout" "$d/run/stderr" "$f/"
      {
        echo "#!/usr/bin/env bash"
        echo "# $fmt #$id ($class, exit $rc): $mutation"
        echo "# Rebuilds the run: fixture copy (if any) with the input in place, then the same command."
        echo "set -u; lde=\${1:-$root/build/lde}; D=\$(mktemp -d); I=\$(cd \"\$(dirname \"\$0\")\" && pwd)/$file"
        for t in "${trees[@]}"; do echo "cp -r '$data/$t' \"\$D/\""; done
        echo "mkdir -p \"\$D/out\""
        [[ -n $placed ]] && echo "cp \"\$I\" \"\$D/${placed#"$d/work/"}\""
        printf 'OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 "$lde"'
        for a in "${cmd[@]}"; do
          a=${a//"$input"/\$I}
          a=${a//"$d/work"/\$D}
          printf ' "%s"' "$a"
        done
        echo; echo 'echo "exit $?"; rm -rf "$D"'
      } >"$f/repro.sh"
      echo "  $fmt #$id $class (exit $rc): $mutation -- $msg" >&2
    elif ((!keep)); then
      pending_rm+=("$input")
    fi
    if [[ -n $placed ]]; then
      tname=${placed#"$d/work/"}; tname=${tname%%/*}
      cp "$d/work/pristine-$tname/$target" "$placed"
    fi
    n=$((n + 1))
    if ((n % 50 == 0)); then
      rm -rf "$d/work/out" "${pending_rm[@]}"
      mkdir -p "$d/work/out"
      pending_rm=()
    fi
  done <"$d/manifest.tsv"
  rm -rf "$d/work/out" "${pending_rm[@]}"
  fails=$((internal + sig + hang + memory + unnamed + other))
  wall=$(( $(date +%s) - t_fmt ))
  mode=forkserver; ((plain)) && mode=plain
  grep -v "^$fmt"$'\t' "$summary" >"$summary.new"; mv "$summary.new" "$summary"
  printf '%s\t%d\t%d\t%d\t%d\t%d\t%d\t%d\t%d\t%d\t%d\t%d\t%s\t%s\t%d\t%s\t%s\t%s\n' "$fmt" "$n" "$acc" "$clear" "$fails" \
    "$internal" "$sig" "$hang" "$memory" "$unnamed" "$other" "$slow" "$max_cpu" "$max_rss" "$wall" "$seed" "$mode" "$lde_sum" >>"$summary"
  printf '%-11s %6d %9d %7d %9d   (%d/%d/%d/%d/%d/%d) %ds, max %s ms CPU and %s MB a run, %d slow reruns\n' "$fmt" \
    "$n" "$acc" "$clear" "$fails" "$internal" "$sig" "$hang" "$memory" "$unnamed" "$other" "$wall" "$max_cpu" \
    "$((max_rss / 1024))" "$slow"
done
echo "total $(( $(date +%s) - t_all ))s; results in $out/<format>/results.tsv, failing inputs in $out/<format>/failures/"
