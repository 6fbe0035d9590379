#!/usr/bin/env bash
# Throughput of granflow against LAMMPS on the same scene, measured in the same run (issue 4 formalises this).
# Scene (../shared/bench/lammps/): a settled dense packing of ~16,800 spheres, 14 d x NZ d cross-section, flat
# walls, gran/hooke/history k_n = 2e5, k_t = 2/7 k_n, gamma_n = 50, gamma_t = 0, mu = 0.3, dt = 1e-4, skin 0.2.
# Usage: bench/compare_lammps.sh GRANFLOW_BINARY [STEPS] [NZ]   (makes the packing with LAMMPS first, ~10 min)
# Prints particle-steps/s of both on 1 rank and their ratio.
set -euo pipefail
G=$(realpath "$1")
STEPS=${2:-10000}
NZ=${3:-30}
HERE=$(cd "$(dirname "$0")" && pwd)
SHARED="$HERE/../../shared/bench/lammps"
[ -d "$SHARED" ] || SHARED="$HERE/../shared/bench/lammps"
WORK=${WORK:-build/bench-lammps}
mkdir -p "$WORK"
cd "$WORK"
cp "$SHARED"/make_packing.in "$SHARED"/bench.in .
if [ ! -f "packed_${NZ}.restart" ]; then
  echo "making the packing with LAMMPS (150,000 steps)..."
  lmp -in make_packing.in -var nz "$NZ" -log make.log -screen none
fi
lmp -in "$HERE/lammps/dump_state.in" -var restart "packed_${NZ}.restart" -var out "packed_${NZ}.dump" -log none -screen none
"$G" -q convert "packed_${NZ}.dump" -o "packed_${NZ}.h5" --dt 1e-4 >/dev/null
cat >bench.yaml <<YAML
scene: lammps-bench-packing
timestep: 1.0e-4
steps: $STEPS
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, gamma_t: 0, mu: 0.3}
particles: {from: packed_${NZ}.h5}
walls:
  - {axis: x, position: 0, side: above}
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 14, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: $NZ, side: below}
neighbor: {skin: 0.2}
output: {every: $STEPS, compression: 0}
YAML
lmp -in bench.in -var nz "$NZ" -var nsteps "$STEPS" -log lammps.log -screen none
lammps_line=$(grep "^Loop time" lammps.log)
lt=$(awk '{print $4}' <<<"$lammps_line")
natoms=$(awk '{print $(NF-1)}' <<<"$lammps_line")
g_out=$("$G" -q simulate bench.yaml -o bench-out.h5)
gt=$(sed -E 's/.* in ([0-9.]+) s:.*/\1/' <<<"$g_out")
python3 - "$natoms" "$STEPS" "$lt" "$gt" <<'PY'
import sys
n, s, lt, gt = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
l, g = n * s / lt, n * s / gt
print(f"{n} particles, {s} steps, 1 rank")
print(f"LAMMPS   {lt:8.2f} s  {l:.3g} particle-steps/s")
print(f"granflow {gt:8.2f} s  {g:.3g} particle-steps/s")
print(f"ratio granflow/LAMMPS = {g / l:.2f}")
PY
