#!/usr/bin/env bash
# Throughput of granflow against LAMMPS (Debian `lammps`) on identical scenes, measured in the same run, on 1 and
# 2 MPI ranks (issue 4). Both start from the same state and use the same contact law (gran/hooke/history,
# k_n = 2e5, k_t = 2/7 k_n, gamma_n = 50, gamma_t = 0, mu = 0.3), dt = 1e-4, skin 0.2, neighbour check every step,
# newton off (each pair across ranks computed on both ranks); SKIN and NEWTON (environment) change the skin (d)
# and newton (on/off) of both codes alike (LAMMPS `neighbor SKIN bin` and `newton on|off off`: pairs on or off,
# bonds off, as they cannot change after the restart's box; granflow `neighbor: {skin, newton}`).
#   (a) packing: the settled dense packing of ../shared/bench/lammps/ (16,848 spheres, 14 d x NZ d, flat walls),
#       LAMMPS runs the shared bench.in from its restart.
#   (b) silo: the same packing drains through a 6 d slit orifice (two solid blocks -5 < x < 0 replace the floor),
#       particles below x = -10 removed every 1000 steps; LAMMPS runs bench/lammps/silo.in (fix wall/gran/region
#       on two blocks, delete_atoms), granflow the equivalent scene.
# Usage: bench/compare_lammps.sh GRANFLOW_BINARY [STEPS] [NZ] [RANKS]
#   STEPS (default 10000; scene b rounds to whole 1000-step chunks), NZ (30), RANKS ("1 2").
# The packing is made with LAMMPS on first use (~7 min) and kept in $WORK (default build/bench-lammps).
# Prints particle-steps/s of both codes, their ratio per scene and rank count, and parallel efficiencies.
# The interval timed is the time stepping on both sides: LAMMPS's "Loop time" (summed over scene b's runs;
# without each run's set-up: its neighbour build and first force evaluation), granflow's "stepping" time on
# rank 0 (Engine::run's steps, EngineTimings::total(); without the set-up's first force evaluation, the
# trajectory's frames and scene b's removals between chunks, which LAMMPS also does outside its loops). The
# ratio on granflow's whole run (from its start after the set-up to the last frame written, which the
# throughput columns used before 2026-12-25) is printed beside it as "ratio (run)".
set -euo pipefail
G=$(realpath "$1")
STEPS=${2:-10000}
NZ=${3:-30}
RANKS=${4:-"1 2"}
HERE=$(cd "$(dirname "$0")" && pwd)
SHARED="$HERE/../../shared/bench/lammps"
[ -d "$SHARED" ] || SHARED="$HERE/../shared/bench/lammps"
WORK=${WORK:-build/bench-lammps}
SKIN=${SKIN:-0.2}
NEWTON=${NEWTON:-off}
case "$NEWTON" in on | off) ;; *) echo "compare_lammps.sh: NEWTON=$NEWTON: on or off" >&2; exit 2 ;; esac
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
mkdir -p "$WORK"
cd "$WORK"
cp "$SHARED"/make_packing.in .
# The runs' inputs with this skin and newton (the packing itself is made as the shared input says).
for f in "$SHARED"/bench.in "$HERE"/lammps/silo.in; do
  sed -E -e "s/^neighbor( +)[0-9.]+ bin/neighbor\1$SKIN bin/" -e "s/^newton( +)off\b.*/newton\1$NEWTON off/" "$f" \
    >"$(basename "$f")"
done
if [ ! -f "packed_${NZ}.restart" ]; then
  echo "making the packing with LAMMPS (150,000 steps)..."
  lmp -in make_packing.in -var nz "$NZ" -log make.log -screen none
fi
CHUNKS=$(((STEPS + 999) / 1000))
SILO_STEPS=$((CHUNKS * 1000))
# The same state for both codes: a dump for granflow, a data file (box extended below the orifice) for LAMMPS.
lmp -in "$HERE/lammps/dump_state.in" -var restart "packed_${NZ}.restart" -var out "packed_${NZ}.dump" -log none -screen none
"$G" -q convert "packed_${NZ}.dump" -o "packed_${NZ}.h5" --dt 1e-4 >/dev/null
lmp -in "$HERE/lammps/write_data.in" -var restart "packed_${NZ}.restart" -var out "packed_${NZ}.data" -log none -screen none
sed -E 's/^.* xlo xhi$/-12 80 xlo xhi/' "packed_${NZ}.data" >"silo_${NZ}.data"
ZL=$(python3 -c "print($NZ/2-3)")
ZR=$(python3 -c "print($NZ/2+3)")
cat >packing.yaml <<YAML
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
neighbor: {skin: $SKIN, newton: $NEWTON}
output: {every: $STEPS, compression: 0}
YAML
cat >silo.yaml <<YAML
scene: lammps-bench-silo
timestep: 1.0e-4
steps: $SILO_STEPS
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, gamma_t: 0, mu: 0.3}
particles: {from: packed_${NZ}.h5}
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 14, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: $NZ, side: below}
blocks:
  - {x: [-5, 0], y: [-1, 15], z: [-1, $ZL]}
  - {x: [-5, 0], y: [-1, 15], z: [$ZR, $((NZ + 1))]}
removal: {below_x: -10}
neighbor: {skin: $SKIN, newton: $NEWTON}
output: {every: $SILO_STEPS, compression: 0}
YAML

launch() {  # launch RANKS command...
  if [ "$1" -eq 1 ]; then shift; "$@"; else local n=$1; shift; mpirun -n "$n" --oversubscribe "$@"; fi
}
results=()
for scene in packing silo; do
  for n in $RANKS; do
    if [ "$scene" = packing ]; then
      launch "$n" lmp -in bench.in -var nz "$NZ" -var nsteps "$STEPS" -log "lammps-$scene-$n.log" -screen none
      steps=$STEPS
    else
      launch "$n" lmp -in silo.in -var nz "$NZ" -var nchunks "$CHUNKS" -log "lammps-$scene-$n.log" -screen none
      steps=$SILO_STEPS
    fi
    # LAMMPS: the sum of its loop times (scene b runs in 1000-step chunks), particle count at the start.
    lt=$(awk '/^Loop time/ {s += $4} END {print s}' "lammps-$scene-$n.log")
    natoms=$(awk '/^Loop time/ {print $(NF-1); exit}' "lammps-$scene-$n.log")
    lend=$(awk '/^Loop time/ {n = $(NF-1)} END {print n}' "lammps-$scene-$n.log")
    out=$(launch "$n" "$G" -q simulate "$scene.yaml" -o "granflow-$scene-$n.h5")
    gt=$(sed -E 's/.* in ([0-9.]+) s:.*/\1/' <<<"$out")
    gs=$(sed -E 's/.*; stepping ([0-9.]+) s.*/\1/' <<<"$out")
    if [[ "$out" != *"; stepping "* ]]; then  # a binary from before the stepping time: its whole run
      echo "compare_lammps.sh: $G prints no stepping time: granflow s is its whole run" >&2
      gs=$gt
    fi
    gend=$(sed -E 's/.* steps of ([0-9]+) particles.*/\1/' <<<"$out")
    results+=("$scene $n $natoms $steps $lt $gs $gt $lend $gend")
  done
done
python3 - "${results[@]}" <<'PY'
import sys
rows = [r.split() for r in sys.argv[1:]]
print(f"{'scene':8} {'ranks':>5} {'particles':>9} {'steps':>6} {'LAMMPS s':>9} {'granflow s':>10} "
      f"{'LAMMPS p-steps/s':>16} {'granflow p-steps/s':>18} {'ratio':>6} {'run s':>6} {'ratio (run)':>11} "
      f"{'left (L/g)':>12}")
rate = {}
for scene, n, natoms, steps, lt, gs, gt, lend, gend in rows:
    n, natoms, steps, lt, gs, gt = int(n), int(natoms), int(steps), float(lt), float(gs), float(gt)
    l, g = natoms * steps / lt, natoms * steps / gs
    rate[(scene, n)] = (l, g)
    print(f"{scene:8} {n:5d} {natoms:9d} {steps:6d} {lt:9.2f} {gs:10.2f} {l:16.3g} {g:18.3g} {g / l:6.2f} "
          f"{gt:6.2f} {lt / gt:11.2f} {lend + '/' + gend:>12}")
for scene in ("packing", "silo"):
    ns = sorted(n for s, n in rate if s == scene)
    for n in ns[1:]:
        (l1, g1), (ln, gn) = rate[(scene, ns[0])], rate[(scene, n)]
        print(f"parallel efficiency {scene} {ns[0]} -> {n} ranks: LAMMPS {ln / l1 / n * ns[0]:.0%}, "
              f"granflow {gn / g1 / n * ns[0]:.0%}")
PY
