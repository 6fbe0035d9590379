#!/usr/bin/env bash
# How the headline numbers change with the timestep (issue 7, "error against run time"): a scene rerun with only
# dt changed (the snapshot interval kept in tau), for DURATION tau from the same initial state, each run analysed
# by `granflow compare` over the window [T0, T1] with the given configuration. Writes OUT/dt_study.md: per dt the
# wall-clock time, layer positions, layer velocities and D with their 1 sigma errors, and each number's change
# from the smallest dt in units of the combined error. Runs at different dt are different (chaotic) realisations
# of the same flow, so a change within ~2 sigma is statistics, not a timestep error.
# Usage: bench/error_vs_dt.sh GRANFLOW SCENE.yaml COMPARE.yaml DURATION T0 T1 OUT [DTS]
#   run from the directory the scene's `particles.from` is relative to; DTS default "2e-4 1e-4 5e-5".
#   A run whose OUT/run-dt<dt>.h5 exists is not repeated (its wall-clock seconds may be put in OUT/run-dt<dt>.time);
#   an interrupted one resumes from its checkpoint (the time then counts only the last part).
# scripts/reproduction.sh calls it on the reduced model B (25 tau from the settled packing, window 10-25 tau).
set -euo pipefail
G=$(realpath "$1")
SCENE=$(realpath "$2")
CFG=$(realpath "$3")
DURATION=$4 T0=$5 T1=$6
OUT=$7
DTS=${8:-"2e-4 1e-4 5e-5"}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$OUT"
OUT=$(realpath "$OUT")
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
base_dt=$(sed -nE 's/^timestep: *([0-9.eE+-]+).*/\1/p' "$SCENE")
base_every=$(sed -nE 's/^  every: *([0-9]+).*/\1/p' "$SCENE")
[ -n "$base_dt" ] && [ -n "$base_every" ] || { echo "error_vs_dt: $SCENE: no 'timestep:' or 'output.every:'" >&2; exit 2; }
for dt in $DTS; do
  [ -f "$OUT/run-dt$dt.h5" ] && continue
  every=$(python3 -c "print(max(1, round($base_every * $base_dt / $dt)))")
  sed -E -e "s/^timestep: .*/timestep: $dt/" -e "s/^duration: .*/duration: $DURATION/" \
    -e "s/^  every: *[0-9]+(.*)/  every: $every/" "$SCENE" >"$OUT/scene-dt$dt.yaml"
  resume=()  # an interrupted run resumes from its checkpoint (written every 4 min)
  [ -f "$OUT/run-dt$dt.h5.checkpoint" ] && resume=(--resume "$OUT/run-dt$dt.h5.checkpoint")
  t0=$(date +%s.%N)
  mpirun -n 2 --oversubscribe "$G" -q simulate "$OUT/scene-dt$dt.yaml" -o "$OUT/run-dt$dt.h5" \
    --checkpoint-minutes 4 "${resume[@]}" >>"$OUT/run-dt$dt.log" 2>&1
  python3 -c "print($(date +%s.%N) - $t0)" >"$OUT/run-dt$dt.time"
  if [ ${#resume[@]} -gt 0 ]; then touch "$OUT/run-dt$dt.resumed"; else rm -f "$OUT/run-dt$dt.resumed"; fi
done
files=() labels=()
for dt in $(tr ' ' '\n' <<<"$DTS" | sort -g); do files+=("$OUT/run-dt$dt.h5") labels+=(-l "dt$dt"); done
sed -E "s/^window: .*/window: [$T0, $T1]/" "$CFG" >"$OUT/compare.yaml"
"$G" -q compare "${files[@]}" "${labels[@]}" -c "$OUT/compare.yaml" -o "$OUT/compare" >/dev/null
/usr/bin/python3 - "$OUT" "$ROOT" "$SCENE" "$DURATION" "$T0" "$T1" <<'PY'
import math, os, sys
out, root, scene, duration, t0, t1 = sys.argv[1:]
sys.path.insert(0, os.path.join(root, "compare", "plots"))
import granflow_plot as gp
meta, tables = gp.load(os.path.join(out, "compare", "stats.h5"))
inp = {}
for k, label in enumerate(meta["labels"]):
    p = f"inputs/{label}/"
    inp[label] = gp.Input(label, k, {q[len(p):]: t for q, t in tables.items() if q.startswith(p)}, "")
quantities = [("y_1 (d)", lambda x: gp.position_cell(x, 1)), ("y_2 (d)", lambda x: gp.position_cell(x, 2)),
              ("v_2 (d/τ)", lambda x: gp.layer_cell(x, "vx", 2)), ("v_4 (d/τ)", lambda x: gp.layer_cell(x, "vx", 4)),
              ("v_1/v_4", lambda x: gp.ratio_cell(x, 1)),
              ("D_x layer 2 (d²/τ)", lambda x: gp.layer_cell(x, "Dx", 2)),
              ("D_z layer 2 (d²/τ)", lambda x: gp.layer_cell(x, "Dz", 2))]
ref = inp[meta["labels"][0]]
L = ["### Change with the timestep (`bench/error_vs_dt.sh`)", "",
     f"`{os.path.basename(scene)}` run for {duration} τ from the same initial state at each dt (snapshots kept "
     f"0.5 τ apart), statistics over {t0}–{t1} τ; in brackets each number's change from the smallest dt in "
     "units of the combined 1σ error. Wall-clock: 2 ranks, this VM; the cost is proportional to the steps (runs "
     "that shared the cores with other work took longer than that).", "",
     "| dt (τ) | wall-clock | " + " | ".join(q for q, _ in quantities) + " |",
     "|---|---|" + "---|" * len(quantities)]
for label in meta["labels"]:
    x = inp[label]
    dt = label[2:]
    cells = []
    for _, fn in quantities:
        c, r = fn(x), fn(ref)
        s = ""
        if x is not ref and c is not None and r is not None and c.value is not None and r.value is not None \
                and c.error and r.error and math.isfinite(c.error) and math.isfinite(r.error):
            s = f" [{(c.value - r.value) / math.hypot(c.error, r.error):+.1f}σ]"
        cells.append(("—" if c is None else str(c)) + s)
    tf = os.path.join(out, f"run-dt{dt}.time")
    wall = f"{float(open(tf).read()) / 60:.1f} min" if os.path.exists(tf) else "—"
    if os.path.exists(os.path.join(out, f"run-dt{dt}.resumed")):
        wall = f"resumed, last part {wall}"
    steps = round(float(duration) / float(dt))
    L.append(f"| {dt} | {wall} ({steps} steps) | " + " | ".join(cells) + " |")
L.append("")
with open(os.path.join(out, "dt_study.md"), "w") as f:
    f.write("\n".join(L) + "\n")
print("\n".join(L))
PY
