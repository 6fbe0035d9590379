#!/usr/bin/env bash
# `granflow simulate` under mpirun on 4 and 8 ranks (oversubscribed), end to end: slabs and grids give the
# 1-rank output of the pour/orifice/removal silo (tests/mpi/pour-silo.yaml: 30000 steps, frames every 1000)
# to 1e-9 d, frame by frame. Slow (a few minutes on 2 cores): label slow; the engine-level equivalent,
# tests/mpi/test_many_ranks.cpp, runs in the default suite.
# Usage: test_cli_many_ranks.sh GRANFLOW MPIEXEC PYTHON
set -u
G="$1"
MPI="$2"
PY="$3"
HERE="$(cd "$(dirname "$0")" && pwd)"
SCENE="$HERE/pour-silo.yaml"
CMP="$HERE/compare_runs.py"
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
pass=0
fail=0
check() {  # check DESCRIPTION command...: passes when the command succeeds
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

"$G" -q simulate "$SCENE" -o "$T/one.h5" >/dev/null
for case in 4:4,1,1 4:2,2,1 4:1,2,2 8:8,1,1 8:2,2,2; do
  n=${case%%:*}
  grid=${case#*:}
  out="$T/n$n-${grid//,/x}.h5"
  check "$n ranks, grid $grid, completes" "$MPI" -n "$n" --oversubscribe "$G" -q simulate "$SCENE" -o "$out" --grid "$grid"
  check "  its file is valid" "$G" validate "$out"
  check "  agrees with 1 rank to 1e-9 d" "$PY" "$CMP" "$T/one.h5" "$out" 1e-9
done

echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
