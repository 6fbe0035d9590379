#!/usr/bin/env bash
# End-to-end tests of the `granflow` command line: exit codes (0 ok, 1 failure, 2 usage, 3 invalid input),
# messages that name the file and field, and the convert/info/validate round trip.
# Usage: test_cli.sh GRANFLOW_BINARY [PYTHON_WITH_H5PY]
set -u
G="$1"
PY="${2:-/usr/bin/python3}"
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
pass=0
fail=0

# expect CODE PATTERN -- command...: runs it, checks the exit code and that stdout+stderr match PATTERN.
expect() {
  local code="$1" pattern="$2"
  shift 3
  local out rc
  out=$("$@" 2>&1)
  rc=$?
  if [ "$rc" -eq "$code" ] && grep -Eq -- "$pattern" <<<"$out"; then
    pass=$((pass + 1))
  else
    fail=$((fail + 1))
    printf 'FAIL: %s\n  wanted exit %s and /%s/, got exit %s:\n%s\n' "$*" "$code" "$pattern" "$rc" "$out"
  fi
}

# A LAMMPS-style dump (hand-written; the validation tests use one LAMMPS wrote itself).
cat >"$T/dump.txt" <<'D'
ITEM: TIMESTEP
0
ITEM: NUMBER OF ATOMS
2
ITEM: BOX BOUNDS ff ff ff
0 10
0 5
0 5
ITEM: ATOMS id type x y z vx vy vz radius
1 1 1.5 0.5 2.5 0 0 -0.1 0.5
2 1 2.5 1.5 2.5 0 0 -0.1 0.5
ITEM: TIMESTEP
1000
ITEM: NUMBER OF ATOMS
2
ITEM: BOX BOUNDS ff ff ff
0 10
0 5
0 5
ITEM: ATOMS id type x y z vx vy vz radius
1 1 1.4 0.5 2.5 0 0 -0.1 0.5
2 1 2.4 1.5 2.5 0 0 -0.1 0.5
D
cat >"$T/tracks.csv" <<'D'
frame,particle,x,y,ep
0,1,40,100,0.05
0,2,80,120,0.05
1,1,40,101,0.05
1,2,80,121,0.05
D

expect 2 "subcommand" -- "$G"
expect 0 "info" -- "$G" --help
expect 0 "--json" -- "$G" info --help
expect 0 "invariant" -- "$G" validate --help
expect 0 "LAMMPS" -- "$G" convert --help
expect 0 "granflow 0\." -- "$G" --version
expect 2 "FILE is required" -- "$G" info
expect 2 "subcommand is required|frobnicate" -- "$G" frobnicate
expect 2 "--no-such-flag" -- "$G" info --no-such-flag x.h5

expect 0 "wrote .*sim.h5 \(2 frames, 4 rows\)" -- "$G" convert "$T/dump.txt" -o "$T/sim.h5" --dt 1e-4 --xdmf
expect 0 "sim.h5: valid" -- "$G" validate "$T/sim.h5"
expect 0 "frames +2" -- "$G" info "$T/sim.h5"
expect 0 "time +0 \.\. 0\.1 tau" -- "$G" info "$T/sim.h5"
expect 0 '"measured_axes": "xyz"' -- "$G" info --json "$T/sim.h5"
expect 0 '"sheet": null' -- "$G" info --json "$T/sim.h5"
expect 0 "dt_tau: 0.0001" -- "$G" info --json "$T/sim.h5"
expect 0 "wrote .*sim.xyz" -- "$G" convert "$T/sim.h5" -o "$T/sim.xyz"
expect 0 "Properties=id:I:1:pos:R:3:velo:R:3:radius:R:1 Time=0.1" -- cat "$T/sim.xyz"
expect 0 "sim.h5:/rows/position" -- cat "$T/sim.xdmf"

expect 0 "wrote .*exp.h5 \(2 frames, 4 rows\)" -- "$G" convert "$T/tracks.csv" -o "$T/exp.h5" \
  --px-per-d 20 --fps 60 --rho-fluid 1000 --rho-grain 2500 --sheet-position 1.41 --sheet-thickness 0.1
expect 0 "laser sheet +y = 1.41 d" -- "$G" info "$T/exp.h5"
expect 0 "time +0 \.\. 1\.2786" -- "$G" info "$T/exp.h5"
expect 0 "measured axes +x, z" -- "$G" info "$T/exp.h5"
expect 0 "exp.h5: valid" -- "$G" validate "$T/exp.h5"
expect 0 "unmeasured_axis=y sheet_position=1.41" -- sh -c "'$G' convert '$T/exp.h5' -o '$T/exp.xyz' && head -2 '$T/exp.xyz'"

# simulate: a tiny scene end to end; an unstable timestep is refused with the dt to use.
cat >"$T/drop.yaml" <<'D'
scene: drop
timestep: 1.0e-4
steps: 300
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
particles:
  list:
    - {id: 1, position: [0.52, 1, 1], velocity: [-1, 0, 0]}
    - {id: 2, position: [1.6, 1, 1]}
walls:
  - {axis: x, position: 0, side: above}
output: {every: 100, fields: [velocity, diameter]}
D
# The stepping time (rank 0's Engine::run steps) closes the line: bench/compare_lammps.sh reads it.
expect 0 "wrote .*drop.h5 \(4 frames\).*particle-steps/s; [0-9]+ neighbour rebuilds; stepping [0-9.]+ s$" -- \
  "$G" simulate "$T/drop.yaml" -o "$T/drop.h5"
expect 0 "drop.h5: valid" -- "$G" validate "$T/drop.h5"
# Global flags (-q, --version, --help) after the subcommand too: -q there leaves only the result line.
quiet_run() { out=$("$@" 2>&1) && ! grep -q "info:" <<<"$out" && echo "quiet: $out"; }
expect 0 "^quiet: wrote .*q.h5 \(4 frames\)" -- quiet_run "$G" simulate "$T/drop.yaml" -o "$T/q.h5" -q
expect 0 "^quiet: .*drop.h5: valid" -- quiet_run "$G" validate "$T/drop.h5" --quiet
expect 0 "granflow 0\." -- "$G" info --version
expect 0 "producer +granflow simulate" -- "$G" info "$T/drop.h5"
expect 0 "scene: drop" -- "$G" info --json "$T/drop.h5"
expect 3 "drop.yaml: timestep: 0.01 tau is unstable.*recommended 7.19e-05 tau" -- "$G" simulate "$T/drop.yaml" -o "$T/x.h5" --dt 0.01
sed 's/mu: 0.3/mu: -1/' "$T/drop.yaml" >"$T/bad.yaml"
expect 3 "bad.yaml: line 4, contact.mu: -1 \(allowed: >= 0\)" -- "$G" simulate "$T/bad.yaml" -o "$T/x.h5"
sed 's/velocity: \[-1, 0, 0\]/velocity: [-5000, 0, 0]/' "$T/drop.yaml" >"$T/fast.yaml"
# 5000 d/tau onto the floor: refused before the run by the impact criterion (a contact 17 d deep), exit 3.
expect 3 "fast.yaml: particles \(velocities\): particle id 1 moves at 5000 d/tau.*refused above 50 %" -- "$G" simulate "$T/fast.yaml" -o "$T/fast.h5"
test ! -e "$T/fast.h5" && test ! -e "$T/fast.h5.partial" && pass=$((pass + 1)) ||
  { fail=$((fail + 1)); echo "FAIL: a failed simulation left an output file"; }
# Hertz-Mindlin from material constants runs (the fast engine has the law); constants out of range: exit 3, no file.
sed 's/contact: {law: hooke, kn: 2.0e5, mu: 0.3}/contact: {law: hertz_material, youngs_modulus: 1.0e5, poisson_ratio: 0.3, restitution: 0.8, mu: 0.3}/' \
  "$T/drop.yaml" >"$T/hm.yaml"
expect 0 "wrote .*hm.h5 \(4 frames\)" -- "$G" simulate "$T/hm.yaml" -o "$T/hm.h5"
sed 's/poisson_ratio: 0.3/poisson_ratio: 0.7/' "$T/hm.yaml" >"$T/hm-bad.yaml"
expect 3 "hm-bad.yaml: .*contact.poisson_ratio: 0.7" -- "$G" simulate "$T/hm-bad.yaml" -o "$T/hm-bad.h5"
test ! -e "$T/hm-bad.h5" && test ! -e "$T/hm-bad.h5.partial" && pass=$((pass + 1)) ||
  { fail=$((fail + 1)); echo "FAIL: a refused scene left an output file"; }
# SIGTERM mid-run: a checkpoint, the .partial kept, exit 1 with the resume command; the resumed run's file equals
# an uninterrupted run's, dataset by dataset (h5diff, exact).
cat >"$T/long.yaml" <<'D'
scene: long
timestep: 1.0e-4
steps: 400000
contact: {law: hooke, kn: 2.0e5, mu: 0.3}
particles:
  lattice: {region: {x: [0, 12], y: [0, 6], z: [0, 6]}, spacing: 1.1, jitter: 0.03, velocity_rms: 0.3}
walls:
  - {axis: x, position: 0, side: above}
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 6, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 6, side: below}
output: {every: 20000, fields: [velocity, angular_velocity]}
D
# The run is shortened by --steps and checkpoints periodically: the printed resume command must carry both
# (pasted as printed, it ends at step 300000 with the uninterrupted run's 16 frames, not the scene's 400000).
"$G" -q simulate "$T/long.yaml" -o "$T/long-a.h5" --steps 300000 >/dev/null
"$G" simulate "$T/long.yaml" -o "$T/long-c.h5" --steps 300000 --checkpoint-every 100000 --progress 30 \
  >"$T/term.log" 2>&1 &
sim=$!
# Wait until the run has installed its signal handlers (it logs the scene line right after), not a fixed time:
# on a loaded machine start-up can take longer than a second.
for _ in $(seq 200); do grep -q "scene 'long'" "$T/term.log" 2>/dev/null && break; sleep 0.1; done
sleep 0.5
kill -TERM "$sim"
wait "$sim"
rc=$?
if [ "$rc" -eq 1 ] && grep -q "interrupted at step .*--resume" "$T/term.log" && test -e "$T/long-c.h5.checkpoint" &&
  test -e "$T/long-c.h5.partial" && test ! -e "$T/long-c.h5"; then pass=$((pass + 1)); else
  fail=$((fail + 1)); echo "FAIL: SIGTERM handling (exit $rc):"; cat "$T/term.log"; fi
cp "$T/long-c.h5.checkpoint" "$T/long-copy.checkpoint"
resume_cmd=$(grep -o "continue with: .*" "$T/term.log" | sed 's/^continue with: //')
expect 0 "^.*granflow simulate .*long.yaml -o .*long-c.h5 --steps 300000 --checkpoint-every 100000 --progress 30 --resume .*long-c.h5.checkpoint$" -- echo "$resume_cmd"
expect 0 "wrote .*long-c.h5 \(16 frames\)\. [0-9]+ steps \(resumed at step [1-9][0-9]*, to step 300000\)" -- eval "$resume_cmd"
expect 0 "" -- test ! -e "$T/long-c.h5.checkpoint"  # a complete run removes its checkpoint
for d in /frames/time /frames/row_offset /rows/id /rows/position /rows/velocity /rows/angular_velocity; do
  expect 0 "" -- h5diff -d 0 "$T/long-a.h5" "$T/long-c.h5" "$d"
done
sed 's/mu: 0.3/mu: 0.25/' "$T/long.yaml" >"$T/other.yaml"
expect 3 "long-copy.checkpoint: scene: the checkpoint was written by another scene" -- \
  "$G" simulate "$T/other.yaml" -o "$T/x.h5" --resume "$T/long-copy.checkpoint"
expect 2 "SCENE" -- "$G" simulate -o "$T/x.h5"
expect 0 "0.0001 +300 " -- "$G" simulate "$T/drop.yaml" --convergence 1e-4,5e-5,2.5e-5
expect 2 "--output" -- "$G" simulate "$T/drop.yaml"

# A full disk (here the file-size limit: ulimit -f in KiB, SIGXFSZ ignored so that writes fail with EFBIG):
# exit 1 with the error, never a crash (HDF5 1.10 used to segfault in its exit handler, exit 139), and nothing
# half-written left. With periodic checkpoints the .partial stays beside the checkpoint and the printed
# command, run once there is room, ends with the uninterrupted run's file.
sed -e 's/steps: 400000/steps: 40000/' -e 's/every: 20000/every: 1000/' "$T/long.yaml" >"$T/full.yaml"
"$G" -q simulate "$T/full.yaml" -o "$T/full-a.h5" >/dev/null
limited() { (trap '' XFSZ; ulimit -f "$1"; shift; "$@"); }  # limited KIB command...
expect 1 "granflow: error: .*full-b.h5.partial: .*File too large \(errno 27\)" -- limited 200 "$G" -q simulate "$T/full.yaml" -o "$T/full-b.h5"
expect 0 "" -- test ! -e "$T/full-b.h5" -a ! -e "$T/full-b.h5.partial"
limited 500 "$G" -q simulate "$T/full.yaml" -o "$T/full-c.h5" --checkpoint-every 5000 >"$T/full.log" 2>&1
rc=$?
expect 0 "" -- test "$rc" -eq 1 -a -e "$T/full-c.h5.partial" -a -e "$T/full-c.h5.checkpoint" -a ! -e "$T/full-c.h5"
expect 0 "checkpoint .*full-c.h5.checkpoint and .*full-c.h5.partial are kept.*continue with: .*--checkpoint-every 5000 --resume" -- cat "$T/full.log"
resume_cmd=$(grep -o "continue with: .*" "$T/full.log" | sed 's/^continue with: //')
# Checksums: a flipped bit in the kept .partial or in the checkpoint is refused by --resume (exit 3), and both
# files stay for another try. (Before checksums both resumed into another trajectory.)
flip() {  # flip FILE DATASET: one bit of the first chunk's stored bytes (h5py finds where they are)
  "$PY" - "$1" "$2" <<'PYFLIP'
import sys, h5py
path, name = sys.argv[1], sys.argv[2]
with h5py.File(path, "r") as f:
    d = f[name]
    at = (d.id.get_chunk_info(0).byte_offset if d.chunks else d.id.get_offset()) + 3
with open(path, "r+b") as fh:
    fh.seek(at)
    b = fh.read(1)
    fh.seek(at)
    fh.write(bytes([b[0] ^ 1]))
PYFLIP
}
for what in partial checkpoint; do
  cp "$T/full-c.h5.partial" "$T/dmg-$what.h5.partial"
  cp "$T/full-c.h5.checkpoint" "$T/dmg-$what.checkpoint"
done
flip "$T/dmg-partial.h5.partial" /rows/position
expect 3 "dmg-partial.h5.partial: /rows/position: checksum mismatch in /rows/position of .*the file is damaged" -- \
  "$G" -q simulate "$T/full.yaml" -o "$T/dmg-partial.h5" --checkpoint-every 5000 --resume "$T/dmg-partial.checkpoint"
flip "$T/dmg-checkpoint.checkpoint" /arrays/x
expect 3 "dmg-checkpoint.checkpoint: /arrays/x: checksum mismatch in /arrays/x of .*the file is damaged" -- \
  "$G" -q simulate "$T/full.yaml" -o "$T/dmg-checkpoint.h5" --checkpoint-every 5000 --resume "$T/dmg-checkpoint.checkpoint"
expect 0 "" -- test -e "$T/dmg-partial.h5.partial" -a -e "$T/dmg-checkpoint.h5.partial"
rm -f "$T"/dmg-*
expect 0 "wrote .*full-c.h5 \(41 frames\)\. [0-9]+ steps \(resumed at step [1-9][0-9]*, to step 40000\)" -- eval "$resume_cmd"
for d in /frames/time /rows/id /rows/position /rows/velocity /rows/angular_velocity; do
  expect 0 "" -- h5diff -d 0 "$T/full-a.h5" "$T/full-c.h5" "$d"
done
expect 1 "full.xyz: writing failed: File too large" -- limited 200 "$G" -q convert "$T/full-a.h5" -o "$T/full.xyz"
expect 0 "" -- test ! -e "$T/full.xyz" -a ! -e "$T/full.xyz.partial"
echo "window: [0, 4]" >"$T/window.yaml"
expect 1 "stats.h5.partial: .*File too large" -- limited 200 "$G" -q compare "$T/full-a.h5" -c "$T/window.yaml" -o "$T/full-stats"
expect 0 "" -- test ! -e "$T/full-stats"  # the folder it created goes too
# compare refuses what validate refuses: a particle index that lists row 1 for the particle of row 0.
cp "$T/full-a.h5" "$T/bad-index.h5"
"$PY" -c "import h5py,sys; f=h5py.File(sys.argv[1],'r+'); d=f['/particles/row']; d[0]=1" "$T/bad-index.h5"
expect 3 "bad-index.h5: /particles/row: row 1" -- "$G" validate "$T/bad-index.h5"
expect 3 "invalid input: .*bad-index.h5: /particles/row: row 1" -- "$G" -q compare "$T/bad-index.h5" -c "$T/window.yaml" -o "$T/bad-stats"
expect 3 "bad-index.h5: /particles/row: row 1" -- "$G" -q convert "$T/bad-index.h5" -o "$T/bad.xyz"
expect 0 "" -- test ! -e "$T/bad-stats" -a ! -e "$T/bad.xyz"
expect 1 "truth.h5.partial: .*File too large" -- limited 20 "$G" -q render "$T/full-a.h5" -o "$T/full-render" --interval-tau 0.1 --frames 30
expect 0 "" -- test ! -e "$T/full-render" -a ! -e "$T/full-render.partial"

# Outputs that would destroy an input or fail only after the work are refused before any work.
cp "$T/drop.yaml" "$T/keep.yaml"
expect 2 "--output: '.*keep.yaml': the extension must be .h5 or .hdf5" -- "$G" simulate "$T/keep.yaml" -o "$T/keep.yaml"
expect 0 "^scene: drop" -- head -1 "$T/keep.yaml"
expect 2 "--output: '.*out.txt': the extension must be .h5 or .hdf5" -- "$G" simulate "$T/keep.yaml" -o "$T/out.txt"
mkdir "$T/folder.h5"
expect 3 "folder.h5: --output: is an existing folder" -- "$G" simulate "$T/keep.yaml" -o "$T/folder.h5"
expect 3 "x.h5: --output: its folder .*no-such-folder does not exist" -- "$G" simulate "$T/keep.yaml" -o "$T/no-such-folder/x.h5"
expect 3 "keep.yaml: --checkpoint: is the same file as the input .*keep.yaml" -- "$G" simulate "$T/keep.yaml" -o "$T/k.h5" --checkpoint "$T/keep.yaml"
cp "$T/sim.h5" "$T/in.h5"
expect 3 "in.h5: --output: is the same file as the input .*in.h5" -- "$G" convert "$T/in.h5" -o "$T/./in.h5"
expect 3 "folder.h5: --output: is an existing folder" -- "$G" convert "$T/dump.txt" -o "$T/folder.h5" --dt 1e-4
expect 3 "in.h5: --out: is the same file as the input" -- "$G" compare "$T/in.h5" -o "$T/in.h5"
expect 3 "--out: its folder .*no-such-folder does not exist" -- "$G" compare "$T/in.h5" -o "$T/no-such-folder/stats"
expect 3 "in.h5: --out: is the same file as the input" -- "$G" render "$T/in.h5" -o "$T/in.h5" --interval-tau 0.1
expect 3 "--out: its folder .*no-such-folder does not exist" -- "$G" render "$T/in.h5" -o "$T/no-such-folder/r" --interval-tau 0.1
expect 3 "in.h5: --output: is the same file as the input" -- "$G" track "$T/in.h5" -c "$T/keep.yaml" -o "$T/in.h5"
expect 2 "--output: '.*t.csv': the extension must be .h5 or .hdf5" -- "$G" track "$T/in.h5" -c "$T/keep.yaml" -o "$T/t.csv"
expect 3 "in.h5: 0 frames|/frames/time" -- "$G" compare "$T/in.h5" -o "$T/new-stats"  # a failed compare ...
expect 0 "" -- test ! -e "$T/new-stats"                                              # ... leaves no folder
mkdir "$T/old-stats"
expect 3 "/frames/time" -- "$G" compare "$T/in.h5" -o "$T/old-stats"
expect 0 "" -- test -d "$T/old-stats"  # one that existed before stays
cmp -s "$T/sim.h5" "$T/in.h5" && pass=$((pass + 1)) || { fail=$((fail + 1)); echo "FAIL: an input was changed"; }

# Usage errors (exit 2) and invalid input (exit 3) name what is wrong.
cp "$T/sim.h5" "$T/unfinished.h5"
"$PY" -c "import h5py,sys; f=h5py.File(sys.argv[1],'r+'); f.attrs.modify('complete', f.attrs['complete']*0)" "$T/unfinished.h5"
expect 3 "unfinished.h5: attribute complete: 0: .*only \`granflow info --partial\` reads an unfinished one" -- "$G" validate "$T/unfinished.h5"
expect 0 "frames +2" -- "$G" info --partial "$T/unfinished.h5"
expect 2 "--sheet-position .*is required" -- "$G" convert "$T/tracks.csv" -o "$T/x.h5" --frames-per-tau 2 --sheet-thickness 0.2
expect 2 "extension must be .h5, .xdmf, .xyz or .csv" -- "$G" convert "$T/dump.txt" -o "$T/x.txt" --dt 1e-4
expect 3 "dump.txt: line [0-9]+: no ITEM: TIME.*--dt" -- "$G" convert "$T/dump.txt" -o "$T/x.h5"
expect 3 "missing.h5: \(file\): does not exist" -- "$G" info "$T/missing.h5"
expect 3 "not an HDF5 file" -- "$G" validate "$T/tracks.csv"
head -c 2000 "$T/sim.h5" >"$T/cut.h5"
expect 3 "cut.h5.*truncated" -- "$G" validate "$T/cut.h5"
test ! -e "$T/x.h5" && pass=$((pass + 1)) || { fail=$((fail + 1)); echo "FAIL: a failed convert left $T/x.h5"; }
ls "$T"/*.partial >/dev/null 2>&1 && { fail=$((fail + 1)); echo "FAIL: .partial files left behind"; } || pass=$((pass + 1))

# --- Issue 16, hostile scenes (scene loading and YAML): exit 3 naming the file, line and key, before any output.
cat >"$T/h-base.yaml" <<'D'
scene: h
timestep: 1.0e-4
steps: 100
contact:
  law: hooke
  kn: 2.0e5
  mu: 0.3
particles:
  list:
    - {id: 1, position: [0.6, 1, 1]}
output: {every: 50}
D
sed 's/  mu: 0.3/  mu: 0.3\n  mu: 5/' "$T/h-base.yaml" >"$T/h-dup.yaml"
expect 3 "h-dup.yaml: line 8, contact.mu: is given twice, on line 7 \('0.3'\) and on line 8 \('5'\)" -- \
  "$G" simulate "$T/h-dup.yaml" -o "$T/h.h5"
sed 's/^steps: 100/steps: 100\n[1, 2]: x/' "$T/h-base.yaml" >"$T/h-key.yaml"
expect 3 "h-key.yaml: line 4, \(top level\): has a key that is not a name" -- "$G" simulate "$T/h-key.yaml" -o "$T/h.h5"
sed 's/^steps: 100/duration: abc/' "$T/h-base.yaml" >"$T/h-type.yaml"
expect 3 "h-type.yaml: line 3, duration: 'abc' is not a number" -- "$G" simulate "$T/h-type.yaml" -o "$T/h.h5"
sed 's/^steps: 100/duration: 1e300/' "$T/h-base.yaml" >"$T/h-long.yaml"
expect 3 "h-long.yaml: line 3, duration: 1e\+300 tau .* is 1e\+304 steps .*at most 1e\+12" -- \
  "$G" simulate "$T/h-long.yaml" -o "$T/h.h5"
sed '/^  list:/,/position/c\  list: []' "$T/h-base.yaml" >"$T/h-empty.yaml"
expect 3 "h-empty.yaml: particles.list: holds no particle, and there is no pour" -- \
  "$G" simulate "$T/h-empty.yaml" -o "$T/h.h5"
sed 's/position: \[0.6, 1, 1\]/position: [.nan, 1, 1]/' "$T/h-base.yaml" >"$T/h-nan.yaml"
expect 3 "h-nan.yaml: line 10, particles.list\[0\].position: '\[.nan, 1, 1\]' is not finite" -- \
  "$G" simulate "$T/h-nan.yaml" -o "$T/h.h5"
sed '/^particles:/,/position/c\particles: {lattice: {region: {x: [0, 1e6], y: [0, 1e6], z: [0, 1e6]}, spacing: 1}}' \
  "$T/h-base.yaml" >"$T/h-huge.yaml"
# (memory capped: before the fix this allocated until bad_alloc)
expect 3 "h-huge.yaml: line 8, particles.lattice.region: fills the lattice with 1e\+18 particles, which would need" -- \
  bash -c 'ulimit -v 4000000; exec "$0" "$@"' "$G" simulate "$T/h-huge.yaml" -o "$T/h.h5"
test ! -e "$T/h.h5" && pass=$((pass + 1)) || { fail=$((fail + 1)); echo "FAIL: a refused scene left $T/h.h5"; }
# --- end of issue 16 hostile scenes

# --- Issue 17, CSV export: `convert tracked.h5 -o tracks.csv` writes trackpy's columns in px from the
# calibration the file records; the command it prints reads the CSV back to the same trajectories.
expect 0 "wrote .*exp.csv \(2 frames, 4 rows; columns frame,particle,x,y,ep; 20 px per d\)" -- \
  "$G" convert "$T/exp.h5" -o "$T/exp.csv"
# (ep: 0.05 px imported as the float 0.0025 d, times 20 px per d, printed as a float)
printf 'frame,particle,x,y,ep\n0,1,40,100,0.049999997\n0,2,80,120,0.049999997\n1,1,40,101,0.049999997\n1,2,80,121,0.049999997\n' \
  >"$T/exp-want.csv"
expect 0 "^$" -- diff "$T/exp-want.csv" "$T/exp.csv"
back=$("$G" -q convert "$T/exp.h5" -o "$T/exp.csv" | sed -n 's/^read it back with: granflow //p')
# shellcheck disable=SC2086 # the printed options, word by word
expect 0 "wrote .*back.h5 \(2 frames, 4 rows\)" -- "$G" ${back/OUT.h5/$T/back.h5}
expect 0 "back.csv" -- "$G" -q convert "$T/back.h5" -o "$T/back.csv"
expect 0 "^$" -- diff "$T/exp.csv" "$T/back.csv"
expect 0 "^$" -- sh -c "'$G' -q convert '$T/exp.h5' -o '$T/e17.xyz' >/dev/null && '$G' -q convert '$T/back.h5' \
  -o '$T/b17.xyz' >/dev/null && diff '$T/e17.xyz' '$T/b17.xyz'"
# Every calibration term at a value of its own (origin, directions, time origin, xy plane) comes back too.
expect 0 "wrote .*odd17.h5" -- "$G" convert "$T/tracks.csv" -o "$T/odd17.h5" --px-per-d 17.3 --frames-per-tau 3 \
  --time-origin 2.5 --sheet-plane xy --sheet-position -1.5 --origin-px 10.5 -20 --origin-d 5 6.25 --rows-upward \
  --columns-reversed
back=$("$G" -q convert "$T/odd17.h5" -o "$T/odd17.csv" | sed -n 's/^read it back with: granflow //p')
expect 0 "--time-origin 2.5" -- echo "$back"
# shellcheck disable=SC2086
expect 0 "wrote .*odd17-back.h5 \(2 frames, 4 rows\)" -- "$G" ${back/OUT.h5/$T/odd17-back.h5}
expect 0 "^$" -- sh -c "'$G' -q convert '$T/odd17.h5' -o '$T/o17.xyz' >/dev/null && '$G' -q convert \
  '$T/odd17-back.h5' -o '$T/ob17.xyz' >/dev/null && diff '$T/o17.xyz' '$T/ob17.xyz'"
expect 0 "Time=2.5 frame=0 " -- cat "$T/ob17.xyz"
# (the pixel row 100 comes back as 100.00000000000001 after px -> d -> px at 17.3 px per d)
expect 0 "^0,1,(40|39\.9999999999999[0-9]*|40\.0000000000000[0-9]*),(100|99\.9999999999999[0-9]*|100\.0000000000000[0-9]*),0\.049999997$" -- \
  sed -n 2p "$T/odd17.csv"
# Refusals: a simulation has no camera; calibration options would disagree with the file's; bad outputs.
expect 3 "sim.h5: measured_axes: x,y,z .*no image plane to express in pixels; export it to .xyz or .xdmf" -- \
  "$G" convert "$T/sim.h5" -o "$T/sim.csv"
expect 2 "--px-per-d: a .h5 -> .csv export takes the calibration the file records" -- \
  "$G" convert "$T/exp.h5" -o "$T/x17.csv" --px-per-d 10
expect 3 "x17.csv: --output: its folder .*nowhere does not exist" -- "$G" convert "$T/exp.h5" -o "$T/nowhere/x17.csv"
ln -s exp.h5 "$T/link17.csv"
expect 3 "link17.csv: --output: is the same file as the input .*exp.h5" -- "$G" convert "$T/exp.h5" -o "$T/link17.csv"
expect 0 "" -- "$G" -q validate "$T/exp.h5"  # untouched
# A full disk: exit 1 naming the file, neither the CSV nor its .partial left.
awk 'BEGIN { print "frame,particle,x,y"; for (f = 0; f < 200; f++) for (p = 0; p < 100; p++)
  printf "%d,%d,%.4f,%.4f\n", f, p, 10 + 5 * p + 0.01 * f, 300 - 0.37 * f }' >"$T/big17.csv"
"$G" -q convert "$T/big17.csv" -o "$T/big17.h5" --frames-per-tau 10 --sheet-position 1 >/dev/null
expect 1 "big17-out.csv: writing failed: File too large" -- limited 200 "$G" -q convert "$T/big17.h5" -o "$T/big17-out.csv"
expect 0 "" -- test ! -e "$T/big17-out.csv" -a ! -e "$T/big17-out.csv.partial"
expect 2 "LAMMPS dumps and CSV convert to a .h5 file first" -- "$G" convert "$T/exp.csv" -o "$T/x17.csv"
test ! -e "$T/sim.csv" && test ! -e "$T/sim.csv.partial" && test ! -e "$T/x17.csv" && pass=$((pass + 1)) ||
  { fail=$((fail + 1)); echo "FAIL: a refused CSV export left a file"; }
# Siblings: an option that does not apply to a conversion is refused (exit 2), not silently ignored.
expect 2 "--dt: applies to LAMMPS dumps only \(this is a .csv -> .h5 conversion\)" -- \
  "$G" convert "$T/tracks.csv" -o "$T/x17.h5" --frames-per-tau 1 --sheet-position 1 --dt 1
expect 2 "--px-per-d: applies to a tracked CSV input only \(this is a LAMMPS dump -> .h5 conversion\)" -- \
  "$G" convert "$T/dump.txt" -o "$T/x17.h5" --dt 1e-4 --px-per-d 10
expect 2 "--stride: applies to an extended XYZ output only \(this is a .h5 -> .xdmf conversion\)" -- \
  "$G" convert "$T/exp.h5" -o "$T/x17.xdmf" --stride 2
expect 2 "--xdmf: writes the sidecar of a .h5 output \(this is a .h5 -> .xyz conversion\)" -- \
  "$G" convert "$T/exp.h5" -o "$T/x17.xyz" --xdmf
expect 2 "--d-metres: sets the units of a LAMMPS or CSV import \(this is a .h5 -> .csv conversion\)" -- \
  "$G" convert "$T/exp.h5" -o "$T/x17.csv" --d-metres 0.002
test ! -e "$T/x17.h5" && test ! -e "$T/x17.xdmf" && test ! -e "$T/x17.xyz" && pass=$((pass + 1)) ||
  { fail=$((fail + 1)); echo "FAIL: a refused option left an output"; }
# pandas, when the test's Python has it (no dependency added): read_csv sees trackpy's columns and values.
if "$PY" -c "import pandas" 2>/dev/null; then
  expect 0 "^\['frame', 'particle', 'x', 'y', 'ep'\] 4 121.0$" -- "$PY" -c "import pandas as p; \
t = p.read_csv('$T/exp.csv'); print(list(t.columns), len(t), float(t.y.max()))"
fi
# Image-plane files (no laser sheet) in other units read back too: a microscope's colloids in um and s, and
# plain px and frame numbers. The import takes the camera's units (--unit, --px-per-unit, --time-unit,
# --frame-interval or --fps, --origin); a sheet only when a sheet option is given. (It read d and tau with a
# sheet only: such an export printed no way back.)
expect 0 "wrote .*col17.h5 \(2 frames, 4 rows\)" -- "$G" convert "$T/tracks.csv" -o "$T/col17.h5" --unit um \
  --px-per-unit 2.85 --time-unit s --fps 30 --origin-px 10 20 --origin 1.5 -2
expect 0 "units +length um = 1e-06 m, time s = 1 s" -- "$G" info "$T/col17.h5"
expect 0 "laser sheet +none: an image-plane file" -- "$G" info "$T/col17.h5"
expect 0 "measured axes +x, y$" -- "$G" info "$T/col17.h5"
expect 0 "time +0 \.\. 0\.0333333 s" -- "$G" info "$T/col17.h5"
back=$("$G" -q convert "$T/col17.h5" -o "$T/col17.csv" | sed -n 's/^read it back with: granflow //p')
expect 0 "--unit um --px-per-unit 2.85 --origin-px 10 20 --origin 1.5 -2 --time-unit s --frame-interval 0.0333" -- echo "$back"
# shellcheck disable=SC2086
expect 0 "wrote .*col17-back.h5 \(2 frames, 4 rows\)" -- "$G" ${back/OUT.h5/$T/col17-back.h5}
expect 0 "^$" -- sh -c "'$G' -q convert '$T/col17-back.h5' -o '$T/col17-back.csv' >/dev/null && diff '$T/col17.csv' '$T/col17-back.csv'"
expect 0 "^$" -- sh -c "'$G' -q convert '$T/col17.h5' -o '$T/c17.xyz' >/dev/null && '$G' -q convert \
  '$T/col17-back.h5' -o '$T/cb17.xyz' >/dev/null && diff '$T/c17.xyz' '$T/cb17.xyz'"
expect 0 "^$" -- sh -c "'$G' info '$T/col17.h5' | grep -E '^(units|measured|laser|time|frames|rows|fields) ' >'$T/ci17.txt' && \
  '$G' info '$T/col17-back.h5' | grep -E '^(units|measured|laser|time|frames|rows|fields) ' | diff '$T/ci17.txt' -"
expect 0 "wrote .*px17.h5" -- "$G" convert "$T/tracks.csv" -o "$T/px17.h5" --unit px --time-unit frame
expect 0 "units +length px \(size unknown\), time frame" -- "$G" info "$T/px17.h5"
back=$("$G" -q convert "$T/px17.h5" -o "$T/px17.csv" | sed -n 's/^read it back with: granflow //p')
# shellcheck disable=SC2086
expect 0 "wrote .*px17-back.h5" -- "$G" ${back/OUT.h5/$T/px17-back.h5}
expect 0 "^$" -- sh -c "'$G' -q convert '$T/px17-back.h5' -o '$T/px17-back.csv' >/dev/null && diff '$T/px17.csv' '$T/px17-back.csv' && diff '$T/tracks.csv' '$T/px17.csv'"
# A frame rate in tau needs tau's size: --tau-seconds is enough (it wanted --rho-grain as well).
expect 0 "wrote .*fps17.h5" -- "$G" convert "$T/tracks.csv" -o "$T/fps17.h5" --fps 60 --tau-seconds 0.0129 \
  --sheet-position 1
expect 0 "time +0 \.\. 1\.29199" -- "$G" info "$T/fps17.h5"
# Options that contradict the units are refused naming them.
expect 2 "--time-unit \(s, ms or frame with --unit um\) is required" -- "$G" convert "$T/tracks.csv" -o "$T/x17.h5" \
  --unit um --px-per-unit 2.85 --fps 30
expect 2 "--px-per-d: is pixels per particle diameter, but --unit is um; give --px-per-unit" -- "$G" convert \
  "$T/tracks.csv" -o "$T/x17.h5" --unit um --px-per-d 2.85 --time-unit s --fps 30
expect 2 "--px-per-unit \(pixels per mm\) is required" -- "$G" convert "$T/tracks.csv" -o "$T/x17.h5" --unit mm \
  --time-unit s --fps 30
expect 2 "--time-unit: tau with --unit um" -- "$G" convert "$T/tracks.csv" -o "$T/x17.h5" --unit um \
  --px-per-unit 2.85 --time-unit tau --frames-per-tau 3
expect 2 "--frames-per-tau: applies to time unit tau = sqrt\(d / g_eff\) only, but --time-unit is s" -- "$G" convert \
  "$T/tracks.csv" -o "$T/x17.h5" --unit um --px-per-unit 2.85 --time-unit s --frames-per-tau 3
expect 2 "--d-metres: is the particle diameter of unit d, but --unit is um" -- "$G" convert "$T/tracks.csv" \
  -o "$T/x17.h5" --unit um --px-per-unit 2.85 --time-unit s --fps 30 --d-metres 1e-6
expect 2 "--origin-d: is in particle diameters, but --unit is um; give --origin" -- "$G" convert "$T/tracks.csv" \
  -o "$T/x17.h5" --unit um --px-per-unit 2.85 --time-unit s --fps 30 --origin-d 1 1
expect 2 "--frames-per-tau/--frame-interval/--fps: give one of them" -- "$G" convert "$T/tracks.csv" -o "$T/x17.h5" \
  --unit um --px-per-unit 2.85 --time-unit s --fps 30 --frame-interval 0.1
expect 2 "--fps: is given with --time-unit frame" -- "$G" convert "$T/tracks.csv" -o "$T/x17.h5" --unit px \
  --time-unit frame --fps 30
expect 0 "" -- test ! -e "$T/x17.h5"
# --- end of issue 17 CSV export

echo "cli: $pass passed, $fail failed"
[ "$fail" -eq 0 ]
