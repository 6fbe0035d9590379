#!/usr/bin/env bash
# The granflow demo, end to end (each stage run for real, nothing mocked; ~1-2 min on 2 cores):
#   1. simulate: a small silo drains through its slit (granflow's DEM engine, paper model B: Hooke, mu = 0.3)
#   2. info / validate: what the trajectory file holds, and every schema invariant checked
#   3. export:   XDMF for ParaView, extended XYZ for OVITO
#   4. MPI:      the same silo on 2 ranks (slabs along x, one file written collectively), compared with 1 rank
#   5. a second contact model: the same silo with Hertzian contacts (paper model E), on 2 ranks
#   6. interop:  a LAMMPS run of a settling packing converted into the same schema
#   7. laser sheets at layers 1-4: the layers fitted to the simulation's n(y), the silo imaged through a virtual
#                laser sheet at each, the images tracked and the tracking scored against the ground truth
#   8. compare:  the paper's statistics side by side, (a) tracked sheets against their simulated truth and the
#                whole simulation (the measurement error, and the bias of seeing only inside a sheet) and
#                (b) Hooke against Hertz; figures and a report page (compare/report.md)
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

step "1/8 simulate: a small silo drains through its slit (granflow DEM, model B: Hooke, 6 tau)"
"$G" simulate "$SCENES/demo/small-silo.yaml" -o "$OUT/silo.h5" --progress 5

step "2/8 info and validate"
"$G" info "$OUT/silo.h5"
"$G" validate "$OUT/silo.h5"

step "3/8 export: XDMF (ParaView) and extended XYZ (OVITO, every 20th frame)"
"$G" convert "$OUT/silo.h5" -o "$OUT/silo.xdmf"
"$G" convert "$OUT/silo.h5" -o "$OUT/silo.xyz" --stride 20

step "4/8 MPI: the same silo on 2 ranks, one file written collectively; compared with the 1-rank run"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
mpirun -n 2 --oversubscribe "$G" simulate "$SCENES/demo/small-silo.yaml" -o "$OUT/silo-2ranks.h5" --progress 5
/usr/bin/python3 "$HERE/../tests/mpi/compare_runs.py" "$OUT/silo.h5" "$OUT/silo-2ranks.h5" 1e-6 ||
  echo "(the runs depart beyond 1e-6 after a few tau: round-off grown by the flow; compare statistics, as tests/mpi does)"

step "5/8 a second contact model: the same silo with Hertzian contacts (paper model E), on 2 ranks"
mpirun -n 2 --oversubscribe "$G" simulate "$SCENES/demo/small-silo-hertz.yaml" -o "$OUT/silo-hertz.h5" --progress 5

step "6/8 interop: a LAMMPS run (2,592 spheres settling, 2 tau) converted into the same schema"
t0=$(date +%s%N)
(cd "$OUT" && lmp -in "$HERE/demo/lammps-settle.in" -var steps 20000 -var every 1000 -log lammps.log -screen none)
grep -E "^Loop time" "$OUT/lammps.log" || true
echo "LAMMPS took $(elapsed "$t0")"
"$G" convert "$OUT/settle.dump" -o "$OUT/settle.h5" --dt 1e-4 --xdmf
"$G" validate "$OUT/settle.h5"

step "7/8 laser sheets at layers 1-4 (400 x 400 px, 20 px/d, SNR 20, 3-5 tau at 0.05 tau per image): render, track, score"
# The layers: Gaussian fits to the simulation's n(y) (granflow compare), read from its stats.h5.
"$G" -q compare "$OUT/silo.h5" -l simulation -c "$SCENES/demo/compare.yaml" -o "$OUT/layers" >/dev/null
read -r -a LAYER_Y < <(/usr/bin/python3 - "$OUT/layers/stats.h5" <<'PY'
import sys, h5py
t = h5py.File(sys.argv[1], "r")["inputs/simulation/layers"]
print(" ".join(f"{y:.3f}" for y in t["centre"][:]))
print(f"layers {t.attrs['positions'].decode()}: y = " + ", ".join(f"{y:.3f}" for y in t["centre"][:]) + " d",
      file=sys.stderr)
PY
)
TRACKED=() TRUTH=() TRACKED_L=() TRUTH_L=()
for i in 1 2 3 4; do
  y=${LAYER_Y[$((i - 1))]}
  echo "-- layer $i: sheet at y = $y d"
  rm -rf "$OUT/sheet-L$i"
  "$G" -q render "$OUT/silo.h5" -o "$OUT/sheet-L$i" --sheet "$y" --size 400,400 --window 20,0 --start 3 \
    --frames 41 --interval-tau 0.05 --snr 20 --seed "$i"
  "$G" track "$OUT/sheet-L$i/img_%05d.png" -c "$OUT/sheet-L$i/render.yaml" -o "$OUT/tracked-L$i.h5" \
    --truth "$OUT/sheet-L$i/truth.h5"
  "$G" validate "$OUT/tracked-L$i.h5"
  TRACKED+=("$OUT/tracked-L$i.h5") TRUTH+=("$OUT/sheet-L$i/truth.h5") TRACKED_L+=(-l tracked) TRUTH_L+=(-l truth)
done

step "8/8 compare: tracked sheets against their truth and the simulation; Hooke against Hertz; figures and report"
# The four sheets of each kind share a label: one input measured layer by layer, as the paper's experiment.
"$G" compare "$OUT/silo.h5" "$OUT/silo-hertz.h5" "${TRACKED[@]}" "${TRUTH[@]}" -l hooke -l hertz "${TRACKED_L[@]}" \
  "${TRUTH_L[@]}" -c "$SCENES/demo/compare.yaml" -o "$OUT/compare"
# The report's differences: tracked - truth is the measurement error (detection, refinement, linking), truth -
# hooke the bias of seeing only inside the sheets (the same particles' true motion, cut to the sheet), hertz - hooke
# the contact law.
"$G" plot "$OUT/compare" --difference tracked,truth --difference truth,hooke --difference hertz,hooke

printf '\ndemo finished in %s. Outputs in %s:\n' "$(elapsed "$start")" "$OUT"
printf '  %-22s %s\n' silo.h5 "granflow DEM trajectories of the draining silo, model B (granflow info / validate; h5py)" \
  silo-2ranks.h5 "the same run on 2 MPI ranks" silo-hertz.h5 "the same silo with Hertzian contacts (model E), 2 ranks" \
  silo.xdmf "open in ParaView (references silo.h5)" silo.xyz "open in OVITO" \
  settle.h5 "the LAMMPS run in granflow's schema (+ settle.xdmf)" settle.dump "LAMMPS's own dump" \
  "sheet-L1/ .. sheet-L4/" "virtual laser-sheet images at layers 1-4 (img_*.png), their ground truth truth.h5, render.yaml" \
  "tracked-L1.h5 .. L4.h5" "the images tracked (source experiment, x and z), with tracked-L*.frames.tsv per frame" \
  layers/ "the simulation's statistics alone (the fitted layers the sheets were placed at)" \
  compare/ "stats.h5 (data-schemas/stats.md), figures/*.png|svg and the report: compare/report.md"
printf '\nThe report: %s\n' "$OUT/compare/report.md"
