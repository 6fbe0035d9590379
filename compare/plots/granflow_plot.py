#!/usr/bin/python3
"""Figures and a report from a granflow statistics file.

    python3 granflow_plot.py DIR [--format png,svg]

Reads DIR/stats.h5 only (schema granflow.stats v1, data-schemas/stats.md) and writes DIR/figures/<name>.<fmt>
for every figure of Rycroft, Orpe & Kudrolli (PRE 2009) whose tables exist, and DIR/report.md: the figures,
a table of headline numbers (value ± error per input, the paper's value beside it) and what was unavailable
and why. Experiment (and rendered) inputs are drawn as symbols with error bars, simulations as lines with a
shaded one-sigma band; layers 1-4 are black squares, red circles, green triangles and blue diamonds as in the
paper. Needs h5py, numpy and matplotlib (Agg backend) only.

Exit status: 0 when every figure that had data was drawn; 3 when stats.h5 cannot be read (the message names
the file); 2 on bad arguments; 1 when a figure failed to draw (the others and the report are still written).
"""
import argparse
import math
import multiprocessing
import os
import re
import sys

import numpy as np

try:
    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patches
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import ScalarFormatter
except ImportError as e:  # pragma: no cover - a broken installation
    sys.stderr.write(f"granflow_plot: error: {e} (needs python3-h5py, python3-numpy, python3-matplotlib)\n")
    sys.exit(1)

SCHEMA = "granflow.stats"
SCHEMA_VERSION = 1

# The paper's numbers (Rycroft, Orpe & Kudrolli 2009, Sec. III A-B).
PAPER_LAYERS_FLOWING = [1.41, 2.30, 3.18, 4.03]  # d, Gaussian fits to n(y), 300 < t < 900 tau
PAPER_LAYERS_STATIC = [1.35, 2.18, 3.00, 3.80]  # d, the static initial packing
PAPER_LAYER_VELOCITIES = [-0.0372, -0.0617, -0.0718, -0.0756]  # d/tau, 300 < t < 900 tau
PAPER_TOP_INTERCEPT, PAPER_TOP_SLOPE = 163.0, -0.0584  # x_top = 163 d - 0.0584 t (d/tau)
# Default wave and noise bands of the spectra (stats.md): paper modes 10-50 and 150-400 of 10^4 frames 0.01 tau
# apart, i.e. periods 2-10 tau (0.1-0.5 /tau) and 1.5-4 /tau.
BAND_LO, BAND_HI, NOISE_LO, NOISE_HI = 0.1, 0.5, 1.5, 4.0

# Layers 1-4 as in the paper's figures: black squares, red circles, green triangles, blue diamonds.
LAYER_STYLE = {1: ("black", "s"), 2: ("red", "o"), 3: ("#00a000", "^"), 4: ("blue", "D")}
EXTRA_LAYER_STYLE = [("#8c564b", "v"), ("#9467bd", "p"), ("#ff7f0e", "h"), ("#17becf", "*")]
SIM_LINESTYLES = ["-", "--", ":", "-."]
EXP_FILLS = ["full", "none", "left", "bottom"]
# Inputs in figures without layers: simulations in colours, experiments in black and greys.
SIM_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]
EXP_COLOURS = ["black", "#555555", "#888888", "#aaaaaa"]
EXP_MARKERS = ["o", "s", "^", "D"]
COMPONENTS = ("x", "y", "z")
COMPONENT_COLOURS = {"x": "black", "y": "red", "z": "blue"}
# Opacity of a simulation's shaded one-sigma band (0.22 was lost against the line at the sizes of n(y)).
BAND_ALPHA = 0.35
# n(y) below this (d) is the frozen wall's peak (the paper's at 0.5 d).
WALL_PEAK_BELOW = 0.9
# Linear axes write numbers below 10^-3 or from 10^4 with a common x10^n multiplier (0.0004 -> 4 x10^-4):
# ScalarFormatter's power limits.
POWER_LIMITS = (-3, 4)


class StatsError(Exception):
    """stats.h5 cannot be used: the message says why."""


def text(v):
    """Schema v1 strings are fixed-length UTF-8: h5py returns them as bytes."""
    if isinstance(v, (bytes, np.bytes_)):
        return v.decode("utf-8", errors="replace")
    if isinstance(v, np.ndarray) and v.dtype.kind in "SUO":
        return [text(x) for x in v.tolist()]
    if isinstance(v, str):
        return v
    return v


class Table:
    def __init__(self, path):
        self.path = path
        self.description = ""
        self.available = True
        self.reason = ""
        self.columns = {}  # name -> float64 array, in file order
        self.units = {}
        self.text = {}
        self.numbers = {}

    def col(self, name):
        return self.columns.get(name)

    def has(self, name):
        c = self.columns.get(name)
        return c is not None and c.size > 0 and np.any(np.isfinite(c))

    def err(self, name):
        return self.columns.get(name + "_err")

    def unit(self, name):
        return self.units.get(name, "")

    def number(self, name):
        v = self.numbers.get(name)
        return float(v) if v is not None else math.nan


def load(path):
    """Reads every table of stats.h5: (metadata dict, {path: Table}). Raises StatsError."""
    if not os.path.exists(path):
        raise StatsError("does not exist (run `granflow compare ... --out DIR` first)")
    if os.path.isdir(path):
        raise StatsError("is a directory, not a stats file")
    try:
        is_h5 = h5py.is_hdf5(path)
    except Exception as e:  # unreadable
        raise StatsError(f"cannot be read: {e}")
    if not is_h5:
        raise StatsError("is not an HDF5 file (no HDF5 signature); expected a granflow.stats file")
    try:
        f = h5py.File(path, "r")
    except Exception as e:
        msg = str(e)
        if "truncated" in msg:
            raise StatsError(f"is truncated ({msg}); rerun granflow compare")
        raise StatsError(f"cannot be opened as HDF5 ({msg})")
    try:
        with f:
            return read_open(f)
    except StatsError:
        raise
    except Exception as e:  # a damaged file can fail anywhere inside h5py
        raise StatsError(f"is damaged: {type(e).__name__}: {e}")


LOAD_TIMEOUT_S = 300


def _load_child(path, conn):
    try:
        conn.send(("ok", load(path)))
    except StatsError as e:
        conn.send(("error", str(e)))
    except BaseException as e:  # noqa: B902 - whatever happens, the parent gets a message
        conn.send(("error", f"cannot be read: {type(e).__name__}: {e}"))
    finally:
        conn.close()


def load_isolated(path):
    """load() in a child process: HDF5 1.10 can crash (segfault) on a damaged file, and a crash must become a
    message naming the file, not a dead interpreter."""
    try:
        ctx = multiprocessing.get_context("fork")
    except ValueError:  # no fork on this platform: read in-process
        return load(path)
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_load_child, args=(path, send))
    child.start()
    send.close()
    try:
        msg = recv.recv() if recv.poll(LOAD_TIMEOUT_S) else "timeout"
    except EOFError:
        msg = None
    if msg == "timeout":
        child.kill()
        child.join()
        raise StatsError(f"could not be read within {LOAD_TIMEOUT_S} s (damaged?)")
    child.join()
    if msg is None:
        raise StatsError(f"is damaged: the HDF5 library crashed reading it (child exit status {child.exitcode})")
    kind, payload = msg
    if kind == "error":
        raise StatsError(payload)
    return payload


def read_open(f):
    a = f.attrs
    if "schema" not in a:
        raise StatsError(f"has no 'schema' attribute (expected {SCHEMA}: is this a granflow stats file?)")
    schema = text(a["schema"])
    if schema != SCHEMA:
        raise StatsError(f"has schema '{schema}', expected {SCHEMA} (another kind of file)")
    version = int(a["schema_version"]) if "schema_version" in a else 0
    if version > SCHEMA_VERSION:
        raise StatsError(f"has schema_version {version}; this script reads up to {SCHEMA_VERSION} (upgrade granflow)")
    if version < 1:
        raise StatsError("has no valid schema_version")
    meta = {}
    for k in ("software_version", "created_utc", "configuration"):
        meta[k] = text(a[k]) if k in a else ""
    meta["inputs"] = [text(x) for x in a["inputs"]] if "inputs" in a else []
    meta["labels"] = [text(x) for x in a["labels"]] if "labels" in a else []
    if len(meta["labels"]) != len(meta["inputs"]):
        raise StatsError(f"has {len(meta['labels'])} labels for {len(meta['inputs'])} inputs")

    groups = []

    def visit(name, obj):
        if isinstance(obj, h5py.Group) and "available" in obj.attrs:
            groups.append(name)

    f.visititems(visit)
    tables = {}
    for name in sorted(groups):
        g = f[name]
        t = Table(name)
        ga = g.attrs
        t.description = text(ga["description"]) if "description" in ga else ""
        av = ga["available"]
        t.available = int(av) == 1
        t.reason = text(ga["unavailable_reason"]) if "unavailable_reason" in ga else ""
        for k in ga:
            if k in ("description", "available", "unavailable_reason", "columns"):
                continue
            v = ga[k]
            if isinstance(v, (bytes, np.bytes_, str)):
                t.text[k] = text(v)
            elif np.ndim(v) == 0 and np.issubdtype(np.asarray(v).dtype, np.number):
                t.numbers[k] = float(v)
        order = [text(x) for x in ga["columns"]] if "columns" in ga else [k for k in g if isinstance(g[k], h5py.Dataset)]
        for c in order:
            if c not in g:
                raise StatsError(f"table {name}: column {c} is listed but missing")
            d = g[c]
            if not isinstance(d, h5py.Dataset) or d.ndim != 1:
                raise StatsError(f"table {name}: column {c} is not a 1-D dataset")
            t.columns[c] = np.asarray(d[...], dtype=np.float64)
            t.units[c] = text(d.attrs["unit"]) if "unit" in d.attrs else ""
        lengths = {c: v.size for c, v in t.columns.items()}
        if len(set(lengths.values())) > 1:
            raise StatsError(f"table {name}: columns of unequal lengths {lengths}")
        tables[name] = t
    return meta, tables


# ---------------------------------------------------------------------------------------------------------
# Inputs and styles


class Input:
    def __init__(self, label, index, tables, path_hint):
        self.label = label
        self.index = index
        self.tables = tables  # {relative path under inputs/<label>/: Table}
        s = tables.get("summary")
        self.summary = s
        self.source = s.text.get("source", "unknown") if s else "unknown"
        self.axes = s.text.get("measured_axes", "") if s else ""
        self.path = (s.text.get("path", "") if s else "") or path_hint
        self.kind = "experiment" if self.source in ("experiment", "rendered") else "simulation"
        self.k = 0  # index among inputs of the same kind (set by the caller)

    def table(self, rel):
        """The available table at inputs/<label>/<rel>, or None."""
        t = self.tables.get(rel)
        return t if t is not None and t.available else None

    def layers(self, leaf):
        """{layer number: available table layer<i>/<leaf>}."""
        out = {}
        for rel, t in self.tables.items():
            m = re.fullmatch(r"layer(\d+)/" + re.escape(leaf), rel)
            if m and t.available:
                out[int(m.group(1))] = t
        return dict(sorted(out.items()))

    def name(self):
        what = "symbols with error bars" if self.kind == "experiment" else "lines, shaded ±1σ"
        axes = f", {self.axes}" if self.axes and self.axes != "xyz" else ""
        return f"{self.label} ({self.source}{axes}; {what})"


def layer_style(i):
    if i in LAYER_STYLE:
        return LAYER_STYLE[i]
    return EXTRA_LAYER_STYLE[(i - 5) % len(EXTRA_LAYER_STYLE)]


def input_colour(inp):
    if inp.kind == "experiment":
        return EXP_COLOURS[inp.k % len(EXP_COLOURS)]
    return SIM_COLOURS[inp.k % len(SIM_COLOURS)]


UNIT_PRETTY = {
    "tau": "τ",
    "d/tau": "d/τ",
    "1/tau": "1/τ",
    "d^2": "d²",
    "d^2/tau": "d²/τ",
    "1/d^3": "d⁻³",
    "1/d": "1/d",
    "1": "",
}


def pretty_unit(u):
    if u in UNIT_PRETTY:
        return UNIT_PRETTY[u]
    return u.replace("tau", "τ").replace("^2", "²").replace("^3", "³")


def axis_label(symbol, unit):
    u = pretty_unit(unit)
    return f"{symbol} ({u})" if u else symbol


def finite_or_nan(a):
    a = np.asarray(a, dtype=float)
    return np.where(np.isfinite(a), a, np.nan)


def draw(ax, inp, x, y, err=None, colour="black", marker="o", log_y=False, label=None, lw=1.4):
    """Experiment: symbols with error bars; simulation: a line with a shaded one-sigma band."""
    x = finite_or_nan(x)
    y = finite_or_nan(y)
    e = finite_or_nan(err) if err is not None else None
    if log_y:
        y = np.where(y > 0, y, np.nan)
    ok = np.isfinite(x) & np.isfinite(y)
    if not np.any(ok):
        return False
    if not hasattr(ax, "granflow_y"):
        ax.granflow_y = []
    ax.granflow_y.append(y[ok])
    if inp.kind == "experiment":
        n = int(np.sum(ok))
        every = max(1, n // 60)  # at most ~60 symbols per curve
        fill = EXP_FILLS[inp.k % len(EXP_FILLS)]
        kw = dict(fmt=marker, color=colour, ms=4.0, mew=0.9, fillstyle=fill, capsize=1.5, elinewidth=0.7,
                  markevery=every, errorevery=every, label=label, zorder=3)
        if fill == "none":
            kw["mfc"] = "none"
        if every > 1:  # a long series: the line too, faintly, so that no point is hidden
            ax.plot(x, y, "-", color=colour, lw=0.5, alpha=0.5, zorder=2)
        ax.errorbar(x, y, yerr=e if e is not None else None, **kw)
    else:
        ls = SIM_LINESTYLES[inp.k % len(SIM_LINESTYLES)]
        ax.plot(x, y, ls, color=colour, lw=lw, label=label, zorder=2)
        if e is not None and np.any(np.isfinite(e)):
            lo, hi = y - e, y + e
            if log_y:
                lo = np.where(lo > 0, lo, np.nan)
            ax.fill_between(x, lo, hi, color=colour, alpha=BAND_ALPHA, lw=0, zorder=1)
    return True


def fit_log_ylim(ax, decades=6.0):
    """Log axes: limits from the drawn values (not from error bars reaching zero), at most `decades` below
    the largest value."""
    ys = np.concatenate(getattr(ax, "granflow_y", [np.array([])]))
    ys = ys[np.isfinite(ys) & (ys > 0)]
    if ys.size == 0:
        return
    top = float(np.max(ys))
    bottom = max(float(np.min(ys)), top * 10.0 ** (-decades))
    ax.set_ylim(bottom / 2.0, top * 2.0)


def layer_handles(layers):
    return [Line2D([], [], color=layer_style(i)[0], marker=layer_style(i)[1], ls="-", lw=1.0, ms=5,
                   label=f"layer {i}") for i in sorted(layers)]


def input_handles(inputs, coloured=False):
    hs = []
    for inp in inputs:
        c = input_colour(inp) if coloured else "dimgray"
        if inp.kind == "experiment":
            hs.append(Line2D([], [], color=c, marker=EXP_MARKERS[inp.k % len(EXP_MARKERS)] if coloured else "o",
                             ls="none", ms=5, fillstyle=EXP_FILLS[inp.k % len(EXP_FILLS)], label=inp.name()))
        else:
            hs.append(Line2D([], [], color=c, ls=SIM_LINESTYLES[inp.k % len(SIM_LINESTYLES)], lw=1.6,
                             label=inp.name()))
    return hs


def style_axes(ax, log_x=False, log_y=False):
    if log_x:
        ax.set_xscale("log")
    if log_y:
        ax.set_yscale("log")
    for axis, log in ((ax.xaxis, log_x), (ax.yaxis, log_y)):
        if not log:  # small or large numbers with a x10^n offset, not 0.00040
            f = ScalarFormatter(useMathText=True)
            f.set_powerlimits(POWER_LIMITS)
            axis.set_major_formatter(f)
    ax.grid(True, which="major", color="0.85", lw=0.6)
    if log_x or log_y:
        ax.grid(True, which="minor", color="0.93", lw=0.4)
    ax.set_axisbelow(True)
    ax.tick_params(direction="in", which="both", top=True, right=True)


LEGEND_ROW_INCH = 0.2  # height of one legend row at fontsize "small" (10 pt fonts)


def outside_legend(fig, handles):
    """The legend below the panels, inside the figure, in as many columns as the width holds (layers, then
    which input is which); the figure grows by the legend's rows, so the panels keep their size and the full
    width (a legend to the right took up to a third of it)."""
    n = len(handles)
    if n == 0:
        fig.tight_layout()
        return
    w, h = fig.get_size_inches()
    longest = max(len(getattr(hd, "get_label", lambda: "")() or "") for hd in handles)
    per = 0.45 + 0.065 * longest  # inch per entry: the symbol and the text at fontsize "small"
    ncol = max(1, min(n, int(w // per)))
    rows = math.ceil(n / ncol)
    band = LEGEND_ROW_INCH * rows + 0.12
    fig.set_size_inches(w, h + band)
    fig.tight_layout(rect=(0, band / (h + band), 1, 1))
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=ncol, fontsize="small",
               frameon=False, columnspacing=1.2, handlelength=1.8, borderaxespad=0.2)


# ---------------------------------------------------------------------------------------------------------
# Figures: each returns (fig, caption, [labels drawn]) or raises Skip(reason).


class Skip(Exception):
    pass


def need(found, what):
    if not found:
        raise Skip(f"no input has an available {what} table")


def fig_velocity_profile(inputs):
    data = [(i, i.table("velocity_profile")) for i in inputs]
    data = [(i, t) for i, t in data if t is not None and t.has("vx")]
    need(data, "velocity_profile")
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    unit = data[0][1].unit("vx")
    for k, (inp, t) in enumerate(data):
        draw(ax, inp, t.col("y"), t.col("vx"), t.err("vx"), colour=input_colour(inp),
             marker=EXP_MARKERS[inp.k % len(EXP_MARKERS)])
    style_axes(ax)
    ax.set_xlabel("y (d)")
    norm = data[0][1].text.get("normalisation", "none")
    ax.set_ylabel(axis_label("$v_x$", unit) if unit != "1" else "$v_x$ (normalised)")
    ax.set_title("Velocity profile across the cell (Fig. 3a)", fontsize="medium")
    outside_legend(fig, input_handles([i for i, _ in data], coloured=True))
    region = data[0][1].text.get("region", "")
    cap = f"Vertical velocity v_x against y{(' in ' + region) if region else ''}; normalisation: {norm}."
    return fig, cap, [i.label for i, _ in data]


def fig_layer_profile(inputs, leaf, comp, title):
    data = [(i, i.layers(leaf)) for i in inputs]
    data = [(i, {n: t for n, t in ls.items() if t.has(comp)}) for i, ls in data]
    data = [(i, ls) for i, ls in data if ls]
    need(data, f"layer<i>/{leaf}")
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    layers = set()
    unit = ""
    for inp, ls in data:
        for n, t in ls.items():
            c, m = layer_style(n)
            draw(ax, inp, t.col("z"), t.col(comp), t.err(comp), colour=c, marker=m)
            layers.add(n)
            unit = t.unit(comp)
    style_axes(ax)
    ax.set_xlabel("z (d)")
    sym = "$v_z$" if comp == "vz" else "$v_x$"
    ax.set_ylabel(axis_label(sym, unit) if unit != "1" else f"{sym} (normalised)")
    ax.set_title(title, fontsize="medium")
    outside_legend(fig, layer_handles(layers) + input_handles([i for i, _ in data]))
    cap = f"{'v_z' if comp == 'vz' else 'v_x'} against z within each layer |y - y_i| < 0.3 d."
    return fig, cap, [i.label for i, _ in data]


def fig_density(inputs):
    data = [(i, i.table("density")) for i in inputs]
    data = [(i, t) for i, t in data if t is not None and t.has("n")]
    need(data, "density")
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for inp, t in data:
        draw(ax, inp, t.col("y"), t.col("n"), t.err("n"), colour=input_colour(inp),
             marker=EXP_MARKERS[inp.k % len(EXP_MARKERS)], lw=0.8)
    for y in PAPER_LAYERS_FLOWING:
        ax.axvline(y, color="0.6", ls="--", lw=0.7, zorder=0)
    # The layers fitted to each input's n(y) (layers table, column y), in the input's colour, numbered.
    hs = input_handles([i for i, _ in data], coloured=True)
    hs.append(Line2D([], [], color="0.6", ls="--", lw=0.7, label="paper's flowing layers y_1..y_4"))
    fitted_any = False
    for inp, _ in data:
        fitted = fitted_layers(inp)
        if not fitted:
            continue
        c = input_colour(inp)
        for n, y, e in fitted:
            ax.axvline(y, color=c, ls=":", lw=1.1, zorder=1, gid=f"fitted-layer-{inp.label}-{n}")
            if e is not None and math.isfinite(e) and e > 0:
                ax.axvspan(y - e, y + e, color=c, alpha=0.25, lw=0, zorder=0)
            ax.annotate(f"$y_{n}$", xy=(y, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                        textcoords="offset points", fontsize="small", color=c)
        hs.append(Line2D([], [], color=c, ls=":", lw=1.1, label=f"{inp.label}: fitted layers y_i (± 1σ)"))
        fitted_any = True
    # The frozen wall's peak (y < 0.9 d) is ~10 times the layers': the axis is scaled to the layers, where
    # the ±1σ band shows, and the wall peak is marked off scale with its value.
    wall_note = ""
    ys = np.concatenate([finite_or_nan(t.col("y")) for _, t in data])
    ns = np.concatenate([finite_or_nan(t.col("n")) for _, t in data])
    es = np.concatenate([finite_or_nan(t.err("n")) if t.err("n") is not None else 0 * finite_or_nan(t.col("n"))
                         for _, t in data])
    beyond = (ys >= WALL_PEAK_BELOW) & np.isfinite(ns)
    if np.any(beyond) and np.nanmax(ns) > 1.6 * np.nanmax(ns[beyond]):
        top = float(np.nanmax(ns[beyond] + np.where(np.isfinite(es[beyond]), es[beyond], 0)))
        ax.set_ylim(0, 1.25 * top)
        k = int(np.nanargmax(np.where(np.isfinite(ns), ns, -np.inf)))
        ax.annotate(f"wall peak n = {ns[k]:.3g} (off scale)", xy=(ys[k], 1.0), xycoords=("data", "axes fraction"),
                    xytext=(4, -24), textcoords="offset points", fontsize="small", color="0.3")
        wall_note = f"; the frozen wall's peak at y = {ys[k]:.2g} d (n = {ns[k]:.3g}) is off scale"
    style_axes(ax)
    ax.set_xlabel("y (d)")
    ax.set_ylabel(axis_label("$n$", data[0][1].unit("n")))
    ax.set_title("Number density across the cell (Fig. 4)", fontsize="medium")
    outside_legend(fig, hs)
    w = data[0][1].text.get("weighting", "number")
    return fig, f"Number density of particle centres n(y) ({w} weighting), shaded: ±1σ; dashed: the paper's " \
                f"layer positions{'; dotted: the layers fitted to each input' if fitted_any else ''}{wall_note}.", \
        [i.label for i, _ in data]


def fitted_layers(inp):
    """[(layer, y, y_err)] fitted to this input's n(y): the layers table's y column (stats.md), only when
    present (an input whose fit resolved no layer has none)."""
    t = inp.table("layers")
    if t is None or not t.has("y"):
        return []
    y = t.col("y")
    e = t.err("y")
    rows = t.col("layer").astype(int) if t.has("layer") else np.arange(1, y.size + 1)
    return [(int(n), float(v), float(e[k]) if e is not None else None)
            for k, (n, v) in enumerate(zip(rows, y)) if math.isfinite(float(v))]


def fig_background(inputs):
    data = [(i, i.layers("background")) for i in inputs]
    data = [(i, ls) for i, ls in data if any(t.has(c) for t in ls.values() for c in ("vx", "vy", "vz"))]
    need(data, "layer<i>/background")
    comps = [c for c in ("vx", "vy", "vz") if any(t.has(c) for _, ls in data for t in ls.values())]
    # One column per input (the paper's Fig. 5 for simulation, Fig. 7 for experiment), one row per component.
    fig, axes = plt.subplots(len(comps), len(data), figsize=(5.2 * len(data) + 0.8, 2.3 * len(comps) + 0.7),
                             sharex="col", squeeze=False)
    layers = set()
    for col, (inp, ls) in enumerate(data):
        for r, comp in enumerate(comps):
            ax = axes[r][col]
            unit = "d/tau"
            drawn = False
            for n, t in ls.items():
                if t.has(comp):
                    c, m = layer_style(n)
                    drawn |= draw(ax, inp, t.col("t"), t.col(comp), None, colour=c, marker=m, lw=0.7)
                    layers.add(n)
                    unit = t.unit(comp)
            style_axes(ax)
            if not drawn:
                ax.text(0.5, 0.5, f"{comp[1]} not measured", transform=ax.transAxes, ha="center", va="center",
                        color="0.4")
                ax.set_yticks([])
            if col == 0 or not drawn:
                ax.set_ylabel(axis_label(f"$v_{comp[1]}$", unit))
        axes[0][col].set_title(f"{inp.label} ({inp.source})", fontsize="medium")
        axes[-1][col].set_xlabel("t (τ)")
    fig.suptitle("Background velocity per frame in each layer (Figs. 5, 7, 8a)", fontsize="medium")
    fig.tight_layout()
    outside_legend(fig, layer_handles(layers) + input_handles([i for i, _ in data]))
    has_err = any(t.err(c) is not None for _, ls in data for t in ls.values() for c in comps)
    cap = "Mean velocity of each layer's particles between successive frames" + \
        (" (the per-frame sampling errors in the file are not drawn)." if has_err else ".")
    return fig, cap, [i.label for i, _ in data]


def spectrum_table(inp):
    """The layer's spectrum for Fig. 9: layer 3 as in the paper (else the highest layer), segment-averaged
    (with errors) when present. Returns (layer, table) or None."""
    for leaf in ("spectrum_averaged", "spectrum"):
        ls = inp.layers(leaf)
        ls = {n: t for n, t in ls.items() if any(t.has(c) for c in ("vx", "vy", "vz"))}
        if ls:
            n = 3 if 3 in ls else max(ls)
            return n, ls[n]
    return None


def fig_spectrum(inputs):
    data = [(i, spectrum_table(i)) for i in inputs]
    data = [(i, s) for i, s in data if s is not None]
    need(data, "layer<i>/spectrum")
    # One y scale for all inputs, so that their wave bands compare at a glance (the paper's Fig. 9 a-c).
    fig, axes = plt.subplots(len(data), 1, figsize=(7.2, 2.8 * len(data) + 0.6), squeeze=False, sharey=True)
    bands = []
    for r, (inp, (n, t)) in enumerate(data):
        ax = axes[r][0]
        f = t.col("frequency")
        fmax = np.nanmax(f) if f is not None and f.size else 1.0
        upto = min(fmax, 4.0)  # the paper's first 400 modes of 10^4 frames 0.01 tau apart
        keep = (f > 0) & (f <= upto)
        for c in COMPONENTS:
            name = "v" + c
            if t.has(name):
                e = t.err(name)
                draw(ax, inp, f[keep], t.col(name)[keep], e[keep] if e is not None else None,
                     colour=COMPONENT_COLOURS[c], marker="o", lw=0.9, label=f"|V_k| of v_{c}")
        lo, hi = wave_band(t)
        bands.append((lo, hi))
        ax.axvspan(lo, hi, color="orange", alpha=0.12, lw=0, zorder=0, gid="wave-band")
        style_axes(ax)
        ax.set_xlim(0, upto)
        ax.set_ylabel(axis_label("$|V_k|$", t.unit("vx") or t.unit("vz")))
        which = "segment-averaged" if t.path.endswith("_averaged") else "single"
        ax.set_title(f"{inp.label}: layer {n}, {which} spectrum (Fig. 9)", fontsize="medium")
    axes[-1][0].set_xlabel("frequency k/(N Δt) (1/τ)")
    hs = [Line2D([], [], color=COMPONENT_COLOURS[c], lw=1.2, label=f"$|V_k|$ of $v_{c}$") for c in COMPONENTS]
    shown = sorted(set(bands))
    words = "; ".join(band_words(lo, hi) for lo, hi in shown)
    hs.append(matplotlib.patches.Patch(color="orange", alpha=0.25, label=f"wave band {words}"))
    outside_legend(fig, hs + input_handles([i for i, _ in data]))
    return fig, "Magnitudes of the discrete Fourier modes of the background velocity, layer 3 as in the paper " \
                f"(or the highest layer available); shaded: the configured wave band, {words}.", \
        [i.label for i, _ in data]


def wave_band(t):
    """The wave band (1/tau) the spectrum's table was analysed with (numbers band_lo, band_hi: compare's
    background.wave_band), else the paper's 0.1-0.5 /tau."""
    lo, hi = t.number("band_lo"), t.number("band_hi")
    if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
        return lo, hi
    return BAND_LO, BAND_HI


def band_words(lo, hi):
    periods = f"periods {1 / hi:.3g}–{1 / lo:.3g} τ" if lo > 0 else f"periods > {1 / hi:.3g} τ"
    return f"{lo:g}–{hi:g} /τ ({periods})"


def fig_strips(inputs):
    data = []
    for inp in inputs:
        strips = []
        for rel, t in inp.tables.items():
            m = re.fullmatch(r"strips/strip(\d+)", rel)
            if m and t.available and t.has("vx"):
                strips.append((int(m.group(1)), t))
        if strips:
            data.append((inp, sorted(strips, key=lambda s: s[0])))
    need(data, "strips/strip<j>")
    fig, axes = plt.subplots(len(data), 1, figsize=(7.2, 3.0 * len(data) + 0.6), squeeze=False)
    cmap = plt.get_cmap("viridis")
    for r, (inp, strips) in enumerate(data):
        ax = axes[r][0]
        js = [j for j, _ in strips]
        handles = []
        for j, t in strips:
            frac = 0.0 if len(js) == 1 else (j - js[0]) / (js[-1] - js[0])
            edge = j in (js[0], js[-1])
            lab = f"strip {j}: {t.number('x_lo'):g} < x < {t.number('x_hi'):g} d"
            x, y = finite_or_nan(t.col("t")), finite_or_nan(t.col("vx"))
            (h,) = ax.plot(x, y, color=cmap(0.9 * frac), lw=1.5 if edge else 0.6, alpha=1.0 if edge else 0.7,
                           label=lab, zorder=3 if edge else 2)
            if edge:
                handles.append(h)
        style_axes(ax)
        ax.set_ylabel(axis_label("$v_x$", strips[0][1].unit("vx")))
        ax.set_title(f"{inp.label} ({inp.source}): background velocity in horizontal strips (Fig. 8b)",
                     fontsize="medium")
        ax.legend(handles=handles, fontsize="small", loc="best", framealpha=0.85)
    axes[-1][0].set_xlabel("t (τ)")
    return fig, "Background v_x in horizontal strips from the orifice (bottom, dark) to the top (light); lowest " \
                "and highest strips drawn heavier.", [i.label for i, _ in data]


def pdf_column(t, c):
    """The PDF column of axis c: `p<c>` (stats.md) or `pdf_<c>` (also accepted); None when absent."""
    for name in ("p" + c, "pdf_" + c):
        if t.has(name):
            return name
    return None


def fig_pdf(inputs, suffix):
    data = [(i, i.layers("pdf_drop" + suffix)) for i in inputs]
    data = [(i, ls) for i, ls in data if any(pdf_column(t, c) for t in ls.values() for c in COMPONENTS)]
    need(data, f"layer<i>/pdf_drop{suffix}")
    comps = [c for c in COMPONENTS if any(pdf_column(t, c) for _, ls in data for t in ls.values())]
    fig, axes = plt.subplots(1, len(comps), figsize=(4.0 * len(comps), 3.8), squeeze=False)
    layers, drop = set(), math.nan
    for col, c in enumerate(comps):
        ax = axes[0][col]
        for inp, ls in data:
            for n, t in ls.items():
                name = pdf_column(t, c)
                if name:
                    lc, m = layer_style(n)
                    draw(ax, inp, t.col("displacement"), t.col(name), t.err(name), colour=lc, marker=m,
                         log_y=True, lw=1.1)
                    layers.add(n)
                    drop = t.number("drop")
                    unit = t.unit(name)
        style_axes(ax, log_y=True)
        fit_log_ylim(ax, 5.0)
        ax.set_xlabel(f"Δ{c} (d)")
        ax.set_ylabel(axis_label(f"$P(\\Delta {c})$", unit))
    d = f"{drop:g}" if math.isfinite(drop) else suffix
    fig.suptitle(f"Displacement PDFs after {d} d of mean drop", fontsize="medium")
    fig.tight_layout()
    outside_legend(fig, layer_handles(layers) + input_handles([i for i, _ in data]))
    return fig, f"Probability densities of the displacements (mean flow subtracted) after {d} d of mean drop, " \
                "semi-log.", [i.label for i, _ in data]


def fig_msd(inputs):
    data = [(i, i.layers("msd")) for i in inputs]
    data = [(i, ls) for i, ls in data if any(t.has("var_" + c) for t in ls.values() for c in COMPONENTS)]
    need(data, "layer<i>/msd")
    comps = [c for c in COMPONENTS if any(t.has("var_" + c) for _, ls in data for t in ls.values())]
    fig, axes = plt.subplots(1, len(comps), figsize=(4.0 * len(comps), 3.8), squeeze=False)
    layers = set()
    for col, c in enumerate(comps):
        ax = axes[0][col]
        xs = []
        for inp, ls in data:
            for n, t in ls.items():
                if not t.has("var_" + c):
                    continue
                x = t.col("drop") if t.has("drop") else t.col("lag")
                lc, m = layer_style(n)
                draw(ax, inp, np.where(x > 0, x, np.nan), t.col("var_" + c), t.err("var_" + c), colour=lc,
                     marker=m, log_y=True, lw=1.1)
                layers.add(n)
                unit = t.unit("var_" + c)
                xs.append(x[np.isfinite(x) & (x > 0)])
        style_axes(ax, log_x=True, log_y=True)
        fit_log_ylim(ax, 8.0)
        xs = np.concatenate(xs) if xs else np.array([])
        if xs.size:  # a slope-one guide: normal diffusion
            lo, hi = np.min(xs), np.max(xs)
            ylo, yhi = ax.get_ylim()
            g = np.geomspace(lo, hi, 10)
            ax.plot(g, math.sqrt(ylo * yhi) * g / math.sqrt(lo * hi), color="0.55", ls=":", lw=1.0, zorder=0)
            ax.set_ylim(ylo, yhi)
        ax.set_xlabel("mean distance dropped (d)")
        ax.set_ylabel(axis_label(f"Var(Δ{c})", unit))
    fig.suptitle("Mean squared displacement against mean distance dropped (Fig. 13)", fontsize="medium")
    fig.tight_layout()
    hs = layer_handles(layers) + input_handles([i for i, _ in data])
    hs.append(Line2D([], [], color="0.55", ls=":", label="slope 1 (normal diffusion)"))
    outside_legend(fig, hs)
    return fig, "Var(Δ) against the mean distance dropped, log-log; dotted: slope one.", [i.label for i, _ in data]


def fig_diffusion(inputs):
    data = []
    for inp in inputs:
        rows = {}
        for n in range(1, 5):
            g = layer_cell(inp, "shear_rate", n)
            ds = {c: layer_cell(inp, c, n) for c in ("Dx", "Dz")}
            if g is not None and any(ds.values()):
                rows[n] = (g, ds)
        if rows:
            data.append((inp, rows))
    need(data, "layers table with shear_rate and Dx or Dz")
    fig, axes = plt.subplots(1, len(data), figsize=(4.4 * len(data) + 0.4, 3.9), squeeze=False)
    layers = set()
    unit = ""
    for col, (inp, rows) in enumerate(data):
        ax = axes[0][col]
        for n, (g, ds) in rows.items():
            lc, m = layer_style(n)
            for comp, fill in (("Dx", "full"), ("Dz", "none")):
                d = ds[comp]
                if d is None:
                    continue
                ax.errorbar([g.value], [d.value], xerr=[g.error] if g.error is not None else None,
                            yerr=[d.error] if d.error is not None else None, fmt=m, color=lc, ms=6, mew=1.0,
                            fillstyle=fill, mfc="none" if fill == "none" else lc, capsize=2, elinewidth=0.8)
                unit = d.unit
            layers.add(n)
        style_axes(ax)
        ax.set_xlabel("shear rate $\\dot\\gamma$ (1/τ)")
        ax.set_ylabel(axis_label("$D$", unit))
        ax.set_title(f"{inp.label} ({inp.source})", fontsize="medium")
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
    fig.suptitle("Diffusion constants against shear rate (Fig. 14)", fontsize="medium")
    fig.tight_layout()
    hs = layer_handles(layers)
    hs += [Line2D([], [], color="dimgray", marker="o", ls="none", label="$D_x$ (filled)"),
           Line2D([], [], color="dimgray", marker="o", mfc="none", ls="none", label="$D_z$ (open)")]
    outside_legend(fig, hs)
    return fig, "D_x (filled) and D_z (open) in the four layers against the layer's shear rate.", \
        [i.label for i, _ in data]


def fig_autocorrelation(inputs, log):
    data = [(i, i.layers("autocorrelation")) for i in inputs]
    data = [(i, ls) for i, ls in data if any(t.has("c" + c) for t in ls.values() for c in COMPONENTS)]
    need(data, "layer<i>/autocorrelation")
    comps = [c for c in COMPONENTS if any(t.has("c" + c) for _, ls in data for t in ls.values())]
    fig, axes = plt.subplots(1, len(comps), figsize=(4.0 * len(comps), 3.8), squeeze=False)
    layers = set()
    for col, c in enumerate(comps):
        ax = axes[0][col]
        for inp, ls in data:
            for n, t in ls.items():
                if not t.has("c" + c):
                    continue
                x = t.col("drop") if t.has("drop") else t.col("lag")
                lc, m = layer_style(n)
                draw(ax, inp, x, t.col("c" + c), t.err("c" + c), colour=lc, marker=m, log_y=log, lw=1.1)
                layers.add(n)
        style_axes(ax, log_y=log)
        if log:
            fit_log_ylim(ax, 3.0)
        if not log:
            ax.axhline(0, color="0.4", lw=0.7, zorder=0)
        ax.set_xlabel("mean distance dropped (d)")
        ax.set_ylabel(f"$C_{c}$" if not log else f"$C_{c}$ (positive values)")
    which = "semi-log (Fig. 16)" if log else "(Fig. 15)"
    fig.suptitle(f"Velocity autocorrelation against mean distance dropped {which}", fontsize="medium")
    fig.tight_layout()
    outside_legend(fig, layer_handles(layers) + input_handles([i for i, _ in data]))
    cap = "Product-moment correlation of velocity pairs against the mean drop between them"
    return fig, cap + (", semi-log (values <= 0 not shown)." if log else "."), [i.label for i, _ in data]


def fig_top_surface(inputs):
    data = [(i, i.table("top_surface")) for i in inputs]
    data = [(i, t) for i, t in data if t is not None and t.has("x_top")]
    need(data, "top_surface")
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    tmin, tmax = math.inf, -math.inf
    for inp, t in data:
        col = input_colour(inp)
        draw(ax, inp, t.col("t"), t.col("x_top"), None, colour=col, marker=EXP_MARKERS[inp.k % len(EXP_MARKERS)],
             lw=0.8)
        tt = finite_or_nan(t.col("t"))
        if np.any(np.isfinite(tt)):
            tmin, tmax = min(tmin, float(np.nanmin(tt))), max(tmax, float(np.nanmax(tt)))
        a, b = t.number("intercept"), t.number("slope")
        if math.isfinite(a) and math.isfinite(b) and np.any(np.isfinite(tt)):
            g = np.array([np.nanmin(tt), np.nanmax(tt)])
            ax.plot(g, a + b * g, color="black", lw=1.0, ls="-.", zorder=4)
    if tmax > tmin:  # the paper's line over the same times
        g = np.array([tmin, tmax])
        ax.plot(g, PAPER_TOP_INTERCEPT + PAPER_TOP_SLOPE * g, color="0.45", ls="--", lw=1.2, zorder=5)
    style_axes(ax)
    ax.set_xlabel("t (τ)")
    ax.set_ylabel("$x_{top}$ (d)")
    ax.set_title("Height of the top surface (Sec. III A)", fontsize="medium")
    hs = input_handles([i for i, _ in data], coloured=True)
    hs += [Line2D([], [], color="black", ls="-.", lw=1.0, label="fitted line (intercept + slope t)"),
           Line2D([], [], color="0.45", ls="--", lw=1.2, label="paper: 163 d − 0.0584 t")]
    outside_legend(fig, hs)
    return fig, "Top surface height with the fitted line and the paper's.", [i.label for i, _ in data]


FIGURES = [
    ("fig03a_velocity_profile", "Fig. 3(a): velocity profile v_x(y)", fig_velocity_profile),
    ("fig03b_velocity_z", "Fig. 3(b): v_z across z in each layer",
     lambda ins: fig_layer_profile(ins, "velocity_z", "vz", "$v_z$ across the window in each layer (Fig. 3b)")),
    ("fig03c_velocity_x", "Fig. 3(c): v_x across z in each layer",
     lambda ins: fig_layer_profile(ins, "velocity_x", "vx", "$v_x$ across the window in each layer (Fig. 3c)")),
    ("fig04_density", "Fig. 4: number density n(y)", fig_density),
    ("fig05_background", "Figs. 5, 7, 8(a): background velocity series", fig_background),
    ("fig08b_strips", "Fig. 8(b): background velocity in strips", fig_strips),
    ("fig09_spectrum", "Fig. 9: spectra of the background velocity", fig_spectrum),
    ("fig11_pdf_drop1", "Fig. 11: displacement PDFs after 1 d of drop", lambda ins: fig_pdf(ins, "1")),
    ("fig12_pdf_drop8", "Fig. 12: displacement PDFs after 8 d of drop", lambda ins: fig_pdf(ins, "8")),
    ("fig13_msd", "Fig. 13: mean squared displacement", fig_msd),
    ("fig14_diffusion", "Fig. 14: diffusion constants against shear rate", fig_diffusion),
    ("fig15_autocorrelation", "Fig. 15: velocity autocorrelation", lambda ins: fig_autocorrelation(ins, False)),
    ("fig16_autocorrelation_log", "Fig. 16: velocity autocorrelation, semi-log",
     lambda ins: fig_autocorrelation(ins, True)),
    ("top_surface", "Sec. III A: top surface height", fig_top_surface),
]


def other_pdf_figures(inputs):
    """pdf_drop<D> tables beyond D = 1 and 8 get their own figure."""
    suffixes = set()
    for inp in inputs:
        for rel in inp.tables:
            m = re.fullmatch(r"layer\d+/pdf_drop(.+)", rel)
            if m and m.group(1) not in ("1", "8"):
                suffixes.add(m.group(1))
    out = []
    for s in sorted(suffixes, key=lambda s: (float(s) if re.fullmatch(r"[0-9.]+", s) else math.inf, s)):
        safe = re.sub(r"[^0-9A-Za-z_.-]", "_", s)
        out.append((f"pdf_drop{safe}", f"Displacement PDFs after {s} d of drop", lambda ins, s=s: fig_pdf(ins, s)))
    return out


# ---------------------------------------------------------------------------------------------------------
# Headline numbers


def fmt_pm(v, e, unit):
    """'value ± error unit', the error to two significant digits and the value to the same decimal place."""
    u = pretty_unit(unit)
    u = (" " + u) if u else ""
    if v is None or not math.isfinite(v):
        return "—"
    if e is None or not math.isfinite(e) or e <= 0:
        return f"{v:.4g}{u} (no error)"
    dec = 1 - int(math.floor(math.log10(e)))
    if dec > 7 or abs(v) >= 1e6:
        return f"{v:.3e} ± {e:.2g}{u}"
    dec = max(dec, 0)
    return f"{v:.{dec}f} ± {e:.{dec}f}{u}"


class Cell:
    def __init__(self, value=None, error=None, unit="", note=""):
        self.value, self.error, self.unit, self.note = value, error, unit, note

    def __str__(self):
        if self.value is None:
            return self.note or "—"
        s = fmt_pm(self.value, self.error, self.unit)
        return s + (f" {self.note}" if self.note else "")


# Where a per-layer headline number lives when the layers table lacks its column: (table under layer<i>/,
# numeric attribute, unit) as the statistics' own tables write them.
LAYER_FALLBACKS = {
    "vx": ("background", "mean_vx", "d/tau"),
    "Dx": ("msd", "D_x", "d^2/tau"),
    "Dy": ("msd", "D_y", "d^2/tau"),
    "Dz": ("msd", "D_z", "d^2/tau"),
}


def layer_cell(inp, column, layer):
    """Layer `layer`'s value of `column` in inputs/<label>/layers (stats.md), else from the layer's own table
    (LAYER_FALLBACKS); None when neither has a finite value."""
    t = inp.table("layers")
    if t is not None and t.has(column):
        rows = t.col("layer").astype(int) if t.has("layer") else np.arange(1, t.col(column).size + 1)
        hit = np.nonzero(rows == layer)[0]
        if hit.size:
            r = hit[0]
            e = t.err(column)
            v = float(t.col(column)[r])
            if math.isfinite(v):
                return Cell(v, float(e[r]) if e is not None else None, t.unit(column))
    if column in LAYER_FALLBACKS:
        leaf, attr, unit = LAYER_FALLBACKS[column]
        return attr_cell(inp.layers(leaf).get(layer), attr, unit)
    return None


def position_cell(inp, layer):
    """The fitted layer position; else the centre the layer used (configured, or fitted to another input),
    marked as not fitted to this input."""
    c = layer_cell(inp, "y", layer)
    if c is not None:
        return c
    t = inp.table("layers")
    if t is None or not t.has("centre"):
        return None
    rows = t.col("layer").astype(int) if t.has("layer") else np.arange(1, t.col("centre").size + 1)
    hit = np.nonzero(rows == layer)[0]
    if not hit.size or not math.isfinite(float(t.col("centre")[hit[0]])):
        return None
    fit = inp.tables.get("layer_fit")
    why = "no layer resolved" if fit is not None and not fit.available and \
        (fit.reason or "").startswith("no layer resolved") else "not fitted here"
    return Cell(note=f"({float(t.col('centre')[hit[0]]):.2f} d used, {why})")


def ratio_cell(inp, layer):
    """v_i / v_4 with first-order error propagation as if the two errors were independent."""
    a, b = layer_cell(inp, "vx", layer), layer_cell(inp, "vx", 4)
    if a is None or b is None or b.value == 0:
        return None
    if layer == 4:
        return Cell(note="1 (reference)")
    r = a.value / b.value
    ea = a.error if a.error is not None and math.isfinite(a.error) else math.nan
    eb = b.error if b.error is not None and math.isfinite(b.error) else math.nan
    err = abs(r) * math.sqrt((ea / a.value) ** 2 + (eb / b.value) ** 2) if a.value != 0 else math.nan
    return Cell(r, err, "1")


def attr_cell(t, name, unit):
    if t is None:
        return None
    v = t.number(name)
    if not math.isfinite(v):
        return None
    e = t.number(name + "_err")
    return Cell(v, e if math.isfinite(e) else None, unit)


def decay_cell(inp, layer, comp):
    """Decay length of C_<comp> in d of drop: attribute decay_<c> (stats.md) or lambda_<c> (also accepted)."""
    t = inp.layers("autocorrelation").get(layer)
    for name in ("decay_" + comp, "lambda_" + comp):
        c = attr_cell(t, name, "d")
        if c is not None:
            return c
    return None


def band_ratio_cell(inp, layer, comp):
    """Wave band ratio: the table's band_ratio_<c> attribute, else mean |V_k| over the wave band / mean over
    the noise band, computed here from spectrum_averaged (errors propagated from its _err columns)."""
    t = inp.layers("spectrum_averaged").get(layer)
    if t is not None and math.isfinite(t.number("band_ratio_" + comp)):
        return attr_cell(t, "band_ratio_" + comp, "1")
    t = inp.layers("spectrum").get(layer)
    for name in ("band_ratio_" + comp, "band_ratio_full_" + comp):
        if t is not None and math.isfinite(t.number(name)):
            return attr_cell(t, name, "1")
    t = inp.layers("spectrum_averaged").get(layer)
    derived = "(from the averaged spectrum)"
    if t is None:
        t = inp.layers("spectrum").get(layer)
        derived = "(from the single spectrum, no error)"
    if t is None or not t.has("v" + comp) or not t.has("frequency"):
        return None
    f, v = t.col("frequency"), t.col("v" + comp)
    e = t.err("v" + comp)
    lo, hi, nl, nh = (t.number(k) for k in ("band_lo", "band_hi", "noise_lo", "noise_hi"))
    lo = lo if math.isfinite(lo) else BAND_LO
    hi = hi if math.isfinite(hi) else BAND_HI
    nl = nl if math.isfinite(nl) else NOISE_LO
    nh = nh if math.isfinite(nh) else NOISE_HI
    band = (f >= lo) & (f <= hi) & np.isfinite(v)
    noise = (f >= nl) & (f <= nh) & np.isfinite(v)
    if band.sum() == 0 or noise.sum() == 0:
        return None
    mb, mn = float(np.mean(v[band])), float(np.mean(v[noise]))
    if mn <= 0:
        return None
    r = mb / mn
    err = None
    if e is not None and np.all(np.isfinite(e[band])) and np.all(np.isfinite(e[noise])):
        eb = math.sqrt(float(np.sum(e[band] ** 2))) / band.sum()
        en = math.sqrt(float(np.sum(e[noise] ** 2))) / noise.sum()
        err = abs(r) * math.sqrt((eb / mb) ** 2 + (en / mn) ** 2) if mb != 0 else None
    return Cell(r, err, "1", derived)


def headline_rows(inputs):
    """[(quantity, paper text, [cell per input])]."""
    rows = []

    def add(q, paper, cells):
        if paper or any(c is not None for c in cells):
            rows.append((q, paper, cells))

    for i in range(1, 5):
        add(f"layer {i} position y_{i}", f"{PAPER_LAYERS_FLOWING[i - 1]:.2f} d (flowing); "
            f"{PAPER_LAYERS_STATIC[i - 1]:.2f} d (static)", [position_cell(x, i) for x in inputs])
    for i in range(1, 5):
        add(f"layer {i} mean velocity v_x", f"{PAPER_LAYER_VELOCITIES[i - 1]:.4f} d/τ",
            [layer_cell(x, "vx", i) for x in inputs])
    for i in range(1, 5):
        p = PAPER_LAYER_VELOCITIES[i - 1] / PAPER_LAYER_VELOCITIES[3]
        add(f"layer {i} velocity ratio v_{i}/v_4", f"{p:.3f} (from the paper's velocities)",
            [ratio_cell(x, i) for x in inputs])
    for i in range(1, 5):
        add(f"layer {i} shear rate", "", [layer_cell(x, "shear_rate", i) for x in inputs])
    for comp in ("x", "y", "z"):
        for i in range(1, 5):
            if comp == "y" and not any(layer_cell(x, "Dy", i) for x in inputs):
                continue
            add(f"layer {i} D_{comp}", "", [layer_cell(x, "D" + comp, i) for x in inputs])
    for comp in COMPONENTS:
        for i in range(1, 5):
            add(f"layer {i} autocorrelation decay length ({comp})", "",
                [decay_cell(x, i, comp) for x in inputs])
    add("top surface slope", f"{PAPER_TOP_SLOPE} d/τ",
        [attr_cell(x.table("top_surface"), "slope", "d/tau") for x in inputs])
    add("top surface intercept", f"{PAPER_TOP_INTERCEPT:g} d",
        [attr_cell(x.table("top_surface"), "intercept", "d") for x in inputs])
    for comp in COMPONENTS:
        for i in range(1, 5):
            add(f"layer {i} wave band ratio ({comp})", "", [band_ratio_cell(x, i, comp) for x in inputs])
    return rows


# ---------------------------------------------------------------------------------------------------------
# Report


def md_escape(s):
    return str(s).replace("|", "\\|").replace("\n", " ")


def difference_rows(a, b):
    """[(quantity, cell a, cell b, a - b cell, |a - b| / sigma or None)] over the headline quantities both
    inputs give with an error; the error of a - b is the two errors in quadrature (independent inputs)."""
    out = []
    for q, _, cells in headline_rows([a, b]):
        ca, cb = cells
        if ca is None or cb is None or ca.value is None or cb.value is None:
            continue
        if not (math.isfinite(ca.value) and math.isfinite(cb.value)):
            continue
        ea = ca.error if ca.error is not None and math.isfinite(ca.error) else None
        eb = cb.error if cb.error is not None and math.isfinite(cb.error) else None
        if ea is None or eb is None:
            continue  # a number without an error (a single spectrum's band ratio) cannot be weighed
        e = math.hypot(ea, eb)
        d = Cell(ca.value - cb.value, e, ca.unit)
        out.append((q, ca, cb, d, abs(d.value) / e if e > 0 else None))
    return out


def difference_section(inputs, pairs):
    """The report's "Differences" section: for each (A, B) label pair, A - B over the headline numbers."""
    by = {i.label: i for i in inputs}
    L = ["## Differences between inputs\n"]
    L.append("Each headline number both inputs give with an error, A − B with the errors in quadrature (as if "
             "independent: for two views of the same particles, such as tracked images and their ground truth, "
             "the errors are correlated and the true uncertainty of the difference is smaller).\n")
    for la, lb in pairs:
        rows = difference_rows(by[la], by[lb])
        L.append(f"### {md_escape(la)} − {md_escape(lb)}\n")
        if not rows:
            L.append("No headline number is given by both.\n")
            continue
        L.append(f"| quantity | {md_escape(la)} | {md_escape(lb)} | difference | \\|difference\\| / σ |")
        L.append("|---|---|---|---|---|")
        for q, ca, cb, d, z in rows:
            L.append(f"| {md_escape(q)} | {md_escape(ca)} | {md_escape(cb)} | {md_escape(d)} | "
                     f"{'—' if z is None else f'{z:.1f}'} |")
        zs = [z for *_, z in rows if z is not None]
        if zs:
            L.append("")
            L.append(f"{len(zs)} numbers: median {float(np.median(zs)):.2f}σ, {sum(z > 2 for z in zs)} beyond 2σ, "
                     f"{sum(z > 3 for z in zs)} beyond 3σ.")
        L.append("")
    return L


def write_report(path, meta, inputs, figures, skipped, failed, tables, formats, differences=()):
    L = []
    L.append("# granflow comparison report\n")
    L.append(f"From `stats.h5` (schema {SCHEMA} v{SCHEMA_VERSION}), written by granflow "
             f"{meta.get('software_version', '?')} at {meta.get('created_utc', '?')}.\n")
    L.append("## Inputs\n")
    L.append("| label | source | measured axes | file | drawn as |")
    L.append("|---|---|---|---|---|")
    for inp in inputs:
        drawn = "symbols with error bars" if inp.kind == "experiment" else "lines with a shaded ±1σ band"
        L.append(f"| {md_escape(inp.label)} | {md_escape(inp.source)} | {md_escape(inp.axes or '?')} | "
                 f"`{md_escape(inp.path)}` | {drawn} |")
    L.append("")
    L.append("Uncertainties are one standard deviation from a block bootstrap over time, or over time blocks and "
             "spatial strips or particle groups together (n(y), the layer fits, v_x(y), the shear rates: each "
             "table's `method` names it; data-schemas/stats.md); ratios propagate them to first order as if "
             "independent.\n")

    L.append("## Headline numbers\n")
    head = "| quantity | " + " | ".join(md_escape(i.label) for i in inputs) + " | paper |"
    L.append(head)
    L.append("|---|" + "---|" * len(inputs) + "---|")
    for q, paper, cells in headline_rows(inputs):
        L.append(f"| {md_escape(q)} | " + " | ".join(md_escape(c if c is not None else "—") for c in cells) +
                 f" | {md_escape(paper or '—')} |")
    L.append("")
    L.append("— : the input does not provide the quantity (see below) or the paper gives no value.\n")
    if differences:
        L += difference_section(inputs, differences)

    L.append("## Figures\n")
    ext = "png" if "png" in formats else formats[0]
    for name, title, caption, labels in figures:
        L.append(f"### {title}\n")
        L.append(f"![{title}](figures/{name}.{ext})\n")
        L.append(f"{caption} Inputs: {', '.join(labels)}.\n")
    if skipped:
        L.append("### Figures not drawn\n")
        for title, reason in skipped:
            L.append(f"- {title}: skipped — {reason}.")
        L.append("")
    if failed:
        L.append("### Figures that failed\n")
        for title, reason in failed:
            L.append(f"- {title}: {md_escape(reason)}")
        L.append("")

    L.append("## Unavailable\n")
    una = [(p, t.reason) for p, t in sorted(tables.items()) if not t.available]
    axes = [(p, t.text["unavailable_axes"]) for p, t in sorted(tables.items())
            if t.available and t.text.get("unavailable_axes")]
    if not una and not axes:
        L.append("Every table in the file is available for every input.\n")
    if una:
        L.append("Statistics an input cannot provide at all (tables with available = 0):\n")
        for p, r in una:
            L.append(f"- `{p}`: {md_escape(r or 'no reason given')}")
        L.append("")
    if axes:
        L.append("Components left out of available tables (axes the input does not measure):\n")
        for p, r in axes:
            L.append(f"- `{p}`: {md_escape(r)}")
        L.append("")
    tmp = path + ".partial"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write("\n".join(L) + "\n")
    os.replace(tmp, path)


def make_inputs(meta, tables):
    """The inputs of a loaded stats.h5 (load()), in file order, each numbered among those of its kind."""
    inputs = []
    counts = {"experiment": 0, "simulation": 0}
    for k, label in enumerate(meta["labels"]):
        prefix = f"inputs/{label}/"
        own = {p[len(prefix):]: t for p, t in tables.items() if p.startswith(prefix)}
        inp = Input(label, k, own, meta["inputs"][k] if k < len(meta["inputs"]) else "")
        inp.k = counts[inp.kind]
        counts[inp.kind] += 1
        inputs.append(inp)
    return inputs


def main(argv):
    ap = argparse.ArgumentParser(description="Figures and report.md from DIR/stats.h5 (granflow compare output).")
    ap.add_argument("dir", help="the directory granflow compare wrote (holds stats.h5)")
    ap.add_argument("--format", default="png,svg", help="comma-separated figure formats: png, svg, pdf "
                    "(default png,svg)")
    ap.add_argument("--difference", action="append", default=[], metavar="A,B",
                    help="add a table of the headline numbers of input A minus those of input B (labels; "
                    "repeatable)")
    args = ap.parse_args(argv)
    formats = [s.strip().lower() for s in args.format.split(",") if s.strip()]
    bad = [f for f in formats if f not in ("png", "svg", "pdf")]
    if not formats or bad:
        sys.stderr.write(f"granflow_plot: error: --format {args.format}: allowed png, svg, pdf\n")
        return 2
    stats = os.path.join(args.dir, "stats.h5")
    try:
        meta, tables = load_isolated(stats)
    except StatsError as e:
        sys.stderr.write(f"granflow_plot: error: {stats}: {e}\n")
        return 3

    inputs = make_inputs(meta, tables)

    pairs = []
    labels = [i.label for i in inputs]
    for d in args.difference:
        parts = [x.strip() for x in d.split(",")]
        if len(parts) != 2 or any(x not in labels for x in parts) or parts[0] == parts[1]:
            sys.stderr.write(f"granflow_plot: error: --difference {d}: two different input labels A,B from "
                             f"{stats}, one of: {', '.join(labels)}\n")
            return 3
        pairs.append(tuple(parts))

    plt.rcParams.update({"font.size": 10, "axes.titlesize": "medium", "svg.hashsalt": "granflow",
                         "savefig.dpi": 150})
    figdir = os.path.join(args.dir, "figures")
    os.makedirs(figdir, exist_ok=True)
    drawn, skipped, failed = [], [], []
    for name, title, fn in FIGURES + other_pdf_figures(inputs):
        try:
            fig, caption, labels = fn(inputs)
        except Skip as s:
            skipped.append((title, str(s)))
            continue
        except Exception as e:  # one bad table must not cost the other figures
            failed.append((title, f"{type(e).__name__}: {e}"))
            plt.close("all")
            continue
        try:
            for fmt in formats:
                out = os.path.join(figdir, f"{name}.{fmt}")
                fig.savefig(out + ".partial." + fmt, bbox_inches="tight",
                            metadata={"Date": None} if fmt == "svg" else None)
                os.replace(out + ".partial." + fmt, out)
            drawn.append((name, title, caption, labels))
        except Exception as e:
            failed.append((title, f"saving failed: {type(e).__name__}: {e}"))
        finally:
            plt.close(fig)
    report = os.path.join(args.dir, "report.md")
    write_report(report, meta, inputs, drawn, skipped, failed, tables, formats, pairs)
    print(f"granflow_plot: {len(drawn)} figures in {figdir}, {len(skipped)} skipped; report {report}")
    for title, reason in failed:
        sys.stderr.write(f"granflow_plot: error: {title}: {reason}\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
