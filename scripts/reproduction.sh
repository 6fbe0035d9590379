#!/usr/bin/env bash
# The paper's reproduction on the reduced model B (issue 7; scenes/paper/README.md), resumable, then the report.
#   1. runs what is missing in RUNS (each stage checkpoints every 4 min; rerunning this command resumes it):
#      reduced-B-fill      the settled packing (granflow, 2 ranks; ~20 min)
#      reduced-B-drain     60 tau of drainage from it (granflow, 2 ranks; ~25 min)
#      reduced-B-restricted the same with the outflow restricted (paper III D; 80 tau, ~35 min)
#      reduced-{E,B,D}-waves 30 tau of drainage of the same packing with models E, B, D, snapshots 0.05 tau apart
#                          (paper Sec. IV; ~15, ~15, ~50 min)
#      reduced-B-turned    25 tau of drainage of the packing turned 180 degrees about the silo's axis (~12 min),
#      lammps-reduced-B-turned  the same in LAMMPS (~20 min): the ensemble of realisations
#      reduced-{A,C}-friction   25 tau of drainage of B's packing with mu = 0.2 and 0.4 (~12 min each)
#      lammps-reduced-B    the drainage of the same packing in LAMMPS (Debian `lammps`, 2 ranks; ~35 min alone;
#                          not resumable: an interrupted LAMMPS run starts again)
#   2. granflow compare / plot on each (RUNS/report/...), the error-against-run-time windows, and the change
#      with dt (bench/error_vs_dt.sh: the reduced model B for 25 tau at three timesteps; ~25 min)
#   3. docs/reproduction.md and its figures in docs/reproduction/ (scripts/make_reproduction.py)
# With FULL=1 it also runs the paper's full geometry for model B (paper-B-pour, paper-B-drain: days on 2 cores,
# checkpointed every 4 min; each rerun resumes it), whose numbers then join the report's headline table.
# Usage: scripts/reproduction.sh RUNS [--report-only]      (from the repository root; GRANFLOW=binary to override;
#        LAMMPS_TAU=40 for a shorter LAMMPS run, default 60 tau: the side-by-side window ends where it ends)
# Times above: this 2-core VM with nothing else running.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
G=$(realpath "${GRANFLOW:-$ROOT/build/cli/granflow}")
RUNS=${1:?usage: scripts/reproduction.sh RUNS [--report-only]}
MODE=${2:-}
LAMMPS_TAU=${LAMMPS_TAU:-60}
SCN="$ROOT/scenes/paper"
mkdir -p "$RUNS"
RUNS=$(realpath "$RUNS")
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
cd "$RUNS"

stage() {  # stage NAME: granflow on 2 ranks, resumed from its checkpoint when one exists
  local name=$1
  if [ -f "$name.h5" ]; then echo "$name.h5: done"; return; fi
  local resume=()
  [ -f "$name.h5.checkpoint" ] && resume=(--resume "$name.h5.checkpoint") && echo "$name: resuming"
  echo "$name: running (log $RUNS/$name.log)"
  mpirun -n 2 --oversubscribe "$G" simulate "$SCN/$name.yaml" -o "$name.h5" --checkpoint-minutes 4 \
    "${resume[@]}" >>"$name.log" 2>&1
}

lammps_run() {  # lammps_run DIR OUTPUT TAU [h5_to_data options]: the reduced B drainage in LAMMPS from the fill
  local dir=$1 out=$2 tau=$3
  shift 3
  if [ -f "$out.h5" ]; then echo "$out.h5: done"; return; fi
  echo "$out: running LAMMPS (log $RUNS/$dir/lammps.log)"
  rm -rf "$dir" && mkdir -p "$dir"
  /usr/bin/python3 "$ROOT/bench/lammps/h5_to_data.py" reduced-B-fill.h5 "$dir/reduced-B.data" \
    --box=-12,230,-1,15,-1,21 --frozen-y 1 "$@"
  (cd "$dir" && mpirun -n 2 --oversubscribe lmp -in "$ROOT/bench/lammps/reduced-B-drain.in" \
    -var data reduced-B.data -var nchunks $((tau * 10)) -var every 5000 -log lammps.log -screen none)
  # shellcheck disable=SC2046  # (the dump names hold no spaces; ls -v puts the steps in numeric order)
  "$G" -q convert $(ls -v "$dir"/dump.reduced-B.*.txt) -o "$out.h5" --dt 1e-4 --frozen-types 2
  rm -f "$dir"/dump.reduced-B.*.txt
}

if [ "$MODE" != --report-only ] && [ "${FULL:-0}" = 1 ]; then
  # The paper's full geometry (scenes/paper/README.md: ~200 h on 2 cores); rerun the command to resume it.
  stage paper-B-pour
  stage paper-B-drain
fi
if [ "$MODE" != --report-only ]; then
  stage reduced-B-fill
  stage reduced-B-drain
  stage reduced-B-restricted
  # the velocity waves against the contact law (paper Sec. IV): B, D, E from the same packing, 0.05 tau snapshots
  stage reduced-E-waves
  stage reduced-B-waves
  # the ensemble: the packing turned by 180 degrees about the silo's axis (paper Sec. V C), in both codes, 25 tau
  stage reduced-B-turned
  lammps_run lammps-B-turned lammps-reduced-B-turned 25 --rotate-about-x 7,10
  stage reduced-D-waves
  # friction (paper Fig. 3a): models A and C drain B's packing, 25 tau each
  stage reduced-A-friction
  stage reduced-C-friction
  lammps_run lammps-B lammps-reduced-B "$LAMMPS_TAU"
fi

for f in reduced-B-fill.h5 reduced-B-drain.h5; do
  [ -f "$f" ] || { echo "reproduction: $RUNS/$f is missing: run without --report-only first" >&2; exit 2; }
done
mkdir -p report
# (a) the reduced model B, and granflow and LAMMPS side by side on it over the window both runs cover
"$G" -q compare reduced-B-drain.h5 -l granflow -c "$SCN/reduced-B-compare.yaml" -o report/B
"$G" -q plot report/B
if [ -f lammps-reduced-B.h5 ]; then
  lend=$("$G" info --json lammps-reduced-B.h5 | /usr/bin/python3 -c "import json, sys; print('%g' % json.load(sys.stdin)['time_range'][1])")
  sed -E "s/^window: .*/window: [15, $lend]/" "$SCN/reduced-B-compare.yaml" >report/B-lammps.yaml
  "$G" -q compare reduced-B-drain.h5 lammps-reduced-B.h5 -l granflow -l LAMMPS -c report/B-lammps.yaml -o report/B-lammps
  "$G" -q plot report/B-lammps
fi
# (a') the full geometry, when it has run: the paper's windows and regions (the compare defaults)
if [ -f paper-B-drain.h5 ]; then
  "$G" -q compare paper-B-drain.h5 -l full -o report/full
  "$G" -q plot report/full
fi
# (b) the restricted outflow (rate independence)
if [ -f reduced-B-restricted.h5 ]; then
  "$G" -q compare reduced-B-restricted.h5 -l restricted -c "$SCN/reduced-B-restricted-compare.yaml" -o report/restricted
  "$G" -q plot report/restricted
fi
# (c) the static packing: the fill's last snapshot (layer positions at rest)
"$G" -q compare reduced-B-fill.h5 -l static -c "$SCN/reduced-B-static-compare.yaml" -o report/static
# (d) error against run time: the same statistics over windows of growing length
for T in 5 10 20 30 45; do
  sed -E "s/^window: .*/window: [15, $((15 + T))]/" "$SCN/reduced-B-compare.yaml" >"report/window-$T.yaml"
  "$G" -q compare reduced-B-drain.h5 -l granflow -c "report/window-$T.yaml" -o "report/window-$T"
done
# (e) the change with dt: the reduced model B for 25 tau from the settled packing at dt = 2e-4, 1e-4 and 5e-5
#     (~25 min; the 1e-4 run is the first 25 tau of reduced-B-drain.h5: the same state, scene and seed)
mkdir -p report/dt
if [ ! -e report/dt/run-dt1e-4.h5 ]; then
  ln -s ../../reduced-B-drain.h5 report/dt/run-dt1e-4.h5
  awk '/steps of .* particles in/ { for (i = 1; i < NF; i++) if ($(i + 1) == "s:") s += $i } END { print s * 25 / 60 }' \
    reduced-B-drain.log >report/dt/run-dt1e-4.time
fi
if [ "$MODE" != --report-only ]; then  # runs only the timesteps not run yet, then redoes the table
  bash "$ROOT/bench/error_vs_dt.sh" "$G" "$SCN/reduced-B-drain.yaml" "$SCN/reduced-B-compare.yaml" 25 10 25 report/dt \
    >/dev/null
fi
# (f) the control: two granflow realisations (dt 1e-4 and 2e-4: chaos makes them independent) and LAMMPS over
#       the window all three cover, so the granflow-LAMMPS differences can be read against granflow-granflow ones
if [ -f lammps-reduced-B.h5 ] && [ -f report/dt/run-dt2e-4.h5 ]; then
  sed -E "s/^window: .*/window: [10, 25]/" "$SCN/reduced-B-compare.yaml" >report/control.yaml
  "$G" -q compare reduced-B-drain.h5 report/dt/run-dt2e-4.h5 lammps-reduced-B.h5 -l granflow -l granflow-dt2e-4 \
    -l LAMMPS -c report/control.yaml -o report/control
fi
# (f') the ensemble over 10-25 tau: granflow's realisations (both packings, and the dt runs of the other) and
#      LAMMPS's (both packings), so the scatter between realisations can be set beside the bootstrap errors
if [ -f reduced-B-turned.h5 ] && [ -f lammps-reduced-B-turned.h5 ] && [ -f lammps-reduced-B.h5 ]; then
  ef=(reduced-B-drain.h5 reduced-B-turned.h5) el=(-l granflow -l granflow-turned)
  for d in 5e-5 2e-4; do
    [ -f "report/dt/run-dt$d.h5" ] && ef+=("report/dt/run-dt$d.h5") && el+=(-l "granflow-dt$d")
  done
  # the waves run of model B: the same scene written every 0.05 tau, which also removes the particles below the
  # slit at those steps (removal runs at every snapshot and every 1000 steps): another realisation
  [ -f reduced-B-waves.h5 ] && ef+=(reduced-B-waves.h5) && el+=(-l granflow-waves)
  ef+=(lammps-reduced-B.h5 lammps-reduced-B-turned.h5) el+=(-l LAMMPS -l LAMMPS-turned)
  sed -E "s/^window: .*/window: [10, 25]/" "$SCN/reduced-B-compare.yaml" >report/ensemble.yaml
  "$G" -q compare "${ef[@]}" "${el[@]}" -c report/ensemble.yaml -o report/ensemble
fi
# (f'') friction: models A, B (both packings) and C over 10-25 tau
if [ -f reduced-A-friction.h5 ] && [ -f reduced-C-friction.h5 ]; then
  sed -E "s/^window: .*/window: [10, 25]/" "$SCN/reduced-B-compare.yaml" >report/friction.yaml
  ff=(reduced-A-friction.h5 reduced-B-drain.h5) fl=(-l A -l B)
  [ -f reduced-B-turned.h5 ] && ff+=(reduced-B-turned.h5) && fl+=(-l B-turned)
  "$G" -q compare "${ff[@]}" reduced-C-friction.h5 "${fl[@]}" -l C -c report/friction.yaml -o report/friction
  "$G" -q plot report/friction
fi
# (g) the velocity waves with models B, D and E (whichever have run)
wf=() wl=()  # files, then their labels (-l takes the labels in the files' order)
for m in B D E; do [ -f "reduced-$m-waves.h5" ] && wf+=("reduced-$m-waves.h5") && wl+=(-l "$m"); done
if [ ${#wf[@]} -gt 0 ]; then
  "$G" -q compare "${wf[@]}" "${wl[@]}" -c "$SCN/reduced-waves-compare.yaml" -o report/waves
  "$G" -q plot report/waves
fi
/usr/bin/python3 "$ROOT/scripts/make_reproduction.py" "$RUNS" "$ROOT/docs"
