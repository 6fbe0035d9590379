#!/usr/bin/env bash
# The granflow demo, end to end, with the stages that exist today (each run for real, nothing mocked):
#   1. simulate: a settling packing in LAMMPS (granflow's own DEM engine is the next stage to land)
#   2. convert:  its dump -> trajectories.h5 (schema v1), with an XDMF sidecar for ParaView
#   3. info / validate: what the file holds, and every schema invariant checked
#   4. export:   extended XYZ for OVITO
# Usage: demo.sh GRANFLOW_BINARY OUTPUT_DIR
set -euo pipefail
G=$(realpath "$1")
OUT="$2"
HERE=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$OUT"
OUT=$(realpath "$OUT")
start=$(date +%s%N)
elapsed() { local ms=$((($(date +%s%N) - $1) / 1000000)); printf '%d.%01d s' $((ms / 1000)) $((ms % 1000 / 100)); }
step() { printf '\n== %s\n' "$*"; }

step "1/4 simulate: ~2,000 spheres settling under gravity (LAMMPS, paper contact parameters, 10 tau)"
t0=$(date +%s%N)
(cd "$OUT" && lmp -in "$HERE/demo/lammps-settle.in" -var steps 100000 -var every 2000 -log lammps.log -screen none)
grep -E "^Loop time" "$OUT/lammps.log" || true
echo "simulation took $(elapsed "$t0")"

step "2/4 convert: LAMMPS dump -> trajectories.h5 (+ XDMF)"
"$G" convert "$OUT/settle.dump" -o "$OUT/settle.h5" --dt 1e-4 --xdmf

step "3/4 info and validate"
"$G" info "$OUT/settle.h5"
"$G" validate "$OUT/settle.h5"

step "4/4 export: extended XYZ for OVITO (every 5th frame)"
"$G" convert "$OUT/settle.h5" -o "$OUT/settle.xyz" --stride 5

printf '\ndemo finished in %s. Outputs in %s:\n' "$(elapsed "$start")" "$OUT"
printf '  %-14s %s\n' settle.h5 "trajectories (granflow info / validate; h5py reads it directly)" \
  settle.xdmf "open in ParaView (references settle.h5)" settle.xyz "open in OVITO" \
  settle.dump "LAMMPS's own dump" lammps.log "LAMMPS log"
