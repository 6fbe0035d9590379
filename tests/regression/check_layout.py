#!/usr/bin/python3
"""Reads a granflow trajectory file with h5py (an independent HDF5 reader) and checks it against the layout
in data-schemas/trajectories.md: paths, dtypes, shapes, units and attributes. Guards the spec and the code
against drifting apart. Usage: check_layout.py GRANFLOW_BINARY SCRATCH_DIR"""
import os
import subprocess
import sys

import h5py
import numpy as np

granflow, scratch = sys.argv[1], sys.argv[2]
os.makedirs(scratch, exist_ok=True)
dump = os.path.join(scratch, "dump.txt")
with open(dump, "w") as f:
    for step, n in ((0, 3), (500, 2)):
        f.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS ff ff ff\n0 9\n0 9\n0 9\n")
        f.write("ITEM: ATOMS id x y z vx vy vz omegax omegay omegaz radius\n")
        for i in range(n):
            f.write(f"{10 - i} {1 + i} 2 3 0.1 0.2 0.3 1 2 3 0.5\n")
out = os.path.join(scratch, "layout.h5")
subprocess.run([granflow, "-q", "convert", dump, "-o", out, "--dt", "2e-4"], check=True)

failures = []


def check(cond, what):
    if not cond:
        failures.append(what)


def text(v):
    """Schema v1 strings are fixed-length UTF-8: h5py returns them as bytes."""
    if isinstance(v, (bytes, np.bytes_)):
        return v.decode("utf-8")
    if isinstance(v, np.ndarray):
        return [text(x) for x in v]
    return v

with h5py.File(out, "r") as h:
    raw = h.attrs
    a = {k: text(raw[k]) for k in raw}
    for k in raw:
        if raw[k].dtype.kind in "SUO":
            check(h5py.check_string_dtype(raw[k].dtype).length is not None, f"attribute {k} fixed-length")
    check(a["schema"] == "granflow.trajectories", "schema attribute")
    check(int(a["schema_version"]) == 1, "schema_version")
    check(int(a["complete"]) == 1, "complete")
    check(int(a["frames_committed"]) == 2, "frames_committed")
    check(a["source"] == "simulation", "source")
    check(a["measured_axes"] == "xyz", "measured_axes")
    check("sheet_axis" not in a and "sheet_position" not in a, "no sheet attributes for xyz")
    check(a["length_unit"] == "d" and a["time_unit"] == "tau", "units")
    check(a["d_in_metres"] == 1e-3 and a["tau_in_seconds"] > 0, "SI scales")
    for k in ("producer", "configuration", "configuration_format", "software_version", "created_utc", "inputs"):
        check(k in a, f"attribute {k}")
    expect = {
        "frames/time": (np.float64, (2,), "tau"),
        "frames/index": (np.int64, (2,), "1"),
        "frames/row_offset": (np.uint64, (3,), "1"),
        "rows/id": (np.int64, (5,), "1"),
        "rows/position": (np.float64, (5, 3), "d"),
        "rows/velocity": (np.float64, (5, 3), "d/tau"),
        "rows/angular_velocity": (np.float64, (5, 3), "rad/tau"),
        "rows/diameter": (np.float64, (5,), "d"),
        "particles/id": (np.int64, (3,), "1"),
        "particles/row_offset": (np.uint64, (4,), "1"),
        "particles/row": (np.uint64, (5,), "1"),
    }
    for path, (dtype, shape, unit) in expect.items():
        if path not in h:
            failures.append(f"missing {path}")
            continue
        d = h[path]
        check(d.dtype == dtype, f"{path} dtype {d.dtype}")
        check(d.shape == shape, f"{path} shape {d.shape}")
        check(text(d.attrs.get("unit")) == unit, f"{path} unit {d.attrs.get('unit')}")
    for path in ("rows/position", "rows/velocity"):
        check(text(h[path].attrs.get("axes")) == "x,y,z", f"{path} axes")
        check(h[path].chunks is not None and h[path].compression == "gzip", f"{path} chunked+gzip")
        check(h[path].maxshape[0] is None, f"{path} extendible")
    check(list(h["frames/row_offset"][:]) == [0, 3, 5], "CSR offsets")
    check(np.allclose(h["frames/time"][:], [0.0, 0.1]), "times = step * dt")
    check(list(h["rows/id"][:3]) == [8, 9, 10], "rows sorted by id within a frame")
    check(list(h["particles/id"][:]) == [8, 9, 10], "particle ids ascending")
    # particle 10's rows: row 2 (frame 0) and row 4 (frame 1)
    po, pr = h["particles/row_offset"][:], h["particles/row"][:]
    check(list(pr[po[2]:po[3]]) == [2, 4], "particle index rows")
    check(np.allclose(h["rows/diameter"][:], 1.0), "diameter = 2 radius")
    check(np.allclose(h["rows/position"][2], [1, 2, 3]), "position of id 10")
    check("rows/flags" not in h and "rows/uncertainty" not in h and "rows/quality" not in h, "no undeclared fields")

# The XDMF sidecar: every grid's hyperslab must select exactly that frame's rows.
import xml.etree.ElementTree as ET
xdmf = os.path.join(scratch, "layout.xdmf")
subprocess.run([granflow, "-q", "convert", out, "-o", xdmf], check=True)
grids = ET.parse(xdmf).getroot().findall("./Domain/Grid/Grid")
check(len(grids) == 2, "one XDMF grid per non-empty frame")
with h5py.File(out, "r") as h:
    offsets = h["frames/row_offset"][:]
    for k, g in enumerate(grids):
        check(float(g.find("Time").get("Value")) == h["frames/time"][k], f"grid {k} time")
        slab = g.find("Geometry/DataItem")
        start, stride, count = (np.array(slab[0].text.split(), dtype=int).reshape(3, -1)[:, 0])
        ref = slab[1].text.split(":")
        check(ref[0] == "layout.h5" and ref[1] == "/rows/position", f"grid {k} references layout.h5:/rows/position")
        check(start == offsets[k] and stride == 1 and count == offsets[k + 1] - offsets[k], f"grid {k} rows")
        names = [a.get("Name") for a in g.findall("Attribute")]
        check(names == ["id", "velocity", "angular_velocity", "diameter"], f"grid {k} attributes {names}")

if failures:
    print("layout: 0 passed, %d failed" % len(failures))
    for f in failures:
        print("  FAIL:", f)
    sys.exit(1)
print("layout: 1 passed, 0 failed")
