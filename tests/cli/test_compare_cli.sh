#!/usr/bin/env bash
# End-to-end tests of `granflow compare` and `granflow plot`: a tiny simulation and its virtual laser sheet's
# ground truth (an xz file) compared side by side; what a sheet cannot measure is unavailable (never zero); the
# configuration written back reproduces the analysis; bad inputs are refused with exit 3, a message naming the
# file and what is wrong, and no stats.h5 (nor a stray .partial) left behind.
# Usage: test_compare_cli.sh GRANFLOW_BINARY PYTHON3   (PYTHON3 with h5py, numpy, matplotlib)
set -u
G="$1"
PY="$2"
HERE=$(cd "$(dirname "$0")" && pwd)
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
cd "$T" || exit 1
# shellcheck source=assert.sh
source "$HERE/assert.sh"

# 1. A small silo: 1,100 spheres on a lattice with a frozen rough wall at y < 1 d drain through a slit, 3 tau.
cat >scene.yaml <<'D'
scene: compare-cli
seed: 4
timestep: 1.0e-4
duration: 3.0
contact: {law: hooke, kn: 2.0e5, gamma_n: 50, mu: 0.3}
particles:
  lattice:
    region: {x: [0, 16], y: [0, 6], z: [0, 12]}
    spacing: 1.1
    jitter: 0.03
    diameter: {uniform: [0.95, 1.0]}
freeze: {region: {x: [0, 16], y: [0, 1], z: [0, 12]}}
walls:
  - {axis: y, position: 0, side: above}
  - {axis: y, position: 6, side: below}
  - {axis: z, position: 0, side: above}
  - {axis: z, position: 12, side: below}
orifice: {x: [-3, 0], y: [0, 6], z: [0, 12], slit_center: 6, slit_width: 4}
removal: {below_x: -6}
output: {every: 500, fields: [diameter, flags]}
D
expect 0 "wrote .*sim.h5" -- "$G" simulate scene.yaml -o sim.h5
if [ ! -s sim.h5 ]; then
  echo "test_compare_cli: the simulation failed, nothing else can run"
  echo "test_compare_cli: $pass passed, $((fail + 1)) failed"
  exit 1
fi
# Its virtual laser sheet at y = 2.75 d, in layer 2 (the lattice planes lie at y = 0.55 (frozen), 1.65, 2.75,
# 3.85 d): the ground truth is an xz file.
expect 0 "images in r" -- "$G" render sim.h5 -o r --sheet 2.75 --size 200,220 --window 14,0.5 --interval-tau 0.05 \
  --start 1 --frames 30 --snr 20

cat >cfg.yaml <<'D'
window: [1, 3]
bootstrap: {blocks: 5, resamples: 50}
region: {x: [4, 12], z: [2, 10]}
continuing_region: {x: [2, 14], z: [1, 11]}
profile_region: {x: [4, 12]}
layers: {positions: [1.65, 2.75, 3.85]}
density: {range: [0, 6]}
profiles: {bulk: [3, 5]}
background: {strip_range: [0, 16], strip_width: 4, strip_z: [2, 10], strip_layer: 2}
fluctuations: {pdf_drops: [0.1, 0.3], msd_max_drop: 0.5, diffusion_from: 0.1, autocorrelation_max_drop: 0.3, velocity_drop: 0.1}
D
expect 0 "wrote out/stats.h5 \(.* tables, 2 inputs\)" -- "$G" compare sim.h5 r/truth.h5 -l model -l sheet -c cfg.yaml -o out
check "compare wrote stats.h5 and compare.yaml, no .partial" -- \
  sh -c 'test -s out/stats.h5 && test -s out/compare.yaml && test ! -e out/stats.h5.partial'

# 2. What the file holds, read with h5py (independent of granflow's reader).
cat >check.py <<'D'
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
a = f.attrs
assert a["schema"] == b"granflow.stats", a["schema"]
assert int(a["schema_version"]) == 1
labels = [l.decode() if isinstance(l, bytes) else l for l in a["labels"]]
assert labels == ["model", "sheet"], labels
m, s = f["inputs/model"], f["inputs/sheet"]
assert m["summary"].attrs["measured_axes"] == b"xyz" and s["summary"].attrs["measured_axes"] == b"xz"
# The simulation measures y: density, profile and fitted layers are there; layer 1 of the frozen-wall
# lattice sits near its second plane, 1.65 d.
assert m["density"].attrs["available"] == 1
n = m["density/n"][:]
assert np.all(np.isfinite(n)) and n.max() > 1, n.max()
L = m["layers"]
assert "y" in L and "vx" in L and "shear_rate" in L, list(L)
assert abs(L["centre"][0] - 1.65) < 0.2, L["centre"][:]
assert np.all(L["vx"][:] < 0), L["vx"][:]               # downward flow
assert np.all(np.isfinite(L["vx_err"][:])) and np.all(L["vx_err"][:] > 0)
# The sheet does not measure y: no density, no velocity profile, and no y column anywhere - unavailable, not 0.
for t in ("density", "velocity_profile"):
    assert s[t].attrs["available"] == 0, t
    why = s[t].attrs["unavailable_reason"].decode()
    assert "x,z" in why, why
assert "y" not in s["layers"] and "Dy" not in s["layers"] and "Dx" in s["layers"], list(s["layers"])
# The sheet at y = 2.75 d lies in layer 2 only.
assert s["layer2/background"].attrs["available"] == 1
assert s["layer1/background"].attrs["available"] == 0
assert "vy" not in s["layer2/background"] and "vx" in s["layer2/background"]
# The ground truth and the simulation see the same layer-2 velocity within errors (the same particles).
vs = s["layers/vx"][1]; es = s["layers/vx_err"][1]
vm = m["layers/vx"][1]; em = m["layers/vx_err"][1]
assert abs(vs - vm) < 4 * np.hypot(es, em) + 0.02 * abs(vm), (vs, es, vm, em)
# Every column has a unit.
def visit(name, obj):
    if isinstance(obj, h5py.Dataset):
        assert "unit" in obj.attrs, name
f.visititems(visit)
print("ok")
D
expect 0 "^ok" -- "$PY" check.py out/stats.h5

# 3. The configuration written back reproduces the analysis (same numbers, bit for bit).
expect 0 "wrote again/stats.h5" -- "$G" compare sim.h5 r/truth.h5 -l model -l sheet -c out/compare.yaml -o again
cat >same.py <<'D'
import sys, h5py, numpy as np
a, b = h5py.File(sys.argv[1], "r"), h5py.File(sys.argv[2], "r")
n = 0
def visit(name, obj):
    global n
    if isinstance(obj, h5py.Dataset):
        x, y = obj[()], b[name][()]
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), name
        n += 1
a.visititems(visit)
assert n > 50, n
print("same", n)
D
expect 0 "^same" -- "$PY" same.py out/stats.h5 again/stats.h5

# 4. Plots and the report from stats.h5.
expect 0 "figures in out/figures" -- "$G" plot out
check "plot wrote the density figure (PNG and SVG) and report.md" -- \
  sh -c 'test -s out/figures/fig04_density.png && test -s out/figures/fig04_density.svg && test -s out/report.md'
check "the report lists what the sheet could not measure" -- grep -q "x,z" out/report.md
# --difference: the sheet minus the model, number by number; the layer-2 v_x row agrees with stats.h5.
expect 0 "figures in out/figures" -- "$G" plot out --format png --difference sheet,model
cat >diff.py <<'D'
import re, sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
rep = open(sys.argv[2]).read()
sec = rep.split("### sheet − model", 1)[1]
row = re.search(r"^\| layer 2 mean velocity v_x \| [^|]+ \| [^|]+ \| (-?[0-9.]+) ± ([0-9.]+) d/τ \| ([0-9.]+) \|$", sec, re.M)
assert row, sec[:800]
d, e, z = (float(row.group(k)) for k in (1, 2, 3))
s, m = f["inputs/sheet/layers"], f["inputs/model/layers"]
want = s["vx"][1] - m["vx"][1]
want_e = np.hypot(s["vx_err"][1], m["vx_err"][1])
digits = len(row.group(1).split(".")[1])
assert abs(d - want) <= 0.51 * 10 ** -digits + 1e-12, (d, want)
assert abs(e - want_e) <= 0.51 * 10 ** -len(row.group(2).split(".")[1]) + 1e-12, (e, want_e)
assert abs(z - abs(want) / want_e) <= 0.051 + 0.01 * z, (z, abs(want) / want_e)
print("difference ok")
D
expect 0 "^difference ok" -- "$PY" diff.py out/stats.h5 out/report.md
expect 3 "--difference sheet,nope: two different input labels.*model, sheet" -- \
  "$G" plot out --difference sheet,nope

# 5. Sheets at two layers under one label are one input: layer 1 from the new sheet, layer 2 from the first,
#    identical to the single-sheet input's layer 2. Overlapping sheets under one label are refused.
expect 0 "images in r1" -- "$G" render sim.h5 -o r1 --sheet 1.65 --size 200,220 --window 14,0.5 --interval-tau 0.05 \
  --start 1 --frames 30 --snr 20
expect 0 "wrote grouped/stats.h5 \(.* tables, 2 inputs\)" -- \
  "$G" compare sim.h5 r/truth.h5 r1/truth.h5 -l model -l sheets -l sheets -c cfg.yaml -o grouped
cat >group.py <<'D'
import sys, h5py, numpy as np
g, single = h5py.File(sys.argv[1], "r"), h5py.File(sys.argv[2], "r")
t = lambda v: v.decode() if isinstance(v, bytes) else str(v)
assert [t(l) for l in g.attrs["labels"]] == ["model", "sheets"], g.attrs["labels"]
assert t(g.attrs["inputs"][1]) == "r/truth.h5; r1/truth.h5", g.attrs["inputs"][1]
s = g["inputs/sheets/summary"]
assert t(s.attrs["sheet_positions"]) == "2.75, 1.65" and s.attrs["sheets"] == 2, dict(s.attrs)
for i in (1, 2):
    assert g[f"inputs/sheets/layer{i}/background"].attrs["available"] == 1, i
assert g["inputs/sheets/layer3/background"].attrs["available"] == 0  # no sheet cuts layer 3
a, b = g["inputs/sheets/layer2/background/vx"][:], single["inputs/sheet/layer2/background/vx"][:]
assert np.array_equal(a, b, equal_nan=True), "layer 2 of the group differs from the single sheet's"
print("grouped ok")
D
expect 0 "^grouped ok" -- "$PY" group.py grouped/stats.h5 out/stats.h5
expect 3 "r/truth.h5.*overlaps that of r/truth.h5" -- \
  "$G" compare sim.h5 r/truth.h5 r/truth.h5 -l model -l s -l s -c cfg.yaml -o bad8
check "no stats.h5 after the overlap refusal" -- sh -c 'test ! -e bad8/stats.h5'

# 5'. A file that holds only a box of the packing (a scene's output.region, here marked on a copy): its top
#     surface is unavailable, with the reason; the rest is computed as before.
cp sim.h5 boxed.h5
"$PY" -c "
import h5py
f = h5py.File('boxed.h5', 'r+')
for k, v in zip(('x', 'y', 'z'), ((0, 14), (-1, 7), (-1, 13))):
    f.attrs['written_%s_min' % k], f.attrs['written_%s_max' % k] = float(v[0]), float(v[1])
"
expect 0 "written region  0 < x < 14" -- "$G" info boxed.h5
printf 'top_surface: true\n' >cfg-top.yaml && cat cfg.yaml >>cfg-top.yaml
expect 0 "wrote boxed/stats.h5" -- "$G" compare boxed.h5 sim.h5 -l boxed -l whole -c cfg-top.yaml -o boxed
expect 0 "^top ok" -- "$PY" -c "
import h5py
f = h5py.File('boxed/stats.h5', 'r')
b, w = f['inputs/boxed/top_surface'], f['inputs/whole/top_surface']
t = lambda v: v.decode() if isinstance(v, bytes) else str(v)
assert b.attrs['available'] == 0 and 'only the particles inside 0 < x < 14 d' in t(b.attrs['unavailable_reason']), dict(b.attrs)
assert w.attrs['available'] == 1
import numpy as np
assert np.array_equal(f['inputs/boxed/layers/vx'][:], f['inputs/whole/layers/vx'][:], equal_nan=True)
print('top ok')
"

# 6. Bad inputs: exit 3, the file named, nothing written.
expect 3 "missing.h5" -- "$G" compare missing.h5 -o bad1
echo "not hdf5" >junk.h5
expect 3 "junk.h5" -- "$G" compare junk.h5 -o bad2
check "no stats.h5 after refusals" -- sh -c 'test ! -e bad1/stats.h5 && test ! -e bad2/stats.h5 && test ! -e bad2/stats.h5.partial'
printf 'windw: [1, 2]\n' >typo.yaml
expect 3 "typo.yaml.*windw.*not a known key" -- "$G" compare sim.h5 -c typo.yaml -o bad3
printf 'window: [300, 900]\n' >late.yaml
expect 3 "sim.h5.*analysis window \[300, 900\]" -- "$G" compare sim.h5 -c late.yaml -o bad4
# The default window (the paper's 300-900 tau) on a 3 tau run: the message names the file's time range, the
# window, and how to set it (-c with a `window:` line).
expect 3 "sim.h5: /frames/time: frames from 0 to 3 tau, none in the analysis window \[300, 900\] tau .*-c compare.yaml.*\`window: \[0, 3\]\`" -- \
  "$G" compare sim.h5 -o bad4b
check "no output folder left after the window refusal" -- sh -c 'test ! -e bad4b/stats.h5'
touch afile
expect 3 "afile.*--out.*is a file" -- "$G" compare sim.h5 -c cfg.yaml -o afile
expect 3 "sim.h5.*'x' is used for several files and this one measures xyz" -- \
  "$G" compare sim.h5 sim.h5 -l x -l x -c cfg.yaml -o bad5
expect 3 "--label.*one per file" -- "$G" compare sim.h5 r/truth.h5 -l x -c cfg.yaml -o bad6
expect 3 "cfg-missing.yaml" -- "$G" compare sim.h5 -c cfg-missing.yaml -o bad7
check "no stats.h5 after the refusals" -- sh -c 'for d in bad3 bad4 bad5 bad6 bad7; do test ! -e $d/stats.h5 || exit 1; done'
expect 2 "" -- "$G" compare sim.h5
mkdir empty
expect 3 "empty/stats.h5.*no stats.h5" -- "$G" plot empty
mkdir broken && echo "garbage" >broken/stats.h5
expect 3 "broken/stats.h5" -- "$G" plot broken
check "no Python traceback for a corrupt stats.h5" -- sh -c "! grep -q Traceback <<'E'
$out
E"

echo "test_compare_cli: $pass passed, $fail failed"
[ "$fail" -eq 0 ]
