#!/usr/bin/env bash
# "5 walls vs none" (issue 18): instructions per particle-step of one dense packing stepped with its 5 walls,
# with the walls just out of reach and with none (bench/bench_walls.cpp), counted by callgrind over the
# measured steps only (load-independent), then bench_walls' own timings (median of REPEATS alternating runs,
# load-dependent) and bytes per particle.
# Usage: bench/walls_vs_none.sh [BUILD_DIR]   (default build)
# Environment: N (particles, 4096), STEPS (measured steps, 200), REBUILD_EVERY (50), REPEATS (timed runs, 7),
# TIMED_N (particles of the timed runs, 16384), SCENES ("walls far none"; also "full": the 5 walls with the
# full neighbour list; ratios are to the last one).
set -euo pipefail
BUILD="${1:-build}"
BIN="$BUILD/bench/bench_walls"
N="${N:-4096}"
STEPS="${STEPS:-200}"
REBUILD_EVERY="${REBUILD_EVERY:-50}"
REPEATS="${REPEATS:-7}"
TIMED_N="${TIMED_N:-16384}"
SCENES="${SCENES:-walls far none}"
if [ ! -x "$BIN" ]; then
  echo "walls_vs_none.sh: $BIN not found: build it first (cmake --build $BUILD --target bench_walls)" >&2
  exit 2
fi
if ! command -v valgrind >/dev/null; then
  echo "walls_vs_none.sh: valgrind not found (Debian package valgrind)" >&2
  exit 2
fi
DIR=$(mktemp -d)
trap 'rm -rf "$DIR"' EXIT
echo "# instructions (callgrind Ir) per particle-step over the measured steps: $N particles, $STEPS steps," \
  "a rebuild every $REBUILD_EVERY"
for scene in $SCENES; do
  valgrind --tool=callgrind --collect-atstart=no "--toggle-collect=*measured_steps*" \
    --callgrind-out-file="$DIR/$scene.out" "$BIN" "$N" "$STEPS" "$scene" 1 "$REBUILD_EVERY" \
    >"$DIR/$scene.txt" 2>"$DIR/$scene.log"
done
python3 - "$DIR" "$N" "$STEPS" $SCENES <<'PY'
import sys
d, n, steps, scenes = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
last = scenes[-1]
ir, info = {}, {}
for s in scenes:
    ir[s] = next(int(l.split()[1]) for l in open(f"{d}/{s}.out") if l.startswith("totals:")) / (n * steps)
    row = next(l.split() for l in open(f"{d}/{s}.txt") if l.startswith("scene "))
    info[s] = (float(row[3]), int(row[4]))
print(f"{'scene':6} {'Ir/particle-step':>17} {'ratio to ' + last:>14} {'bytes/particle':>15} {'contacts':>9}")
for s in scenes:
    print(f"{s:6} {ir[s]:17.1f} {ir[s] / ir[last]:14.4f} {info[s][0]:15.1f} {info[s][1]:9d}")
PY
echo "# timings (load $(cut -d' ' -f1-3 /proc/loadavg)):"
"$BIN" "$TIMED_N" "$STEPS" "$(echo $SCENES | tr ' ' ',')" "$REPEATS" "$REBUILD_EVERY"
