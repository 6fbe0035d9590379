#!/usr/bin/env python3
"""Compare two trajectory files frame by frame, rows matched by particle id (rank counts order rows
differently). Usage: compare_runs.py A.h5 B.h5 TOLERANCE  (0: bit for bit). Exit 0 when every frame has the
same times, ids and flags and positions/velocities agree within TOLERANCE (d, d/tau); prints the largest
difference."""
import sys

import h5py
import numpy as np


def frames(path):
    with h5py.File(path, "r") as f:
        off = f["frames/row_offset"][:]
        times = f["frames/time"][:]
        rows = {k: f["rows/" + k][:] for k in f["rows"].keys()}
    out = []
    for k in range(len(off) - 1):
        s = slice(off[k], off[k + 1])
        order = np.argsort(rows["id"][s], kind="stable")
        out.append((times[k], {name: v[s][order] for name, v in rows.items()}))
    return out


a, b, tol = frames(sys.argv[1]), frames(sys.argv[2]), float(sys.argv[3])
if len(a) != len(b):
    sys.exit(f"{len(a)} frames against {len(b)}")
worst = 0.0
for k, ((ta, fa), (tb, fb)) in enumerate(zip(a, b)):
    if ta != tb or not np.array_equal(fa["id"], fb["id"]):
        sys.exit(f"frame {k}: times {ta} / {tb} or particle ids differ ({len(fa['id'])} / {len(fb['id'])} rows)")
    if "flags" in fa and not np.array_equal(fa["flags"], fb["flags"]):
        sys.exit(f"frame {k}: flags differ")
    for name in ("position", "velocity", "angular_velocity"):
        if name in fa:
            d = float(np.max(np.abs(fa[name] - fb[name]))) if len(fa[name]) else 0.0
            worst = max(worst, d)
            if d > tol:
                sys.exit(f"frame {k}: {name} differs by {d} > {tol}")
print(f"{len(a)} frames agree (largest difference {worst:g})")
