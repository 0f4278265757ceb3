# Shared by the CLI smoke tests (sourced, not run): `check` runs a command, compares its exit code
# and searches its output, prints "ok"/"FAIL" and sets fail=1 on a failure. The caller defines
# T (a scratch directory) and fail=0 first, and ends with `exit $fail`.

check() {  # check NAME EXPECTED_RC PATTERN_IN_OUTPUT -- command...
  local name="$1" want="$2" pattern="$3"
  shift 4
  "$@" >"$T/out" 2>&1
  local rc=$?
  if [[ $rc -ne $want ]]; then
    echo "FAIL $name: exit $rc, expected $want"; sed 's/^/    /' "$T/out"; fail=1; return
  fi
  if [[ -n "$pattern" ]] && ! grep -qE -- "$pattern" "$T/out"; then
    echo "FAIL $name: output lacks /$pattern/"; sed 's/^/    /' "$T/out"; fail=1; return
  fi
  echo "ok   $name"
}
