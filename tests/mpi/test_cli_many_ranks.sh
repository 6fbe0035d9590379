#!/usr/bin/env bash
# `granflow simulate` under mpirun on 4 and 8 ranks (oversubscribed), end to end: slabs and grids give the
# 1-rank output of the pour/orifice/removal silo (tests/mpi/pour-silo.yaml: 30000 steps, frames every 1000)
# to 1e-9 d, frame by frame. Slow (a few minutes on 2 cores): label slow; the engine-level equivalent,
# tests/mpi/test_many_ranks.cpp, runs in the default suite.
# Usage: test_cli_many_ranks.sh GRANFLOW MPIEXEC PYTHON
set -u
# shellcheck source=cli_common.sh
source "$(dirname "$0")/cli_common.sh" "$@"

"$G" -q simulate "$SCENE" -o "$T/one.h5" >/dev/null
for case in 4:4,1,1 4:2,2,1 4:1,2,2 8:8,1,1 8:2,2,2; do
  n=${case%%:*}
  grid=${case#*:}
  out="$T/n$n-${grid//,/x}.h5"
  check "$n ranks, grid $grid, completes" "$MPI" -n "$n" --oversubscribe "$G" -q simulate "$SCENE" -o "$out" --grid "$grid"
  check "  its file is valid" "$G" validate "$out"
  check "  agrees with 1 rank to 1e-9 d" "$PY" "$CMP" "$T/one.h5" "$out" 1e-9
done

finish
