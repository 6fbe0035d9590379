# Shared set-up of the MPI command-line tests (sourced by test_cli_mpi.sh and test_cli_many_ranks.sh, which take
# GRANFLOW MPIEXEC PYTHON): the binaries, the pour/orifice/removal silo scene, the run comparer, a scratch folder
# removed on exit, and `check DESCRIPTION command...`, which counts a pass when the command succeeds and prints
# the command and its output when it fails. The caller ends with `finish`.
G="$1"
MPI="$2"
PY="$3"
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
SCENE="$HERE/pour-silo.yaml"
CMP="$HERE/compare_runs.py"
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
pass=0
fail=0
check() {
  local what="$1"
  shift
  local out
  if out=$("$@" 2>&1); then
    pass=$((pass + 1))
  else
    fail=$((fail + 1))
    printf 'FAIL: %s\n  %s\n%s\n' "$what" "$*" "$out"
  fi
}
finish() {
  echo "$pass passed, $fail failed"
  [ "$fail" -eq 0 ]
}
