#!/usr/bin/env bash
# `granflow simulate` under mpirun on 2 ranks, end to end: the same output as 1 rank (pouring, rough wall,
# orifice, removal); SIGTERM writes a checkpoint that resumes bit for bit on 2 ranks and correctly on 1; a
# SIGKILLed run leaves a valid .partial file and resumes from its last periodic checkpoint to the same file as
# an uninterrupted run; a failure on one rank ends the job with one message and keeps the last checkpoint.
# Usage: test_cli_mpi.sh GRANFLOW MPIEXEC PYTHON
set -u
# shellcheck source=cli_common.sh
source "$(dirname "$0")/cli_common.sh" "$@"
mpi2() { "$MPI" -n 2 --oversubscribe "$G" "$@"; }

# 1 rank and 2 ranks: the same frames, ids and flags; positions and velocities to round-off.
"$G" -q simulate "$SCENE" -o "$T/one.h5" >/dev/null
check "2-rank run completes" mpi2 -q simulate "$SCENE" -o "$T/two.h5"
check "2-rank file is valid" "$G" validate "$T/two.h5"
check "1 rank and 2 ranks agree to round-off" "$PY" "$CMP" "$T/one.h5" "$T/two.h5" 1e-9
check "2 ranks, decomposed along y, agree with 1 rank" mpi2 -q simulate "$SCENE" -o "$T/two-y.h5" --grid 1,2,1
check "  (compared)" "$PY" "$CMP" "$T/one.h5" "$T/two-y.h5" 1e-9

# A longer run: straight, and interrupted by SIGTERM (mpirun forwards it to the ranks).
LONG=(simulate "$SCENE" --steps 300000)
mpi2 -q "${LONG[@]}" -o "$T/straight.h5" >/dev/null
"$MPI" -n 2 --oversubscribe "$G" "${LONG[@]}" -o "$T/term.h5" >"$T/term.log" 2>&1 &
sim=$!  # mpiexec itself: it forwards SIGTERM to the ranks
for _ in $(seq 1 600); do test -e "$T/term.h5.partial" && break; sleep 0.1; done
sleep 0.5
kill -TERM "$sim"
wait "$sim"
rc=$?
if [ "$rc" -ne 0 ] && grep -q "interrupted at step .*--resume" "$T/term.log" && test -e "$T/term.h5.checkpoint" &&
  test -e "$T/term.h5.partial" && test ! -e "$T/term.h5"; then pass=$((pass + 1)); else
  fail=$((fail + 1)); echo "FAIL: SIGTERM on 2 ranks (exit $rc):"; cat "$T/term.log"; fi
cp "$T/term.h5.checkpoint" "$T/term-copy.checkpoint"
cp "$T/term.h5.partial" "$T/term-copy.h5.partial"
# The printed command continues the run exactly: on 2 ranks (mpirun -n 2) and to step 300000 (--steps), not
# to the scene's own length. Pasted as printed (with this machine's launcher and --oversubscribe):
check "the printed resume command" grep -q \
  "continue with: mpirun -n 2 $G simulate $SCENE -o $T/term.h5 --steps 300000 --resume $T/term.h5.checkpoint$" \
  "$T/term.log"
resume_cmd=$(grep -o "continue with: .*" "$T/term.log" | sed -e 's/^continue with: //' \
  -e "s|^mpirun -n 2 |$MPI -n 2 --oversubscribe |")
eval "$resume_cmd" >"$T/resume.log" 2>&1
check "resume on 2 ranks with the printed command, to step 300000" grep -Eq \
  "wrote .*term.h5 \([0-9]+ frames\)\. [0-9]+ steps \(resumed at step [1-9][0-9]*, to step 300000\)" "$T/resume.log"
check "resumed on 2 ranks = straight, bit for bit" "$PY" "$CMP" "$T/straight.h5" "$T/term.h5" 0
check "the complete run removed its checkpoint" test ! -e "$T/term.h5.checkpoint"
# The same checkpoint on 1 rank: the same physics; the trajectory departs only by round-off growth, so
# compare the number of particles and frames (the comparison of statistics is tests/mpi engine tests').
check "resume a 2-rank checkpoint on 1 rank" "$G" -q "${LONG[@]}" -o "$T/term-copy.h5" --resume "$T/term-copy.checkpoint"
check "  its file is valid" "$G" validate "$T/term-copy.h5"
frames_of() { "$G" info --json "$1" | "$PY" -c 'import json,sys; d=json.load(sys.stdin); print(d["frames"], d["particles"])'; }
check "  same frames and particles as the 2-rank run" test "$(frames_of "$T/term-copy.h5")" = "$(frames_of "$T/straight.h5")"

# SIGKILL: the ranks die without a word. The .partial file stays readable with its committed frames, and the
# run resumes from its last periodic checkpoint to the uninterrupted run's file.
"$MPI" -n 2 --oversubscribe "$G" -q "${LONG[@]}" -o "$T/kill.h5" --checkpoint-every 20000 >/dev/null 2>&1 &
sim=$!
for _ in $(seq 1 600); do test -e "$T/kill.h5.checkpoint" && break; sleep 0.1; done
sleep 0.3
pkill -KILL -f "^$G -q simulate .* -o $T/kill.h5" || true  # the ranks, not mpiexec
wait "$sim" 2>/dev/null
check "a checkpoint exists after SIGKILL" test -e "$T/kill.h5.checkpoint"
check "no final file after SIGKILL" test ! -e "$T/kill.h5"
check "the .partial file stays readable" "$G" info --partial "$T/kill.h5.partial"
check "resume after SIGKILL" mpi2 -q "${LONG[@]}" -o "$T/kill.h5" --checkpoint-every 20000 --resume "$T/kill.h5.checkpoint"
check "resumed after SIGKILL = straight, bit for bit" "$PY" "$CMP" "$T/straight.h5" "$T/kill.h5" 0

# A failure on one rank: the particles poured on top (rank 1's slab) are given a speed that crosses the skin
# (by a restriction region over the pour region; a pour velocity that fast is refused before the run).
{ cat "$SCENE"; echo 'restriction: {region: {x: [9, 12], y: [0, 6], z: [0, 8]}, velocity: [-9000, 0, 0]}'; } >"$T/fast.yaml"
mpi2 simulate "$T/fast.yaml" -o "$T/fast.h5" --checkpoint-every 500 >"$T/fast.log" 2>&1
rc=$?
if [ "$rc" -eq 1 ] && [ "$(grep -c "rank 1 of 2: step .* moved .* half the neighbour skin" "$T/fast.log")" -eq 1 ] &&
  test ! -e "$T/fast.h5" && test -e "$T/fast.h5.checkpoint" && test ! -e "$T/fast.h5.checkpoint.partial"; then
  pass=$((pass + 1)); else
  fail=$((fail + 1)); echo "FAIL: failure on one rank (exit $rc):"; cat "$T/fast.log"; fi

finish
