#!/usr/bin/env bash
# Tracking accuracy and speed against the virtual laser sheet's ground truth (bench/README.md "Tracking").
#   bash bench/tracking_bench.sh [GRANFLOW] [FRAMES]
# 1. Simulates the dense flowing packing once (bench/tracking/flow-silo.yaml: ~10,000 spheres, 14 tau, ~3 min
#    on one core; cached in build/bench-tracking/flow-silo.h5, resumed from its checkpoint if interrupted).
# 2. Runs build/bench/bench_tracking on it (FRAMES images per noise level, default 100; ~5 min) and writes
#    build/bench-tracking/work/tracking-bench.md.
set -euo pipefail
cd "$(dirname "$0")/.."
G=${1:-build/cli/granflow}
FRAMES=${2:-100}
W=build/bench-tracking
mkdir -p "$W"
SIM="$W/flow-silo.h5"
if [ ! -f "$SIM" ]; then
  if [ -f "$SIM.checkpoint" ]; then
    "$G" simulate bench/tracking/flow-silo.yaml -o "$SIM" --checkpoint-every 20000 --resume "$SIM.checkpoint"
  else
    "$G" simulate bench/tracking/flow-silo.yaml -o "$SIM" --checkpoint-every 20000
  fi
fi
build/bench/bench_tracking "$SIM" "$W/work" "$FRAMES"
echo "tracking_bench: report in $W/work/tracking-bench.md"
