#!/usr/bin/env bash
# The granflow demo, end to end, with the stages that exist today (each run for real, nothing mocked):
#   1. simulate: a small silo drains through its slit (granflow's DEM engine, paper model B contact law)
#   2. info / validate: what the trajectory file holds, and every schema invariant checked
#   3. export:   XDMF for ParaView, extended XYZ for OVITO
#   4. MPI:      the same silo on 2 ranks (slabs along x, one file written collectively), compared with 1 rank
#   5. interop:  a LAMMPS run of a settling packing converted into the same schema
#   6. laser sheet: the silo imaged through a virtual laser sheet, the images tracked, the tracking scored
#                against the simulation's ground truth
#   7. compare:  the paper's statistics of the simulation, the tracked images and their ground truth side by
#                side (stats.h5), with figures and a report page
# Usage: demo.sh GRANFLOW_BINARY OUTPUT_DIR
set -euo pipefail
G=$(realpath "$1")
OUT="$2"
HERE=$(cd "$(dirname "$0")" && pwd)
SCENES="$HERE/../scenes"
mkdir -p "$OUT"
OUT=$(realpath "$OUT")
start=$(date +%s%N)
elapsed() { local ms=$((($(date +%s%N) - $1) / 1000000)); printf '%d.%01d s' $((ms / 1000)) $((ms % 1000 / 100)); }
step() { printf '\n== %s\n' "$*"; }

step "1/7 simulate: a small silo drains through its slit (granflow DEM, 6 tau)"
"$G" simulate "$SCENES/demo/small-silo.yaml" -o "$OUT/silo.h5" --progress 5

step "2/7 info and validate"
"$G" info "$OUT/silo.h5"
"$G" validate "$OUT/silo.h5"

step "3/7 export: XDMF (ParaView) and extended XYZ (OVITO, every 5th frame)"
"$G" convert "$OUT/silo.h5" -o "$OUT/silo.xdmf"
"$G" convert "$OUT/silo.h5" -o "$OUT/silo.xyz" --stride 5

step "4/7 MPI: the same silo on 2 ranks, one file written collectively; compared with the 1-rank run"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
mpirun -n 2 --oversubscribe "$G" simulate "$SCENES/demo/small-silo.yaml" -o "$OUT/silo-2ranks.h5" --progress 5
/usr/bin/python3 "$HERE/../tests/mpi/compare_runs.py" "$OUT/silo.h5" "$OUT/silo-2ranks.h5" 1e-6 ||
  echo "(the runs depart beyond 1e-6 after a few tau: round-off grown by the flow; compare statistics, as tests/mpi does)"

step "5/7 interop: a LAMMPS run (2,592 spheres settling, 2 tau) converted into the same schema"
t0=$(date +%s%N)
(cd "$OUT" && lmp -in "$HERE/demo/lammps-settle.in" -var steps 20000 -var every 1000 -log lammps.log -screen none)
grep -E "^Loop time" "$OUT/lammps.log" || true
echo "LAMMPS took $(elapsed "$t0")"
"$G" convert "$OUT/settle.dump" -o "$OUT/settle.h5" --dt 1e-4 --xdmf
"$G" validate "$OUT/settle.h5"

step "6/7 laser sheet: render the silo through a sheet at y = 4 d (400 x 400 px, 20 px/d, SNR 20, 3-5 tau), track, score"
rm -rf "$OUT/sheet"
"$G" render "$OUT/silo.h5" -o "$OUT/sheet" --sheet 4 --size 400,400 --window 20,0 --start 3 --frames 41 \
  --interval-tau 0.05 --snr 20
"$G" track "$OUT/sheet/img_%05d.png" -c "$OUT/sheet/render.yaml" -o "$OUT/tracked.h5" --truth "$OUT/sheet/truth.h5"
"$G" validate "$OUT/tracked.h5"

step "7/7 compare: statistics of the simulation, the tracked sheet and its truth side by side; figures and report"
"$G" compare "$OUT/silo.h5" "$OUT/tracked.h5" "$OUT/sheet/truth.h5" -l simulation -l tracked -l truth \
  -c "$SCENES/demo/compare.yaml" -o "$OUT/compare"
"$G" plot "$OUT/compare"

printf '\ndemo finished in %s. Outputs in %s:\n' "$(elapsed "$start")" "$OUT"
printf '  %-14s %s\n' silo.h5 "granflow DEM trajectories of the draining silo (granflow info / validate; h5py)" \
  silo-2ranks.h5 "the same run on 2 MPI ranks" silo.xdmf "open in ParaView (references silo.h5)" silo.xyz "open in OVITO" \
  settle.h5 "the LAMMPS run in granflow's schema (+ settle.xdmf)" settle.dump "LAMMPS's own dump" \
  sheet/ "virtual laser-sheet images of the silo (img_*.png), their ground truth truth.h5, render.yaml" \
  tracked.h5 "the images tracked (source experiment, x and z), with tracked.frames.tsv per frame" \
  compare/ "stats.h5 (data-schemas/stats.md), figures/*.png|svg and report.md: the comparison"
