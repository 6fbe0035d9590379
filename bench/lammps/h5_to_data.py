#!/usr/bin/env python3
"""Writes one frame of a granflow trajectory file as a LAMMPS data file (atom_style sphere, lj units with d = 1,
unit density as docs/architecture.md: m_p = pi/6), so LAMMPS starts from exactly the state granflow starts from.

Usage: h5_to_data.py IN.h5 OUT.data [--frame -1] [--box XLO,XHI,YLO,YHI,ZLO,ZHI] [--frozen-y Y]
                      [--rotate-about-x YC,ZC]
  --frame     frame index to write (default -1: the last, as granflow's `particles: from:` takes it)
  --box       the simulation box (default: the particles' bounding box grown by 1 d)
  --frozen-y  atoms with y < Y get type 2 (granflow's `freeze: {region: {y: [.., Y]}}`), the rest type 1
  --rotate-about-x  turn the frame by 180 degrees about the line (y, z) = (YC, ZC) along x before typing it, as
              granflow's `particles: {from: .., rotate_about_x: {y: YC, z: ZC}}`: y -> 2 YC - y, z -> 2 ZC - z,
              velocities and spins (a_x, -a_y, -a_z) (the paper's second packing, Sec. V C)
Velocities and spins are written when the file has them. Contact histories are not (neither code carries them
across a restart from a snapshot).
"""
import argparse
import sys

import h5py
import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--frame", type=int, default=-1)
    ap.add_argument("--box", type=str, default=None)
    ap.add_argument("--frozen-y", type=float, default=None)
    ap.add_argument("--rotate-about-x", type=str, default=None)
    a = ap.parse_args()
    try:
        f = h5py.File(a.input, "r")
        offs = f["frames/row_offset"][...]
        nframes = len(offs) - 1 if len(offs) == len(f["frames/time"]) + 1 else len(f["frames/time"])
        k = a.frame if a.frame >= 0 else nframes + a.frame
        if not 0 <= k < nframes:
            sys.exit(f"h5_to_data: {a.input}: frame {a.frame} out of range (the file has {nframes} frames)")
        lo = int(offs[k])
        hi = int(offs[k + 1]) if k + 1 < len(offs) else len(f["rows/id"])
        ids = f["rows/id"][lo:hi]
        pos = f["rows/position"][lo:hi]
        dia = f["rows/diameter"][lo:hi] if "rows/diameter" in f else np.ones(hi - lo)
        vel = f["rows/velocity"][lo:hi] if "rows/velocity" in f else None
        om = f["rows/angular_velocity"][lo:hi] if "rows/angular_velocity" in f else None
        t = float(f["frames/time"][k])
    except (OSError, KeyError) as e:
        sys.exit(f"h5_to_data: {a.input}: cannot read a granflow trajectory frame: {e}")
    if a.box:
        box = [float(v) for v in a.box.split(",")]
        if len(box) != 6:
            sys.exit("h5_to_data: --box: six numbers XLO,XHI,YLO,YHI,ZLO,ZHI")
    else:
        box = []
        for ax in range(3):
            box += [pos[:, ax].min() - 1, pos[:, ax].max() + 1]
    if a.rotate_about_x:
        try:
            yc, zc = (float(v) for v in a.rotate_about_x.split(","))
        except ValueError:
            sys.exit(f"h5_to_data: --rotate-about-x: two numbers YC,ZC, not '{a.rotate_about_x}'")
        pos = pos.copy()
        pos[:, 1], pos[:, 2] = 2 * yc - pos[:, 1], 2 * zc - pos[:, 2]
        for arr in (vel, om):
            if arr is not None:
                arr[:, 1:] = -arr[:, 1:]
    types = np.ones(len(ids), dtype=int)
    if a.frozen_y is not None:
        types[pos[:, 1] < a.frozen_y] = 2
    with open(a.output + ".partial", "w") as out:
        out.write(f"LAMMPS data from {a.input} frame {k} (t = {t:.6g} tau), granflow units (d, m, tau)\n\n")
        out.write(f"{len(ids)} atoms\n2 atom types\n\n")
        for ax, nm in enumerate("xyz"):
            out.write(f"{box[2 * ax]:.10g} {box[2 * ax + 1]:.10g} {nm}lo {nm}hi\n")
        out.write("\nAtoms # sphere\n\n")
        for i in range(len(ids)):
            out.write(f"{ids[i]} {types[i]} {dia[i]:.17g} 1 {pos[i, 0]:.17g} {pos[i, 1]:.17g} {pos[i, 2]:.17g}\n")
        if vel is not None:
            out.write("\nVelocities\n\n")
            for i in range(len(ids)):
                w = om[i] if om is not None else (0.0, 0.0, 0.0)
                v = vel[i] if types[i] == 1 else (0.0, 0.0, 0.0)
                w = w if types[i] == 1 else (0.0, 0.0, 0.0)
                out.write(f"{ids[i]} {v[0]:.17g} {v[1]:.17g} {v[2]:.17g} {w[0]:.17g} {w[1]:.17g} {w[2]:.17g}\n")
    import os
    os.replace(a.output + ".partial", a.output)
    print(f"wrote {a.output}: {len(ids)} atoms ({int((types == 2).sum())} frozen, type 2) from frame {k}, t = {t:.6g}")


if __name__ == "__main__":
    main()
