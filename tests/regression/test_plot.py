#!/usr/bin/python3
"""The plot script against a stats.h5 written with h5py from data-schemas/stats.md alone (no granflow code):
two inputs, a simulation with every table and a laser-sheet experiment in the xz plane whose y quantities are
unavailable. Asserts the figures (PNG and SVG, non-trivial, in the paper's layer colours), the headline table
(values, errors, ratios, the paper's numbers) and the list of what is unavailable; then that a corrupt, a
truncated and a foreign stats.h5 are refused with a message naming the file and no traceback.

Usage: test_plot.py SCRATCH_DIR   (exit status 0 when every check passes)"""
import math
import os
import re
import shutil
import subprocess
import sys
import time

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "..", "compare", "plots", "granflow_plot.py")
PYTHON = "/usr/bin/python3"

failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
    return cond


# ---------------------------------------------------------------------------------------------------------
# A stats.h5 from the spec: fixed-length UTF-8 strings, int64 `available`, float64 columns with `unit`.


def utf8(s):
    b = s.encode("utf-8")
    return np.array(b, dtype=h5py.string_dtype("utf-8", max(1, len(b))))


def utf8_list(xs):
    bs = [x.encode("utf-8") for x in xs]
    return np.array(bs, dtype=h5py.string_dtype("utf-8", max([1] + [len(b) for b in bs])))


def table(f, path, description, columns=(), available=True, reason="", text=None, numbers=None):
    """columns: [(name, unit, values)]."""
    g = f.require_group(path)
    g.attrs["description"] = utf8(description)
    g.attrs["available"] = np.int64(1 if available else 0)
    if not available:
        g.attrs["unavailable_reason"] = utf8(reason)
    g.attrs["columns"] = utf8_list([c[0] for c in columns])
    for k, v in (text or {}).items():
        g.attrs[k] = utf8(v)
    for k, v in (numbers or {}).items():
        g.attrs[k] = np.float64(v)
    n = None
    for name, unit, values in columns:
        a = np.asarray(values, dtype=np.float64)
        assert n is None or a.size == n, (path, name)
        n = a.size
        d = g.create_dataset(name, data=a)
        d.attrs["unit"] = utf8(unit)


BOOT = "block bootstrap over time: 20 blocks of 30 tau, 200 resamples"
LAYERS_Y = [1.412, 2.301, 3.176, 4.035]
LAYERS_Y_ERR = [0.012, 0.011, 0.013, 0.014]
SIM_V = [-0.0372, -0.0617, -0.0718, -0.0756]
SIM_V_ERR = [0.0010, 0.0011, 0.0012, 0.0010]
EXP_V = [-0.0365, -0.0630, -0.0705, -0.0770]
EXP_V_ERR = [0.0015, 0.0016, 0.0014, 0.0018]
SHEET = "the file measures x,z only (laser sheet at y = 1.41 d)"
SIM_WAVE_BAND = {"band_lo": 0.2, "band_hi": 0.8, "noise_lo": 1.5, "noise_hi": 4.0}


def gaussian(x, s):
    return np.exp(-0.5 * (x / s) ** 2) / (s * math.sqrt(2 * math.pi))


def write_input(f, label, kind, rng):
    sim = kind == "simulation"
    p = f"inputs/{label}/"
    comps = ("x", "y", "z") if sim else ("x", "z")
    ua = {} if sim else {"unavailable_axes": "y: " + SHEET}
    summary = {"path": f"runs/{label}.h5", "source": kind, "measured_axes": "xyz" if sim else "xz"}
    nums = {"frames": 2001, "t0": 300, "t1": 900, "frame_interval": 0.01, "rows": 5e6, "particles": 2500}
    if not sim:
        summary["sheet_axis"] = "y"
        nums.update(sheet_position=1.41, sheet_thickness=0.6)
    table(f, p + "summary", "what the input is", text=summary, numbers=nums)
    V = SIM_V if sim else EXP_V

    # Fig. 3a and Fig. 4: y quantities, unavailable from the xz sheet.
    if sim:
        y = np.arange(0.25, 14.0, 0.5)
        vx = -0.08 * (1 - np.exp(-y / 1.3))
        table(f, p + "velocity_profile", "v_x(y) in 80 < x < 100, " + BOOT,
              [("y", "d", y), ("vx", "d/tau", vx), ("vx_err", "d/tau", 0.0015 + 0 * y), ("count", "1", 1e4 + 0 * y)],
              text={"region": "80 < x < 100", "normalisation": "none", "method": BOOT}, numbers={"bin": 0.5})
        yd = np.arange(0.01, 6.0, 0.02)
        n = 0.55 + sum(0.35 * gaussian(yd - yc, 0.13) for yc in LAYERS_Y) + 2.0 * gaussian(yd - 0.5, 0.05)
        table(f, p + "density", "number density n(y), " + BOOT,
              [("y", "d", yd), ("n", "1/d^3", n), ("n_err", "1/d^3", 0.02 + 0.02 * n)],
              text={"region": "80 < x < 100", "weighting": "number", "method": BOOT}, numbers={"bin": 0.02})
    else:
        table(f, p + "velocity_profile", "v_x(y)", available=False, reason=SHEET)
        table(f, p + "density", "n(y)", available=False, reason=SHEET)

    # Headline numbers per layer.
    cols = [("layer", "1", [1, 2, 3, 4])]
    if sim:
        cols += [("y", "d", LAYERS_Y), ("y_err", "d", LAYERS_Y_ERR), ("sigma", "d", [0.13] * 4),
                 ("sigma_err", "d", [0.01] * 4)]
    cols += [("vx", "d/tau", V), ("vx_err", "d/tau", SIM_V_ERR if sim else EXP_V_ERR)]
    if sim:
        cols += [("shear_rate", "1/tau", [0.0312, 0.0181, 0.0093, 0.0041]),
                 ("shear_rate_err", "1/tau", [0.0011, 0.0009, 0.0008, 0.0007])]
    for c, base in (("x", 0.0030), ("y", 0.0012), ("z", 0.0018)):
        if c in comps:
            cols += [("D" + c, "d^2/tau", [base * (1.6 - 0.3 * i) for i in range(4)]),
                     ("D" + c + "_err", "d^2/tau", [0.1 * base] * 4)]
    table(f, p + "layers", "layer positions, velocities, shear rates and diffusion constants, " + BOOT, cols,
          text=dict(ua, method=BOOT))

    if sim:
        t = np.arange(300.0, 900.1, 2.0)
        table(f, p + "top_surface", "height of the top surface",
              [("t", "tau", t), ("x_top", "d", 163.2 - 0.0585 * t + 0.2 * rng.standard_normal(t.size))],
              numbers={"intercept": 163.2, "intercept_err": 0.31, "slope": -0.0585, "slope_err": 0.00042})
        ts = np.arange(500.0, 520.0, 0.01)
        for j in range(1, 11):
            wave = 0.004 * j * np.sin(2 * math.pi * (ts - 0.3 * j) / 5.0)
            table(f, p + f"strips/strip{j}", f"background v_x in strip {j}",
                  [("t", "tau", ts), ("vx", "d/tau", -0.07 + wave + 0.003 * rng.standard_normal(ts.size)),
                   ("count", "1", 100 + 0 * ts)], numbers={"x_lo": 10.0 * (j - 1), "x_hi": 10.0 * j})
    else:
        table(f, p + "top_surface", "height of the top surface", available=False,
              reason="the camera's field of view does not include the free surface")

    for i in range(1, 5):
        q = p + f"layer{i}/"
        v = V[i - 1]
        z = np.arange(20.25, 40.0, 0.5) if sim else np.arange(22.25, 38.0, 0.5)
        noise = (0.0002 if sim else 0.0006) * rng.standard_normal(z.size)
        table(f, q + "velocity_z", "v_z(z) in the layer, " + BOOT,
              [("z", "d", z), ("vz", "d/tau", 0.05 * v * (z - 30) / 10 + noise),
               ("vz_err", "d/tau", 0.0003 + 0 * z if sim else 0.0006 + 0 * z), ("count", "1", 500 + 0 * z)],
              text={"normalisation": "none", "method": BOOT}, numbers={"bin": 0.5})
        table(f, q + "velocity_x", "v_x(z) in the layer, " + BOOT,
              [("z", "d", z), ("vx", "d/tau", v * (1 + 0.04 * np.cos((z - 30) / 10)) + 2 * noise),
               ("vx_err", "d/tau", 0.0008 + 0 * z), ("count", "1", 500 + 0 * z)],
              text={"normalisation": "none", "method": BOOT}, numbers={"bin": 0.5})
        dt = 0.01
        tb = 500 + dt * np.arange(2000)
        series = {"x": v + (0.01 * i if sim else 0.0) * np.sin(2 * math.pi * tb / 4.0) + 0.004 * rng.standard_normal(tb.size),
                  "y": 0.002 * rng.standard_normal(tb.size), "z": 0.002 * rng.standard_normal(tb.size)}
        table(f, q + "background", "mean velocity of the layer per frame",
              [("t", "tau", tb)] + [("v" + c, "d/tau", series[c]) for c in comps] + [("count", "1", 400 + 0 * tb)],
              text=ua)
        N = tb.size
        k = np.arange(N // 2)
        spec = [("mode", "1", k), ("frequency", "1/tau", k / (N * dt))]
        table(f, q + "spectrum", "|V_k| of the background series",
              spec + [("v" + c, "d/tau", np.abs(np.fft.fft(series[c] - np.mean(series[c])))[: N // 2]) for c in comps],
              text=ua)
        segs = np.split(np.concatenate([series[c] for c in comps]), 4 * len(comps))
        M = N // 4
        km = np.arange(M // 2)
        avg = [("mode", "1", km), ("frequency", "1/tau", km / (M * dt))]
        for ci, c in enumerate(comps):
            mags = np.array([np.abs(np.fft.fft(s - s.mean()))[: M // 2] for s in segs[4 * ci: 4 * ci + 4]])
            avg += [("v" + c, "d/tau", mags.mean(axis=0)), ("v" + c + "_err", "d/tau", mags.std(axis=0) / 2)]
        nums = {"segments": 4, "segment_length": M * dt}
        if sim:  # a configured wave band (compare's background.wave_band), not the paper's 0.1-0.5 /tau
            nums.update(SIM_WAVE_BAND)
        if sim and i == 3:
            nums.update(band_ratio_x=3.21, band_ratio_x_err=0.25)
        table(f, q + "spectrum_averaged", "segment-averaged |V_k|", avg, text=dict(ua, method="4 segments"),
              numbers=nums)
        disp = np.arange(-3.0, 3.0001, 0.05)
        for drop in (1, 8):
            width = {"x": 0.12, "y": 0.08, "z": 0.09}
            cols = [("displacement", "d", disp)]
            for c in comps:
                # A Gaussian core with exponential tails (paper Sec. V A), sampled as counts per bin.
                s = width[c] * (1.5 - 0.15 * i) * math.sqrt(drop)
                shape = 0.85 * gaussian(disp, s) + 0.15 * np.exp(-np.abs(disp) / (1.5 * s)) / (3 * s)
                total = 2e5 if sim else 3e4
                counts = rng.poisson(shape * 0.05 * total)
                pdf = counts / (0.05 * total)
                err = np.sqrt(np.maximum(counts, 1)) / (0.05 * total)
                cols += [("p" + c, "1/d", pdf), ("p" + c + "_err", "1/d", err)]
            table(f, q + f"pdf_drop{drop}", f"PDF of displacements after {drop} d of drop, " + BOOT, cols,
                  text=dict(ua, method=BOOT), numbers={"drop": float(drop), "lag": drop / abs(v)})
        drop = np.geomspace(0.01, 10, 30)
        cols = [("lag", "tau", drop / abs(v)), ("drop", "d", drop)]
        for c, a in (("x", 0.004), ("y", 0.002), ("z", 0.003)):
            if c in comps:
                var = a * (1.5 - 0.2 * i) * np.where(drop < 1, drop ** 1.5, drop) * (1.0 if sim else 1.12)
                var = var * (1 + (0.0 if sim else 0.04) * rng.standard_normal(drop.size))
                cols += [("var_" + c, "d^2", var), ("var_" + c + "_err", "d^2", (0.03 if sim else 0.06) * var)]
        table(f, q + "msd", "Var of displacements against drop, " + BOOT, cols + [("count", "1", 1e5 / (1 + drop))],
              text=dict(ua, method=BOOT))
        dd = np.arange(0.0, 3.0, 0.02)
        cols = [("lag", "tau", dd / abs(v)), ("drop", "d", dd)]
        decay = {"x": 0.21, "y": 0.15, "z": 0.17}
        for c in comps:
            L = decay[c] * (1 + 0.15 * (i - 1))
            cc = np.exp(-dd / L) - 0.08 * np.exp(-((dd - 0.5) / 0.2) ** 2)
            e = 0.004 if sim else 0.01
            cc = cc + (0.0 if sim else e) * rng.standard_normal(dd.size)
            cols += [("c" + c, "1", cc), ("c" + c + "_err", "1", e + 0 * dd)]
        nums = {}
        for c in comps:
            nums["decay_" + c] = decay[c] * (1 + 0.15 * (i - 1))
            nums["decay_" + c + "_err"] = 0.02
        table(f, q + "autocorrelation", "velocity autocorrelation, " + BOOT, cols + [("count", "1", 1e4 + 0 * dd)],
              text=dict(ua, method=BOOT), numbers=nums)


def write_stats(path, labels_kinds):
    rng = np.random.default_rng(20090301)
    with h5py.File(path, "w", libver=("v108", "latest")) as f:
        f.attrs["schema"] = utf8("granflow.stats")
        f.attrs["schema_version"] = np.int64(1)
        f.attrs["software_version"] = utf8("0.1.0 (test_plot.py)")
        f.attrs["created_utc"] = utf8("2026-12-14T17:25:22Z")
        f.attrs["configuration"] = utf8("compare:\n  window: [300, 900]\n")
        f.attrs["inputs"] = utf8_list([f"runs/{l}.h5" for l, _ in labels_kinds])
        f.attrs["labels"] = utf8_list([l for l, _ in labels_kinds])
        for label, kind in labels_kinds:
            write_input(f, label, kind, rng)


# ---------------------------------------------------------------------------------------------------------


def run(d, *extra):
    return subprocess.run([PYTHON, SCRIPT, d, *extra], capture_output=True, text=True, timeout=300)


def png_colours(path):
    """(fraction of non-white pixels, red-pixel count, blue-pixel count, green-pixel count)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg

    im = mpimg.imread(path)[..., :3]
    r, g, b = im[..., 0], im[..., 1], im[..., 2]
    nonwhite = float(np.mean(np.min(im, axis=2) < 0.95))
    red = int(np.sum((r > 0.8) & (g < 0.35) & (b < 0.35)))
    blue = int(np.sum((b > 0.8) & (r < 0.35) & (g < 0.35)))
    green = int(np.sum((g > 0.5) & (r < 0.35) & (b < 0.35)))
    return nonwhite, red, blue, green


def row_of(report, quantity):
    for line in report.splitlines():
        if line.startswith(f"| {quantity} |"):
            return [c.strip() for c in line.strip().strip("|").split("|")]
    return None


def pm(cell):
    m = re.match(r"(-?[0-9.]+) ± ([0-9.]+)", cell)
    return (float(m.group(1)), float(m.group(2))) if m else None


def main():
    scratch = sys.argv[1] if len(sys.argv) > 1 else "test_plot_scratch"
    shutil.rmtree(scratch, ignore_errors=True)
    good = os.path.join(scratch, "full")
    os.makedirs(good)
    stats = os.path.join(good, "stats.h5")
    write_stats(stats, [("sim", "simulation"), ("exp", "experiment")])

    t0 = time.time()
    r = run(good)
    elapsed = time.time() - t0
    if not check(r.returncode == 0, f"plot script exit {r.returncode}: {r.stderr[-2000:]}"):
        return finish()
    check("Traceback" not in r.stderr, "no traceback on a good file")

    expected = ["fig03a_velocity_profile", "fig03b_velocity_z", "fig03c_velocity_x", "fig04_density",
                "fig05_background", "fig08b_strips", "fig09_spectrum", "fig11_pdf_drop1", "fig12_pdf_drop8",
                "fig13_msd", "fig14_diffusion", "fig15_autocorrelation", "fig16_autocorrelation_log", "top_surface"]
    layered = {"fig03b_velocity_z", "fig03c_velocity_x", "fig05_background", "fig11_pdf_drop1", "fig12_pdf_drop8",
               "fig13_msd", "fig14_diffusion", "fig15_autocorrelation", "fig16_autocorrelation_log"}
    for name in expected:
        png = os.path.join(good, "figures", name + ".png")
        svg = os.path.join(good, "figures", name + ".svg")
        if not check(os.path.isfile(png), f"{name}.png written"):
            continue
        with open(png, "rb") as fh:
            check(fh.read(8) == b"\x89PNG\r\n\x1a\n", f"{name}.png is a PNG")
        check(os.path.getsize(png) > 15000, f"{name}.png is not trivial ({os.path.getsize(png)} bytes)")
        nonwhite, red, blue, green = png_colours(png)
        check(0.015 < nonwhite < 0.6, f"{name}.png has drawn content ({nonwhite:.3f} of pixels not white)")
        if name in layered:  # the paper's layer colours: red circles (2), green triangles (3), blue diamonds (4)
            check(red > 40 and blue > 40 and green > 40,
                  f"{name}.png shows the layer colours (red {red}, blue {blue}, green {green} pixels)")
        check(os.path.isfile(svg) and os.path.getsize(svg) > 5000, f"{name}.svg written")
        if os.path.isfile(svg):
            with open(svg, encoding="utf-8") as fh:
                check("<svg" in fh.read(2000), f"{name}.svg is SVG")

    report = open(os.path.join(good, "report.md"), encoding="utf-8").read()
    check("| quantity | sim | exp | paper |" in report, "headline table header names the inputs")
    for name in expected:
        check(f"](figures/{name}.png)" in report, f"report shows {name}")
    # Layer positions: the simulation's, and none from the xz sheet; the paper's flowing and static values.
    row = row_of(report, "layer 1 position y_1")
    check(row == ["layer 1 position y_1", "1.412 ± 0.012 d", "—", "1.41 d (flowing); 1.35 d (static)"],
          f"layer 1 position row: {row}")
    row = row_of(report, "layer 4 position y_4")
    check(row is not None and row[1] == "4.035 ± 0.014 d" and "4.03 d (flowing); 3.80 d (static)" in row[3],
          f"layer 4 position row: {row}")
    for i in range(4):
        row = row_of(report, f"layer {i + 1} mean velocity v_x")
        want_sim = f"{SIM_V[i]:.4f} ± {SIM_V_ERR[i]:.4f} d/τ"
        want_exp = f"{EXP_V[i]:.4f} ± {EXP_V_ERR[i]:.4f} d/τ"
        check(row is not None and row[1] == want_sim and row[2] == want_exp and
              row[3] == f"{[-0.0372, -0.0617, -0.0718, -0.0756][i]:.4f} d/τ", f"layer {i + 1} velocity row: {row}")
    # Ratios to layer 4: v_i/v_4, first-order propagated error; the paper's from its velocities.
    for i in range(3):
        row = row_of(report, f"layer {i + 1} velocity ratio v_{i + 1}/v_4")
        if not check(row is not None, f"ratio row {i + 1}"):
            continue
        for col, (V, E) in ((1, (SIM_V, SIM_V_ERR)), (2, (EXP_V, EXP_V_ERR))):
            ratio = V[i] / V[3]
            err = ratio * math.hypot(E[i] / V[i], E[3] / V[3])
            got = pm(row[col])
            check(got is not None and abs(got[0] - ratio) <= 0.5e-3 + 1e-9 and abs(got[1] - err) <= 0.5e-3 + 1e-9,
                  f"ratio v_{i + 1}/v_4 column {col}: {row[col]} (want {ratio:.4f} ± {err:.4f})")
        paper = [-0.0372, -0.0617, -0.0718, -0.0756]
        check(row[3].startswith(f"{paper[i] / paper[3]:.3f}"), f"paper ratio {row[3]}")
    row = row_of(report, "layer 1 shear rate")
    check(row is not None and row[1] == "0.0312 ± 0.0011 1/τ" and row[2] == "—", f"shear rate row: {row}")
    row = row_of(report, "layer 2 D_x")
    check(row is not None and row[1] == "0.00390 ± 0.00030 d²/τ" and row[2] == "0.00390 ± 0.00030 d²/τ",
          f"D_x row: {row}")
    row = row_of(report, "layer 1 D_z")
    check(row is not None and row[1] == "0.00288 ± 0.00018 d²/τ", f"D_z row: {row}")
    row = row_of(report, "layer 1 autocorrelation decay length (x)")
    check(row is not None and row[1] == "0.210 ± 0.020 d" and row[2] == "0.210 ± 0.020 d", f"decay row: {row}")
    row = row_of(report, "layer 1 autocorrelation decay length (y)")
    check(row is not None and row[1] == "0.150 ± 0.020 d" and row[2] == "—", f"decay y row: {row}")
    row = row_of(report, "top surface slope")
    check(row == ["top surface slope", "-0.05850 ± 0.00042 d/τ", "—", "-0.0584 d/τ"], f"slope row: {row}")
    row = row_of(report, "top surface intercept")
    check(row is not None and row[1] == "163.20 ± 0.31 d" and row[3] == "163 d", f"intercept row: {row}")
    row = row_of(report, "layer 3 wave band ratio (x)")
    check(row is not None and row[1] == "3.21 ± 0.25", f"band ratio from the attribute: {row}")
    row = row_of(report, "layer 4 wave band ratio (x)")  # computed from the averaged spectrum: waves in x
    got = pm(row[1]) if row else None
    check(got is not None and got[0] > 2 and "averaged spectrum" in row[1], f"band ratio derived: {row}")
    got = pm(row[2]) if row else None  # the experiment has no waves: a ratio near one
    check(got is not None and 0.5 < got[0] < 2.0, f"experiment band ratio near 1: {row}")
    # What was unavailable, and why.
    una = report[report.find("## Unavailable"):]
    check(f"- `inputs/exp/velocity_profile`: {SHEET}" in una, "unavailable velocity profile listed with reason")
    check(f"- `inputs/exp/density`: {SHEET}" in una, "unavailable density listed")
    check("- `inputs/exp/top_surface`: the camera's field of view" in una, "unavailable top surface listed")
    check("- `inputs/exp/layer1/pdf_drop1`: y: " + SHEET in una, "left-out y components listed")
    check("inputs/sim/" not in una, "nothing of the simulation listed as unavailable")

    figure_checks(stats)

    # A file with summaries only: every figure skipped cleanly and said so.
    bare = os.path.join(scratch, "bare")
    os.makedirs(bare)
    with h5py.File(os.path.join(bare, "stats.h5"), "w") as f:
        f.attrs["schema"] = utf8("granflow.stats")
        f.attrs["schema_version"] = np.int64(1)
        for k in ("software_version", "created_utc", "configuration"):
            f.attrs[k] = utf8("x")
        f.attrs["inputs"] = utf8_list(["a.h5"])
        f.attrs["labels"] = utf8_list(["a"])
        table(f, "inputs/a/summary", "what it is", text={"source": "experiment", "measured_axes": "xz"})
        table(f, "inputs/a/layer1/msd", "msd", available=False, reason="too few frames (1)")
    r = run(bare)
    check(r.returncode == 0, f"bare file: exit {r.returncode} {r.stderr[-500:]}")
    rep = open(os.path.join(bare, "report.md"), encoding="utf-8").read()
    check("Fig. 13: mean squared displacement: skipped — no input has an available layer<i>/msd table" in rep,
          "skipped figure said so")
    check("- `inputs/a/layer1/msd`: too few frames (1)" in rep, "bare: unavailable table listed")
    check(not os.listdir(os.path.join(bare, "figures")), "bare: no figures")

    # The names the statistics' own tables also use (pdf_<c>, lambda_<c>, the msd table's D_<c>, the
    # background's mean_vx) are read too, and a rendered input is drawn like an experiment.
    alt = os.path.join(scratch, "alias")
    os.makedirs(alt)
    with h5py.File(os.path.join(alt, "stats.h5"), "w") as f:
        f.attrs["schema"] = utf8("granflow.stats")
        f.attrs["schema_version"] = np.int64(1)
        for k in ("software_version", "created_utc", "configuration"):
            f.attrs[k] = utf8("x")
        f.attrs["inputs"] = utf8_list(["r.h5"])
        f.attrs["labels"] = utf8_list(["render"])
        table(f, "inputs/render/summary", "what it is", text={"source": "rendered", "measured_axes": "xz"})
        disp = np.arange(-2, 2.001, 0.05)
        pdf = gaussian(disp, 0.2)
        table(f, "inputs/render/layer1/pdf_drop1", "pdf",
              [("displacement", "d", disp), ("pdf_x", "1/d", pdf), ("pdf_x_err", "1/d", 0.05 * pdf + 1e-3),
               ("count_x", "1", 1e4 * pdf)], numbers={"drop": 1.0})
        dd = np.arange(0, 2, 0.05)
        table(f, "inputs/render/layer1/autocorrelation", "acf",
              [("lag", "tau", dd / 0.037), ("drop", "d", dd), ("cx", "1", np.exp(-dd / 0.33)),
               ("cx_err", "1", 0.01 + 0 * dd), ("count", "1", 100 + 0 * dd)],
              numbers={"lambda_x": 0.33, "lambda_x_err": 0.03})
        table(f, "inputs/render/layer1/msd", "msd",
              [("lag", "tau", dd[1:] / 0.037), ("drop", "d", dd[1:]), ("var_x", "d^2", 0.004 * dd[1:]),
               ("var_x_err", "d^2", 0.0004 * dd[1:]), ("count", "1", 100 + 0 * dd[1:])],
              numbers={"D_x": 0.0042, "D_x_err": 0.0004})
        table(f, "inputs/render/layer_fit", "layer fit", available=False,
              reason="no layer resolved: not resolved above the noise: y = 1.52 d: peak contrast 0.02 +- 0.04 / d^3")
        table(f, "inputs/render/layers", "layers", [("layer", "1", [1]), ("centre", "d", [1.41])])
        tb = np.arange(0, 10, 0.1)
        table(f, "inputs/render/layer1/background", "bg",
              [("t", "tau", tb), ("vx", "d/tau", -0.0371 + 0.001 * np.sin(tb)), ("count", "1", 50 + 0 * tb)],
              numbers={"mean_vx": -0.0371, "mean_vx_err": 0.0009})
    r = run(alt, "--format", "png")
    check(r.returncode == 0, f"alias file: exit {r.returncode} {r.stderr[-500:]}")
    for name in ("fig11_pdf_drop1", "fig13_msd", "fig15_autocorrelation", "fig05_background"):
        check(os.path.isfile(os.path.join(alt, "figures", name + ".png")), f"alias: {name} drawn")
    rep = open(os.path.join(alt, "report.md"), encoding="utf-8").read()
    check(row_of(rep, "layer 1 mean velocity v_x") == ["layer 1 mean velocity v_x", "-0.03710 ± 0.00090 d/τ",
                                                       "-0.0372 d/τ"], "alias: v_x from the background table")
    check(row_of(rep, "layer 1 D_x") == ["layer 1 D_x", "0.00420 ± 0.00040 d²/τ", "—"], "alias: D_x from msd")
    check(row_of(rep, "layer 1 autocorrelation decay length (x)") ==
          ["layer 1 autocorrelation decay length (x)", "0.330 ± 0.030 d", "—"], "alias: decay from lambda_x")
    check("| render | rendered | xz |" in rep and "symbols with error bars" in rep, "alias: rendered as experiment")
    # An input whose layer fit resolved no layer (a flat n(y)): its position row and the unavailable list say so.
    check(row_of(rep, "layer 1 position y_1") is not None and
          row_of(rep, "layer 1 position y_1")[1] == "(1.41 d used, no layer resolved)",
          f"no layer resolved in the position row: {row_of(rep, 'layer 1 position y_1')}")
    check("- `inputs/render/layer_fit`: no layer resolved: " in rep, "no layer resolved listed as unavailable")

    # Refusals: a message naming the file, no traceback, exit status 3.
    def refused(name, content_fn, words):
        d = os.path.join(scratch, name)
        os.makedirs(d)
        content_fn(os.path.join(d, "stats.h5"))
        r = run(d)
        path = os.path.join(d, "stats.h5")
        check(r.returncode == 3, f"{name}: exit {r.returncode} (want 3)")
        check(path in r.stderr, f"{name}: message names the file: {r.stderr!r}")
        check("Traceback" not in r.stderr and "Traceback" not in r.stdout, f"{name}: no traceback: {r.stderr!r}")
        for w in words:
            check(w in r.stderr, f"{name}: message says '{w}': {r.stderr!r}")
        check(not os.path.exists(os.path.join(d, "report.md")), f"{name}: no report written")

    def garbage(p):
        with open(p, "wb") as fh:
            fh.write(os.urandom(4096))

    def truncated(p):
        with open(stats, "rb") as fh:
            b = fh.read()
        with open(p, "wb") as fh:
            fh.write(b[: len(b) // 2])

    def foreign(p):
        with h5py.File(p, "w") as f:
            f.attrs["schema"] = utf8("granflow.trajectories")
            f.attrs["schema_version"] = np.int64(1)

    def newer(p):
        shutil.copy(stats, p)
        with h5py.File(p, "r+") as f:
            f.attrs["schema_version"] = np.int64(2)

    refused("garbage", garbage, ["not an HDF5 file"])
    refused("truncated", truncated, ["truncated"])
    refused("foreign", foreign, ["granflow.trajectories", "granflow.stats"])
    refused("newer", newer, ["schema_version 2", "upgrade granflow"])
    refused("missing", lambda p: None, ["does not exist"])
    r = run(good, "--format", "gif")
    check(r.returncode == 2 and "allowed png, svg, pdf" in r.stderr, f"bad --format refused: {r.stderr!r}")
    print(f"test_plot: full report in {elapsed:.1f} s")
    return finish()


def figure_checks(stats):
    """The figures as objects (the plot script imported): the configured wave band shaded in Fig. 9, the
    fitted layers and a visible ±1σ band in Fig. 4, a x10^n multiplier instead of 0.000ddd tick labels on
    every linear axis, legends inside the figure that leave the panels the full width."""
    sys.path.insert(0, os.path.dirname(SCRIPT))
    import granflow_plot as gp
    import matplotlib.pyplot as plt

    meta, tables = gp.load(stats)
    inputs = gp.make_inputs(meta, tables)

    # Fig. 9: the band read from the spectrum table (sim: 0.2-0.8 /tau), the paper's where none is stored.
    fig, cap, _ = gp.fig_spectrum(inputs)
    bands = []
    for ax in fig.axes:
        for p in ax.patches:
            if p.get_gid() == "wave-band":
                xy = np.asarray(p.get_xy())
                bands.append((round(float(xy[:, 0].min()), 9), round(float(xy[:, 0].max()), 9)))
    check(bands == [(0.2, 0.8), (0.1, 0.5)], f"Fig. 9 shades the configured wave bands: {bands}")
    check("0.2–0.8 /τ (periods 1.25–5 τ)" in cap, f"Fig. 9 caption names the band: {cap}")
    plt.close(fig)

    # Fig. 4: a dotted line at each fitted layer (the layers table's y), the ±1σ band visible (its height at
    # least 1 % of the axis at the layer peaks, opacity >= 0.3).
    fig, cap, _ = gp.fig_density(inputs)
    ax = fig.axes[0]
    fitted = sorted(float(l.get_xdata()[0]) for l in ax.lines if str(l.get_gid()).startswith("fitted-layer-sim-"))
    check(fitted == sorted(LAYERS_Y), f"Fig. 4 marks the fitted layers: {fitted}")
    check("fitted" in cap, f"Fig. 4 caption: {cap}")
    lo, hi = ax.get_ylim()
    heights = []
    for c in ax.collections:
        for path in c.get_paths():
            v = path.vertices
            near = np.abs(v[:, 0] - LAYERS_Y[0]) < 0.02
            if near.any():
                heights.append((float(v[near, 1].max() - v[near, 1].min()) / (hi - lo), c.get_alpha() or 1.0))
    check(heights and max(h for h, _ in heights) > 0.01 and max(a for _, a in heights) >= 0.3,
          f"Fig. 4's ±1σ band is visible (height / axis, alpha at y_1): {heights}")
    plt.close(fig)

    # Every figure: no tick label 0.000ddd (a x10^n offset instead; Fig. 14's D ~ 4e-3 shows one), and the
    # legends inside the figure, the panels spanning at least 85 % of its width.
    zeros = re.compile(r"^[−-]?0\.00\d")
    offsets = {}
    for name, title, fn in gp.FIGURES:
        try:
            fig, _, _ = fn(inputs)
        except gp.Skip:
            continue
        fig.canvas.draw()
        fb = fig.bbox
        for ax in fig.axes:
            for which, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
                if axis.get_scale() != "linear":
                    continue
                bad = [t.get_text() for t in axis.get_ticklabels() if zeros.match(t.get_text())]
                check(not bad, f"{name}: {which} tick labels without a multiplier: {bad}")
                off = axis.get_offset_text().get_text()
                if off:
                    offsets[(name, which)] = off
        for leg in fig.legends + [a.get_legend() for a in fig.axes if a.get_legend() is not None]:
            b = leg.get_window_extent()
            check(b.x0 >= fb.x0 - 1 and b.x1 <= fb.x1 + 1 and b.y0 >= fb.y0 - 1 and b.y1 <= fb.y1 + 1,
                  f"{name}: legend inside the figure ({b} in {fb})")
        right = max(a.get_position().x1 for a in fig.axes)
        check(right >= 0.85, f"{name}: the panels span {right:.2f} of the width (a legend beside them?)")
        plt.close(fig)
    check(any(n == "fig14_diffusion" and re.search(r"10\^\{[−-]3\}", o) for (n, _), o in offsets.items()),
          f"Fig. 14's D axis has a x10^-3 multiplier: {offsets}")


def finish():
    if failures:
        for f in failures:
            print("FAIL:", f)
        print(f"test_plot: {len(failures)} failures")
        return 1
    print("test_plot: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
