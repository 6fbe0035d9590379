#!/usr/bin/env bash
# Every scene of scenes/paper/ parses and runs: each model's pour stage for 0.3 tau (its first batches of
# particles), then its drainage stage from that file for 200 steps (frozen rough wall, slit orifice, removal;
# the restricted-outflow run too), and the reduced models' two stages (and B's restricted drainage, the waves
# runs and the turned packing). Not a physics test: the full runs take days (scenes/paper/README.md).
# Usage: test_paper_scenes.sh GRANFLOW_BINARY
set -u
G="$1"
HERE=$(cd "$(dirname "$0")" && pwd)
S="$HERE/../../scenes/paper"
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
cd "$T" || exit 1
# shellcheck source=assert.sh
source "$HERE/assert.sh"
for m in A B C D E F; do
  dt=$(sed -n 's/^timestep: *//p' "$S/paper-$m-pour.yaml")
  steps=$(awk -v dt="$dt" 'BEGIN { printf "%d", 0.3 / dt + 0.5 }')
  # 0.3 tau of pouring at 201 per tau in batches every 0.1 tau: the batches at 0.1, 0.2 and 0.3 tau, 60 spheres.
  expect 0 "wrote paper-$m-pour.h5 .* of 60 particles" -- "$G" simulate "$S/paper-$m-pour.yaml" --steps "$steps" -o "paper-$m-pour.h5"
  # The drainage starts from exactly those particles (particles.from), none removed yet.
  expect 0 "wrote paper-$m-drain.h5 .* of 60 particles" -- "$G" simulate "$S/paper-$m-drain.yaml" --steps 200 -o "paper-$m-drain.h5"
done
# The reduced models: each fill for 100 steps, its drainage from it for 100 steps (B also with restricted outflow).
for m in A B C D E F; do
  expect 0 "wrote reduced-$m-fill.h5 .* of 22000 particles" -- "$G" simulate "$S/reduced-$m-fill.yaml" --steps 100 -o "reduced-$m-fill.h5"
  expect 0 "wrote reduced-$m-drain.h5 .* of 22000 particles" -- "$G" simulate "$S/reduced-$m-drain.yaml" --steps 100 -o "reduced-$m-drain.h5"
done
expect 0 "wrote reduced-B-restricted.h5 .* of 22000 particles" -- "$G" simulate "$S/reduced-B-restricted.yaml" --steps 100 -o reduced-B-restricted.h5
# The waves runs (B's packing, three contact laws, only the slab 15 < x < 45 d written) and the turned packing.
for m in B D E; do
  expect 0 "wrote reduced-$m-waves.h5 .* of 22000 particles" -- "$G" simulate "$S/reduced-$m-waves.yaml" --steps 100 -o "reduced-$m-waves.h5"
done
for m in A C; do
  expect 0 "wrote reduced-$m-friction.h5 .* of 22000 particles" -- "$G" simulate "$S/reduced-$m-friction.yaml" --steps 100 -o "reduced-$m-friction.h5"
done
expect 0 "wrote reduced-B-turned.h5 .* of 22000 particles" -- "$G" simulate "$S/reduced-B-turned.yaml" --steps 100 -o reduced-B-turned.h5
expect 0 "^slab ok" -- /usr/bin/python3 -c "
import h5py, numpy as np
f = h5py.File('reduced-D-waves.h5', 'r')
x = f['rows/position'][:, 0]
assert x.size > 0 and x.min() >= 15 and x.max() <= 45, (x.min(), x.max())
assert (f.attrs['written_x_min'], f.attrs['written_x_max'], f.attrs['written_z_max']) == (15, 45, 21), dict(f.attrs)
print('slab ok', x.size)
"
# The turned packing: y -> 14 - y, z -> 20 - z of the fill's particles, a different rough wall.
expect 0 "^turned ok" -- /usr/bin/python3 -c "
import h5py, numpy as np
a, b = h5py.File('reduced-B-fill.h5', 'r'), h5py.File('reduced-B-turned.h5', 'r')
def first(f):
    lo, hi = f['frames/row_offset'][:2]
    i = f['rows/id'][lo:hi]; o = np.argsort(i)
    return i[o], f['rows/position'][lo:hi][o], f['rows/flags'][lo:hi][o]
def last(f):
    lo, hi = f['frames/row_offset'][-2:]
    i = f['rows/id'][lo:hi]; o = np.argsort(i)
    return i[o], f['rows/position'][lo:hi][o]
ia, pa = last(a)
ib, pb, fb = first(b)
assert np.array_equal(ia, ib)
assert np.allclose(pb[:, 0], pa[:, 0]) and np.allclose(pb[:, 1], 14 - pa[:, 1]) and np.allclose(pb[:, 2], 20 - pa[:, 2])
assert np.array_equal((fb & 1) == 1, pb[:, 1] < 1)
print('turned ok')
"
expect 0 "wrote restricted.h5" -- "$G" simulate "$S/paper-B-restricted.yaml" --steps 200 -o restricted.h5
expect 0 '"source": "simulation"' -- "$G" info --json paper-F-drain.h5
# The drain stage's frozen rough wall: the stored flags mark the particles with y < 1 d, and only those.
expect 0 "^frozen ok" -- /usr/bin/python3 -c "
import h5py, numpy as np
f = h5py.File('paper-B-drain.h5', 'r')
a, b = f['frames/row_offset'][-2:]
y = f['rows/position'][a:b, 1]
frozen = (f['rows/flags'][a:b] & 1) == 1
assert np.array_equal(frozen, y < 1), (frozen.sum(), (y < 1).sum())
print('frozen ok', frozen.sum())
"
echo "test_paper_scenes: $pass passed, $fail failed"
[ "$fail" -eq 0 ]
