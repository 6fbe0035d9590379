# Shared by the end-to-end CLI tests (sourced): pass/fail counters and two checks.
#   expect CODE PATTERN -- command...: runs it, checks the exit code and that stdout+stderr match PATTERN;
#                                      the output is kept in $out for further checks.
#   check DESCRIPTION -- command...:   passes when the command exits 0 (its output is shown when it fails).
# Needs $T, a scratch directory.
pass=0
fail=0
out=""
expect() {
  local code="$1" pattern="$2"
  shift 3
  local rc
  out=$("$@" 2>&1)
  rc=$?
  if [ "$rc" -eq "$code" ] && grep -Eq -- "$pattern" <<<"$out"; then
    pass=$((pass + 1))
  else
    fail=$((fail + 1))
    printf 'FAIL: %s\n  wanted exit %s and /%s/, got exit %s:\n%s\n' "$*" "$code" "$pattern" "$rc" "$out"
  fi
}

check() {
  local what="$1"
  shift 2
  if "$@" >"$T/check.log" 2>&1; then
    pass=$((pass + 1))
  else
    fail=$((fail + 1))
    printf 'FAIL: %s\n  (%s)\n' "$what" "$*"
    cat "$T/check.log"
  fi
}
