#!/usr/bin/env bash
# The granflow demo, end to end, with the stages that exist today (each run for real, nothing mocked):
#   1. simulate: a small silo drains through its slit (granflow's DEM engine, paper model B contact law)
#   2. info / validate: what the trajectory file holds, and every schema invariant checked
#   3. export:   XDMF for ParaView, extended XYZ for OVITO
#   4. interop:  a LAMMPS run of a settling packing converted into the same schema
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

step "1/4 simulate: a small silo drains through its slit (granflow DEM, 6 tau)"
"$G" simulate "$SCENES/demo/small-silo.yaml" -o "$OUT/silo.h5" --progress 5

step "2/4 info and validate"
"$G" info "$OUT/silo.h5"
"$G" validate "$OUT/silo.h5"

step "3/4 export: XDMF (ParaView) and extended XYZ (OVITO, every 5th frame)"
"$G" convert "$OUT/silo.h5" -o "$OUT/silo.xdmf"
"$G" convert "$OUT/silo.h5" -o "$OUT/silo.xyz" --stride 5

step "4/4 interop: a LAMMPS run (2,592 spheres settling, 2 tau) converted into the same schema"
t0=$(date +%s%N)
(cd "$OUT" && lmp -in "$HERE/demo/lammps-settle.in" -var steps 20000 -var every 1000 -log lammps.log -screen none)
grep -E "^Loop time" "$OUT/lammps.log" || true
echo "LAMMPS took $(elapsed "$t0")"
"$G" convert "$OUT/settle.dump" -o "$OUT/settle.h5" --dt 1e-4 --xdmf
"$G" validate "$OUT/settle.h5"

printf '\ndemo finished in %s. Outputs in %s:\n' "$(elapsed "$start")" "$OUT"
printf '  %-14s %s\n' silo.h5 "granflow DEM trajectories of the draining silo (granflow info / validate; h5py)" \
  silo.xdmf "open in ParaView (references silo.h5)" silo.xyz "open in OVITO" \
  settle.h5 "the LAMMPS run in granflow's schema (+ settle.xdmf)" settle.dump "LAMMPS's own dump"
