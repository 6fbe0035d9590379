#!/usr/bin/env bash
# MPI traffic of the DEM engine per rank and per step against the rank count at fixed particles per rank
# (weak scaling): runs bench_comm_scaling (counted by the PMPI library bench/mpicount, the engine untouched)
# at each rank count, oversubscribed, and prints two tables per grid: a summary (point-to-point messages and
# bytes, collective calls, the ranks they reach and their bytes, on plain steps, on rebuild steps and
# amortised over the run, also without the non-blocking collectives) and the same split by MPI function.
# Counts, not timings: oversubscribing a small machine changes the time a run takes, not what it sends.
# Usage: bench/comm_scaling.sh [BUILD_DIR]   (default build)
# Environment: RANKS (default "2 4 8 16 32 64"), GRIDS ("slab 3d"), STEPS (1000), BLOCK (lattice sites per
# rank, "6,6,6": 216 particles), NEWTON (off: DomainConfig::newton), MPIEXEC (mpiexec).
set -euo pipefail
BUILD="${1:-build}"
BIN="$BUILD/bench/bench_comm_scaling"
RANKS="${RANKS:-2 4 8 16 32 64}"
GRIDS="${GRIDS:-slab 3d}"
STEPS="${STEPS:-1000}"
BLOCK="${BLOCK:-6,6,6}"
NEWTON="${NEWTON:-off}"
MPIEXEC="${MPIEXEC:-mpiexec}"
if [ ! -x "$BIN" ]; then
  echo "comm_scaling.sh: $BIN not found: build it first (cmake --build $BUILD --target bench_comm_scaling)" >&2
  exit 2
fi
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
ROWS=$(mktemp)
trap 'rm -f "$ROWS"' EXIT
for grid in $GRIDS; do
  for n in $RANKS; do
    "$MPIEXEC" -n "$n" --oversubscribe "$BIN" --grid "$grid" --block "$BLOCK" --steps "$STEPS" --newton "$NEWTON" | grep '^row ' \
      | sed "s/^row /row $grid /" >>"$ROWS"
  done
done
python3 - "$ROWS" <<'EOF'
import sys
from collections import defaultdict

P2P = {"MPI_Send", "MPI_Isend", "MPI_Sendrecv", "MPI_Recv", "MPI_Irecv"}
rows = defaultdict(dict)  # (gridkind, ranks) -> {(phase, fn): (calls, msgs, bytes, maxbytes)}
info = {}
for line in open(sys.argv[1]):
    _, kind, ranks, grid, per_rank, steps, phase_steps, phase, fn, calls, msgs, b, mb = line.split()
    key = (kind, int(ranks))
    rows[key][(phase, fn)] = (float(calls), float(msgs), float(b), float(mb))
    info.setdefault(key, {"grid": grid, "per_rank": per_rank, "steps": int(steps)})
    info[key][phase] = int(phase_steps)


NONBLOCKING = {"MPI_Iallreduce", "MPI_Ialltoall", "MPI_Ialltoallv", "MPI_Ineighbor_alltoall",
               "MPI_Ineighbor_alltoallv"}


def split(d, phase):
    p2p_m = p2p_b = coll_c = coll_m = coll_b = nb_m = 0.0
    for (ph, fn), (c, m, b, _) in d.items():
        if ph != phase:
            continue
        if fn in P2P:
            p2p_m, p2p_b = p2p_m + m, p2p_b + b
        else:
            coll_c, coll_m, coll_b = coll_c + c, coll_m + m, coll_b + b
            if fn in NONBLOCKING:
                nb_m += m
    return p2p_m, p2p_b, coll_c, coll_m, coll_b, nb_m


for kind in dict.fromkeys(k for k, _ in rows):
    keys = sorted(k for k in rows if k[0] == kind)
    print(f"\n# grid {kind}. p2p: point-to-point sends (MPI_Isend); coll: collectives; reach: the other ranks a "
          "collective's data reaches (P - 1 for a global one); B: bytes this rank contributes "
          "(bench/mpicount/MpiCount.hpp); blocking msg+reach: without the non-blocking collectives "
          "(MPI_Iallreduce ...), whose latency runs behind computation")
    titles = {"plain": "plain steps (no rebuild)", "rebuild": "rebuild steps (migration, ghost exchange, balance)",
              "all": "amortised over every step of the run"}
    for phase in ("plain", "rebuild", "all"):
        print(f"\n## grid {kind}, {titles[phase]}: per rank and step, mean over ranks")
        head = ("ranks", "grid", "particles/rank", "steps", "p2p msg", "p2p B", "coll calls", "coll reach",
                "coll B", "msg+reach", "B", "blocking msg+reach")
        out = [head]
        for key in keys:
            i = info[key]
            v = split(rows[key], phase)
            out.append((str(key[1]), i["grid"], i["per_rank"], f"{i.get(phase, 0)}/{i['steps']}",
                        *(f"{x:.4g}" for x in v[:5]), f"{v[0] + v[3]:.4g}", f"{v[1] + v[4]:.4g}",
                        f"{v[0] + v[3] - v[5]:.4g}"))
        widths = [max(len(r[c]) for r in out) for c in range(len(head))]
        for r in out:
            print("  ".join(x.rjust(w) for x, w in zip(r, widths)))
    print(f"\n## grid {kind}, by function: per rank and step of the phase, mean over ranks (max B: the "
          "busiest rank)")
    out = [("ranks", "phase", "function", "calls", "msg/reach", "B", "max B")]
    for key in keys:
        for phase in ("plain", "rebuild"):
            for (ph, fn), (c, m, b, mb) in sorted(rows[key].items()):
                if ph == phase:
                    out.append((str(key[1]), phase, fn, f"{c:.4g}", f"{m:.4g}", f"{b:.4g}", f"{mb:.4g}"))
    widths = [max(len(r[c]) for r in out) for c in range(7)]
    for r in out:
        print("  ".join(v.rjust(w) if k != 2 else v.ljust(w) for k, (v, w) in enumerate(zip(r, widths))))
EOF
