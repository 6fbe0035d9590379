#!/usr/bin/env python3
"""Writes docs/reproduction.md and its figures from the runs of scripts/reproduction.sh.

Usage: make_reproduction.py RUNS DOCS
  RUNS  the directory scripts/reproduction.sh ran in (its report/ holds granflow compare outputs, its *.log the
        run logs)
  DOCS  where reproduction.md goes (figures into DOCS/reproduction/)

Reads only stats.h5 files (through compare/plots/granflow_plot.py's reader), the run logs (for run times), and
the scene files' provenance; every number in the report comes from them. Needs h5py, numpy, matplotlib.
"""
import datetime
import math
import os
import re
import shutil
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "compare", "plots"))
import granflow_plot as gp  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PAPER_RESTRICTED_FACTOR = 4.73  # paper III D: unrestricted bulk velocity / restricted (0.0776 / 0.0164 d/tau)
PAPER_BULK_VELOCITY = 0.0776  # d/tau, the paper's unrestricted bulk downward velocity in the test region
WINDOWS = [5, 10, 20, 30, 45]  # tau, the error-against-run-time windows (scripts/reproduction.sh)


def inputs_of(stats):
    """{label: granflow_plot.Input} of a stats.h5, or {} when it does not exist."""
    if not os.path.exists(stats):
        return {}
    meta, tables = gp.load(stats)
    out = {}
    for k, label in enumerate(meta["labels"]):
        prefix = f"inputs/{label}/"
        own = {p[len(prefix):]: t for p, t in tables.items() if p.startswith(prefix)}
        out[label] = gp.Input(label, k, own, meta["inputs"][k])
    return out


def granflow_log(path):
    """(steps, particles at the end, seconds, ranks) from a granflow simulate log, or None."""
    if not os.path.exists(path):
        return None
    steps = particles = secs = None
    ranks = 1
    total = 0.0
    for line in open(path, errors="replace"):
        m = re.search(r"(\d+) steps of (\d+) particles in ([0-9.]+) s", line)
        if m:  # a resumed run logs one such line per part
            steps, particles, secs = int(m.group(1)), int(m.group(2)), float(m.group(3))
            total += secs
        m = re.search(r"(\d+) ranks,", line)
        if m:
            ranks = int(m.group(1))
    if steps is None:
        return None
    return steps, particles, total, ranks


def lammps_log(path):
    """(steps, atoms at the start, atoms at the end, seconds, ranks) from a LAMMPS log, or None."""
    if not os.path.exists(path):
        return None
    secs, steps, first, last, ranks = 0.0, 0, None, None, 1
    for line in open(path, errors="replace"):
        m = re.match(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", line)
        if m:
            secs += float(m.group(1))
            ranks = int(m.group(2))
            steps += int(m.group(3))
            last = int(m.group(4))
            first = first if first is not None else last
    if first is None:
        return None
    return steps, first, last, secs, ranks


def cell(c):
    return "—" if c is None else str(c)


def value(c):
    return None if c is None or c.value is None or not math.isfinite(c.value) else c.value


def error(c):
    return None if c is None or c.error is None or not math.isfinite(c.error) else c.error


def sigma_apart(a, b):
    """|a - b| / sqrt(ea^2 + eb^2), or None."""
    va, vb, ea, eb = value(a), value(b), error(a), error(b)
    if None in (va, vb, ea, eb) or ea + eb == 0:
        return None
    return abs(va - vb) / math.hypot(ea, eb)


def md_table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(gp.md_escape(x) for x in r) + " |" for r in rows]
    return out


def copy_figure(src_dir, name, dst_dir, new_name):
    src = os.path.join(src_dir, "figures", name + ".png")
    if not os.path.exists(src):
        return None
    shutil.copyfile(src, os.path.join(dst_dir, new_name + ".png"))
    return f"reproduction/{new_name}.png"


def rescaled_profile_figure(b, r, out):
    """Fig. 6 of the paper: v_x(y) of the unrestricted and restricted runs, each divided by its bulk velocity."""
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    drawn = False
    for inp, colour, name in ((b, "C0", "unrestricted"), (r, "C3", "restricted")):
        t = inp.table("velocity_profile") if inp else None
        if t is None:
            continue
        y, v, e = t.col("y"), t.col("vx"), t.err("vx")
        if t.text.get("normalisation", "none") == "none":  # divide by the bulk (6 < y < 10 d, as the configuration)
            bulk = float(np.nanmean(v[(y > 6) & (y < 10)]))
            v = v / bulk
            e = e / abs(bulk) if e is not None else None
        ax.plot(y, v, color=colour, lw=1.4, label=name)
        if e is not None:
            ax.fill_between(y, v - e, v + e, color=colour, alpha=0.25, lw=0)
        drawn = True
    if not drawn:
        plt.close(fig)
        return False
    ax.set_xlabel("y (d)")
    ax.set_ylabel("v_x / v_bulk  (bulk: 6 < y < 10 d)")
    ax.set_xlim(0, 14)
    ax.legend(fontsize="small", frameon=False)
    ax.grid(alpha=0.3)
    fig.savefig(out, bbox_inches="tight", dpi=150)
    plt.close(fig)
    return True


def error_vs_time_figure(rows, secs_per_tau, out):
    """Relative uncertainty of the headline numbers against simulated time (and wall-clock time)."""
    fig, ax = plt.subplots(figsize=(5.6, 3.8))
    T = np.array([r[0] for r in rows], dtype=float)
    series = {}
    for _, cells in rows:
        for name, c in cells.items():
            v, e = value(c), error(c)
            series.setdefault(name, []).append(abs(e / v) if v and e is not None else np.nan)
    for k, (name, rel) in enumerate(series.items()):
        ax.loglog(T, rel, marker="osD^v<>"[k % 7], lw=1.2, label=name)
    ref = np.nanmedian([s[0] for s in series.values()])
    if math.isfinite(ref):
        ax.loglog(T, ref * np.sqrt(T[0] / T), color="0.5", ls="--", lw=1, label="∝ T^(-1/2)")
    ax.set_xlabel("simulated time in the window T (τ)")
    ax.set_ylabel("relative uncertainty (1σ)")
    if secs_per_tau:
        sec = ax.secondary_xaxis("top", functions=(lambda t: t * secs_per_tau / 60, lambda m: m * 60 / secs_per_tau))
        sec.set_xlabel("wall-clock minutes on 2 cores (this VM)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="x-small", frameon=False, ncol=2)
    fig.savefig(out, bbox_inches="tight", dpi=150)
    plt.close(fig)


WAVE_RUNS = [("B", "model B: Hooke, k_n = 2e5, dt 1e-4"), ("D", "model D: Hooke, k_n = 2e6, dt 3e-5"),
             ("E", "model E: Hertz, k_n = 2e5, dt 1e-4")]


def detrended(t, v):
    """v less its least-squares line in t."""
    return v - np.polyval(np.polyfit(t, v, 1), t)


def wave_numbers(t, comp="vx", segments=4):
    """(amplitude Cell, correlation time Cell) of a layer's background series t (layer<i>/background).

    amplitude: the RMS of the series about its linear trend less the per-frame sampling variance (the file's
    error column: particle spread / sqrt(count)), sqrt(max(var - <err^2>, 0)), in d/tau: the part of the frame to
    frame variation that is collective (the paper's waves), not the finite number of particles per frame.
    correlation time: the first zero crossing of the autocorrelation of the detrended series, in tau (white noise:
    one frame). Errors: the spread of the numbers over `segments` equal parts of the series / sqrt(segments)."""
    if t is None or not t.has(comp) or not t.has("t"):
        return None, None
    tt, v = t.col("t"), t.col(comp)
    e = t.err(comp)
    ok = np.isfinite(tt) & np.isfinite(v)
    tt, v = tt[ok], v[ok]
    e = e[ok] if e is not None else np.zeros_like(v)

    def one(a, b):
        ts, vs, es = tt[a:b], v[a:b], e[a:b]
        if ts.size < 8:
            return math.nan, math.nan
        r = detrended(ts, vs)
        amp = math.sqrt(max(float(np.mean(r ** 2) - np.mean(es ** 2)), 0.0))
        acf = np.correlate(r, r, "full")[r.size - 1:]
        neg = np.nonzero(acf <= 0)[0]
        dt = float(np.median(np.diff(ts)))
        return amp, (neg[0] * dt if neg.size else math.nan)

    amp, tc = one(0, tt.size)
    cuts = np.linspace(0, tt.size, segments + 1).astype(int)
    parts = np.array([one(a, b) for a, b in zip(cuts[:-1], cuts[1:])])
    spread = [np.nanstd(parts[:, k], ddof=1) / math.sqrt(np.isfinite(parts[:, k]).sum())
              if np.isfinite(parts[:, k]).sum() > 1 else math.nan for k in range(2)]
    return gp.Cell(amp, spread[0], "d/tau"), gp.Cell(tc, spread[1], "tau")


T95 = {1: 12.71, 2: 4.30, 3: 3.18, 4: 2.78, 5: 2.57, 6: 2.45, 7: 2.36, 8: 2.31}  # Student's t, 5 % two-sided


def ensemble_section(rep, checks):
    """The realisations of both codes over 10-25 tau (scripts/reproduction.sh (f')): their scatter against the
    one-run bootstrap errors, and granflow against LAMMPS with errors from that scatter."""
    E = inputs_of(os.path.join(rep, "ensemble", "stats.h5"))
    g = [x for k, x in E.items() if k.startswith("granflow")]
    lm = [x for k, x in E.items() if k.startswith("LAMMPS")]
    if len(g) < 2 or len(lm) < 2:
        return []
    L = ["## Realisations: the scatter between runs against the bootstrap errors", ""]
    L.append(f"Window 10–25 τ. granflow: {len(g)} realisations ("
             + ", ".join(f"`{x.label}`" for x in g) + "); LAMMPS: " + f"{len(lm)} ("
             + ", ".join(f"`{x.label}`" for x in lm) + "). `-turned`: the settled packing turned by 180° about "
             "the silo's axis before the rough wall is frozen (`scenes/paper/reduced-B-turned.yaml`, "
             "`h5_to_data.py --rotate-about-x 7,10`; the paper's second packing, Sec. V C); `-dt…`: the dt study's "
             "runs, which chaos makes further realisations (no timestep trend at this precision, below).")
    L.append("")
    L.append("Per quantity (over the runs that give it: the waves run writes only 15 < x < 45 d, so no top "
             "surface): s, the scatter of a single run about its code's mean pooled over both codes "
             f"(runs − 2 degrees of freedom, {len(g) + len(lm) - 2} with all); s / σ_boot, that scatter over the root-mean-square "
             "bootstrap error of one run (1 if the bootstrap captured the run-to-run variation); the codes' "
             "ensemble means with errors s/√n; and t = their difference / (s √(1/n_g + 1/n_L)), Student's t "
             f"(with {len(g) + len(lm) - 2} degrees of freedom |t| > {T95.get(len(g) + len(lm) - 2, 2.0):.2f} is 5 % "
             "two-sided).")
    L.append("")
    rows, ratios, ts, by_kind = [], [], [], {}
    for name, fn in checks:
        cg = [c for c in (fn(x) for x in g) if value(c) is not None]  # the realisations that give it
        cl = [c for c in (fn(x) for x in lm) if value(c) is not None]
        if len(cg) < 2 or len(cl) < 1 or len(cg) + len(cl) < 4:
            continue
        vg, vl = [value(c) for c in cg], [value(c) for c in cl]
        eb = [error(c) for c in cg + cl]
        vg, vl = np.array(vg), np.array(vl)
        ss = ((vg - vg.mean()) ** 2).sum() + ((vl - vl.mean()) ** 2).sum()
        dof = vg.size + vl.size - 2
        sd = math.sqrt(ss / dof)
        boot = math.sqrt(np.mean([e * e for e in eb])) if all(e is not None for e in eb) else None
        ratio = sd / boot if boot else None
        den = sd * math.sqrt(1 / vg.size + 1 / vl.size)
        t = (vg.mean() - vl.mean()) / den if den > 0 else None
        unit = cg[0].unit
        if ratio is not None:
            ratios.append(ratio)
            kind = ("layer positions" if name.endswith("position") else "velocities and ratios"
                    if ("v_" in name) else "diffusion constants" if " D_" in name else None)
            if kind:
                by_kind.setdefault(kind, []).append(ratio)
        if t is not None:
            ts.append(abs(t) / T95.get(dof, 2.0))  # |t| over its 5 % two-sided critical value
        rows.append((name, str(gp.Cell(vg.mean(), sd / math.sqrt(vg.size), unit)),
                     str(gp.Cell(vl.mean(), sd / math.sqrt(vl.size), unit)), f"{vg.size} + {vl.size}", f"{sd:.2g}",
                     "—" if ratio is None else f"{ratio:.2f}", "—" if t is None else f"{t:+.1f}"))
    L += md_table(["quantity", "granflow mean", "LAMMPS mean", "runs", "s (one run)", "s / σ_boot", "t"], rows)
    L.append("")
    if ratios and ts:
        ratios, ts = np.array(ratios), np.array(ts)
        L.append(f"Scatter over bootstrap error: median {np.median(ratios):.2f} (quartiles "
                 f"{np.percentile(ratios, 25):.2f}–{np.percentile(ratios, 75):.2f}) over {ratios.size} "
                 f"quantities. granflow against LAMMPS: {int((ts > 1).sum())} of {ts.size} differ at the 5 % level "
                 f"(|t| beyond Student's two-sided critical value for its degrees of freedom; expected by chance: "
                 f"~{0.05 * ts.size:.1f}).")
        L.append("")
        L.append("The scatter between runs in units of one run's bootstrap error (median s / σ_boot of each kind): "
                 + "; ".join(f"{k} {np.median(v):.1f}" for k, v in by_kind.items())
                 + ". Where it is above 1, the errors quoted in the other tables (one run's bootstrap) understate "
                 "the uncertainty by that factor, and the granflow–LAMMPS differences counted in them shrink by it.")
        L.append("")
    return L


def layer_correlation(ta, tb, comp="vx", segments=4):
    """Pearson correlation of two layers' detrended background series (paper: the waves are "strongly correlated
    between the layers" in x, not in y and z), with the spread over `segments` parts / sqrt(segments)."""
    if ta is None or tb is None or not ta.has(comp) or not tb.has(comp):
        return None
    ka = {round(float(t), 6): v for t, v in zip(ta.col("t"), ta.col(comp)) if math.isfinite(v)}
    kb = {round(float(t), 6): v for t, v in zip(tb.col("t"), tb.col(comp)) if math.isfinite(v)}
    ts = np.array(sorted(set(ka) & set(kb)))
    if ts.size < 16:
        return None
    a, b = np.array([ka[t] for t in ts]), np.array([kb[t] for t in ts])

    def one(lo, hi):
        x, y, t = a[lo:hi], b[lo:hi], ts[lo:hi]
        x, y = detrended(t, x), detrended(t, y)
        return float(np.corrcoef(x, y)[0, 1])

    cuts = np.linspace(0, ts.size, segments + 1).astype(int)
    parts = np.array([one(lo, hi) for lo, hi in zip(cuts[:-1], cuts[1:])])
    return gp.Cell(one(0, ts.size), float(np.std(parts, ddof=1) / math.sqrt(segments)), "1")


def wall_layer_cell(inp, near=(12.5, 13.5), bulk=(6.0, 10.0)):
    """v_x next to the smooth wall over the bulk's, from the velocity profile: mean v_x over the bins with centres
    in `near` (the smooth wall is at y = 14 d) / mean over `bulk`, errors from the bins' (as independent). Below 1:
    a boundary layer of slower particles at the smooth wall (the paper's Fig. 3a, growing with mu)."""
    t = inp.table("velocity_profile")
    if t is None or not t.has("vx") or not t.has("y"):
        return None
    y, v = t.col("y"), t.col("vx")
    e = t.err("vx") if t.err("vx") is not None else np.zeros_like(v)
    a = (y >= near[0]) & (y <= near[1]) & np.isfinite(v)
    b = (y >= bulk[0]) & (y <= bulk[1]) & np.isfinite(v)
    if not a.any() or not b.any():
        return None
    va, vb = float(np.mean(v[a])), float(np.mean(v[b]))
    ea, eb = math.sqrt(float(np.sum(e[a] ** 2))) / a.sum(), math.sqrt(float(np.sum(e[b] ** 2))) / b.sum()
    r = va / vb
    return gp.Cell(r, abs(r) * math.hypot(ea / va, eb / vb), "1")


def friction_section(rep, figdir, checks):
    """Models A, B, C (mu 0.2, 0.3, 0.4) from one packing over 10-25 tau (the paper's Sec. III A, Fig. 3a)."""
    Fr = inputs_of(os.path.join(rep, "friction", "stats.h5"))
    if not Fr.get("A") or not Fr.get("C") or not Fr.get("B"):
        return []
    models = [(n, Fr[n]) for n in ("A", "B", "B-turned", "C") if n in Fr]
    L = ["## Friction (paper Sec. III A, Fig. 3a)", ""]
    L.append("Models A (μ = 0.2) and C (μ = 0.4) drain the settled packing of model B for 25 τ "
             "(`scenes/paper/reduced-{A,C}-friction.yaml`), beside model B's runs of the same packing and of the "
             "turned one (μ = 0.3); window 10–25 τ. The paper: the shear zone at the rough wall is almost unchanged "
             "by μ, while a boundary layer of slower particles appears at the smooth wall for μ = 0.3 and grows for "
             "0.4 (none for 0.2). Last columns: difference from model B (the first packing) in units of the "
             "combined bootstrap error; the run-to-run scatter (section \"Realisations\") is larger for layer "
             "positions.")
    L.append("")
    rows = []
    b = Fr["B"]
    for name, fn in checks:
        cells = [fn(x) for _, x in models]
        if all(c is None for c in cells):
            continue
        cb = fn(b)
        sig = [sigma_apart(fn(Fr[n]), cb) for n in ("A", "C")]
        rows.append([name] + [cell(c) for c in cells] + ["—" if z is None else f"{z:.1f}" for z in sig])
    L += md_table(["quantity"] + [f"{n} (μ {dict(A='0.2', C='0.4').get(n, '0.3')})" for n, _ in models] +
                  ["A–B (σ)", "C–B (σ)"], rows)
    L.append("")
    rel = copy_figure(os.path.join(rep, "friction"), "fig03a_velocity_profile", figdir, "friction_profile")
    if rel:
        cap = "Velocity profiles v_x(y) across the silo for μ = 0.2, 0.3 and 0.4 (the paper's Fig. 3a)."
        L += [f"**{cap}**", "", f"![{cap}]({rel})", ""]
    return L


def waves_section(runs, rep, figdir, checks):
    """The velocity waves against the contact law (paper Sec. IV, Figs. 8-9): the reduced B, D and E runs from
    one packing, snapshots 0.05 tau apart (scripts/reproduction.sh, stage waves)."""
    Wv = inputs_of(os.path.join(rep, "waves", "stats.h5"))
    if not Wv:
        return ["## Velocity waves and the contact law (paper Sec. IV)", "",
                "Not run yet: `scripts/reproduction.sh RUNS` runs `scenes/paper/reduced-{B,D,E}-waves.yaml` "
                "(~15, ~50 and ~15 min on 2 cores) and adds this section.", ""]
    L = ["## Velocity waves and the contact law (paper Sec. IV, Figs. 8–9)", ""]
    L.append("Models B, D (k_n ten times larger) and E (Hertz) drain the same settled packing (that of "
             "`reduced-B-fill.yaml`, so only the contact law differs) for 30 τ, written every 0.05 τ in "
             "15 < x < 45 d (`scenes/paper/reduced-{B,D,E}-waves.yaml`); statistics over 10–30 τ "
             "(`reduced-waves-compare.yaml`: spectra averaged over 4 segments of 5 τ). The paper: 10^4 snapshots "
             "0.01 τ apart of the full silo; it finds a band of modes with periods 2–10 τ in v_x that v_y and v_z "
             "lack, smaller and faster for D, larger and slower for E.")
    L.append("")
    rows = []
    for name, what in WAVE_RUNS:
        g = granflow_log(os.path.join(runs, f"reduced-{name}-waves.log"))
        if g:
            steps, particles, secs, ranks = g
            rows.append((what, f"`scenes/paper/reduced-{name}-waves.yaml`", f"{steps} steps",
                         f"{secs / 60:.1f} min on {ranks} ranks"))
    if rows:
        L += md_table(["run", "scene", "length", "wall-clock"], rows)
        L.append("")
    models = [(n, Wv.get(n)) for n, _ in WAVE_RUNS if Wv.get(n) is not None]
    rows = []
    for i in (1, 2, 3, 4):
        for c in ("x", "y", "z"):
            rows.append([f"layer {i} band ratio ({c})"] + [cell(gp.band_ratio_cell(x, i, c)) for _, x in models])
    amp = {n: {i: wave_numbers(x.layers("background").get(i)) for i in (1, 2, 3, 4)} for n, x in models}
    ampz = {n: {i: wave_numbers(x.layers("background").get(i), "vz") for i in (1, 2, 3, 4)} for n, x in models}
    for i in (1, 2, 3, 4):
        rows.append([f"layer {i} wave amplitude in v_x (d/τ)"] + [cell(amp[n][i][0]) for n, _ in models])
    for i in (1, 2, 3, 4):
        rows.append([f"layer {i} amplitude in v_z (d/τ)"] + [cell(ampz[n][i][0]) for n, _ in models])
    for i in (1, 2, 3, 4):
        rows.append([f"layer {i} correlation time of v_x (τ)"] + [cell(amp[n][i][1]) for n, _ in models])
    def strips(x):
        out = {}
        for rel, t in x.tables.items():
            m = re.fullmatch(r"strips/strip(\d+)", rel)
            if m and t.available and t.has("vx"):
                out[int(m.group(1))] = t
        return [out[j] for j in sorted(out)]
    st = {n: strips(x) for n, x in models}
    if all(len(v) >= 2 for v in st.values()):
        for which, pick in (("lowest", 0), ("highest", -1)):
            cells = []
            for n, _ in models:
                t = st[n][pick]
                a = wave_numbers(t)[0]
                cells.append(f"{cell(a)} ({t.number('x_lo'):g}–{t.number('x_hi'):g} d)")
            rows.append([f"layer 3 wave amplitude in v_x, {which} strip"] + cells)
    for c in ("x", "y", "z"):
        rows.append([f"correlation of layers 2 and 4 in v_{c}"] +
                    [cell(layer_correlation(x.layers("background").get(2), x.layers("background").get(4), "v" + c))
                     for _, x in models])
    L += md_table(["quantity"] + [dict(WAVE_RUNS)[n] for n, _ in models], rows)
    L.append("")
    L.append("Band ratio: mean |V_k| over the wave band (0.1–0.5 /τ, periods 2–10 τ) over its mean in the noise band "
             "(1.5–4 /τ), segment-averaged spectrum; ~1 is noise, well above 1 in x alone is the paper's wave "
             "signature. Wave amplitude: the RMS of the layer's background velocity about its linear trend, less "
             "the per-frame sampling variance (particle spread² / count), i.e. the collective part of the "
             "frame-to-frame variation. Correlation time: the first zero of the autocorrelation of the detrended "
             "series (a frame, 0.05 τ, for white noise). Correlation of layers: Pearson's coefficient of the two "
             "layers' detrended series. Errors: spread over the four 5 τ segments / 2.")
    L.append("")
    # the mean flow with the three laws
    rows = []
    for name, fn in checks:
        if name.startswith("top surface"):
            continue
        cells = [fn(x) for _, x in models]
        s = [sigma_apart(cells[0], c) for c in cells[1:]]
        rows.append([name] + [cell(c) for c in cells] + ["—" if z is None else f"{z:.1f}" for z in s])
    L.append("The mean flow and diffusion with the three laws, same window (last columns: difference from "
             "model B in units of the combined error):")
    L.append("")
    L += md_table(["quantity"] + [n for n, _ in models] + [f"{n}–B (σ)" for n, _ in models[1:]], rows)
    L.append("")
    for name, new, caption in (
            ("fig09_spectrum", "waves_spectrum", "Spectra of the background velocity in layer 3 for models B, D "
             "and E (the paper's Fig. 9 a–c), segment-averaged, with the wave band shaded."),
            ("fig05_background", "waves_background", "Background velocity per frame (0.05 τ) in each layer for "
             "models B, D and E (Figs. 5b, 8a)."),
            ("fig08b_strips", "waves_strips", "Background v_x of layer 3 in 5 d strips from 15 to 45 d (Fig. 8b).")):
        rel = copy_figure(os.path.join(rep, "waves"), name, figdir, new)
        if rel:
            L += [f"**{caption}**", "", f"![{caption}]({rel})", ""]
    return L


def main(argv):
    if len(argv) != 2:
        sys.stderr.write(__doc__)
        return 2
    runs, docs = argv
    rep = os.path.join(runs, "report")
    figdir = os.path.join(docs, "reproduction")
    os.makedirs(figdir, exist_ok=True)
    try:
        B = inputs_of(os.path.join(rep, "B", "stats.h5"))
        BL = inputs_of(os.path.join(rep, "B-lammps", "stats.h5"))
        R = inputs_of(os.path.join(rep, "restricted", "stats.h5"))
        S = inputs_of(os.path.join(rep, "static", "stats.h5"))
        F = inputs_of(os.path.join(rep, "full", "stats.h5"))
        C = inputs_of(os.path.join(rep, "control", "stats.h5"))
        W = {T: inputs_of(os.path.join(rep, f"window-{T}", "stats.h5")) for T in WINDOWS}
    except gp.StatsError as e:
        sys.stderr.write(f"make_reproduction: error: {e}\n")
        return 3
    gf, lm, gfl = B.get("granflow"), BL.get("LAMMPS"), BL.get("granflow")
    rs, st, full = R.get("restricted"), S.get("static"), F.get("full")
    if gf is None:
        sys.stderr.write(f"make_reproduction: error: {rep}/B/stats.h5 has no 'granflow' input: run "
                         "scripts/reproduction.sh first\n")
        return 3

    L = []
    L.append("# Reproduction of Rycroft, Orpe & Kudrolli (PRE 2009) in the reduced silo: model B, with A, C, D, E")
    L.append("")
    L.append(f"Generated by `scripts/reproduction.sh RUNS` (then `scripts/make_reproduction.py RUNS docs`) on "
             f"{datetime.date.today().isoformat()}; do not edit by hand. Every number is read from the runs' "
             "`stats.h5` files (`granflow compare`, errors: 1σ block bootstrap) and their logs. Scenes and what "
             "the reduction changes: [`scenes/paper/README.md`](../scenes/paper/README.md).")
    L.append("")

    # Runs
    L.append("## Runs")
    L.append("")
    rows = []
    secs_per_tau = None
    for name, what in (("reduced-B-fill", "fill: 22,000 spheres placed at random, settled (granflow)"),
                       ("reduced-B-drain", "drainage, 60 τ (granflow)"),
                       ("reduced-B-restricted", "drainage, outflow restricted to 0.3 d/τ, 80 τ (granflow)"),
                       ("reduced-B-turned", "drainage of the packing turned 180° about the axis, 25 τ (granflow)"),
                       ("reduced-A-friction", "model A (μ 0.2) from B's packing, 25 τ (granflow)"),
                       ("reduced-C-friction", "model C (μ 0.4) from B's packing, 25 τ (granflow)"),
                       ("paper-B-pour", "full geometry: pouring 147,000 spheres, rest to 3000 τ (granflow)"),
                       ("paper-B-drain", "full geometry: drainage, 2000 τ (granflow)")):
        g = granflow_log(os.path.join(runs, name + ".log"))
        if g is None and name.startswith("paper-"):
            continue  # the full geometry: listed only once it has run
        if g is None:
            rows.append((what, f"`scenes/paper/{name}.yaml`", "not run", "", ""))
            continue
        steps, particles, secs, ranks = g
        rows.append((what, f"`scenes/paper/{name}.yaml`", f"{steps} steps (dt 1e-4 τ: {steps * 1e-4:g} τ)",
                     f"{secs / 60:.1f} min on {ranks} ranks", f"{particles} particles at the end"))
        if name == "reduced-B-drain":
            secs_per_tau = secs / (steps * 1e-4)
    lg = lammps_log(os.path.join(runs, "lammps-B", "lammps.log"))
    if lg:
        steps, first, last, secs, ranks = lg
        rows.append((f"drainage, {steps * 1e-4:g} τ (LAMMPS, Debian `lammps`)", "`bench/lammps/reduced-B-drain.in`",
                     f"{steps} steps", f"{secs / 60:.1f} min on {ranks} ranks", f"{first} → {last} atoms"))
    else:
        rows.append(("drainage (LAMMPS)", "`bench/lammps/reduced-B-drain.in`", "not run", "", ""))
    lg = lammps_log(os.path.join(runs, "lammps-B-turned", "lammps.log"))
    if lg:
        steps, first, last, secs, ranks = lg
        rows.append(("drainage of the turned packing, 25 τ (LAMMPS)", "`bench/lammps/reduced-B-drain.in`",
                     f"{steps} steps", f"{secs / 60:.1f} min on {ranks} ranks", f"{first} → {last} atoms"))
    L += md_table(["run", "input", "length", "wall-clock", "particles"], rows)
    L.append("")
    L.append("Wall-clock times are this 2-core VM's, and runs that overlapped shared its cores, so they are upper "
             "bounds; granflow's and LAMMPS's throughput measured side by side on one scene is in "
             "[`bench/README.md`](../bench/README.md).")
    L.append("")

    # Headline table
    cols = [("granflow", gf), ("restricted", rs), ("full geometry", full)]
    cols = [(n, i) for n, i in cols if i is not None]
    L.append("## Headline numbers beside the paper's")
    L.append("")
    L.append("Reduced model B: test region 25 < x < 35 d, 5 < z < 15 d, layer bands |y - y_i| < 0.3 d; window "
             "15–60 τ (restricted: 20–80 τ). The paper: 80 < x < 100 d, 20 < z < 40 d, 300–900 τ.")
    L.append("")
    if full is None:
        L.append("The full geometry (147,000 spheres, ~200 h on 2 cores) has not been run here; "
                 "`FULL=1 scripts/reproduction.sh RUNS` runs it resumably and adds its column.")
        L.append("")
    rows = []
    for i in range(1, 5):
        rows.append([f"layer {i} position, flowing (d)"] + [cell(gp.position_cell(x, i)) for _, x in cols] +
                    [f"{gp.PAPER_LAYERS_FLOWING[i - 1]:.2f}"])
    if st is not None:
        for i in range(1, 5):
            rows.append([f"layer {i} position, static (d)"] +
                        [cell(gp.position_cell(st, i)) if n == "granflow" else "" for n, _ in cols] +
                        [f"{gp.PAPER_LAYERS_STATIC[i - 1]:.2f}"])
    for i in range(1, 5):
        rows.append([f"layer {i} v_x (d/τ)"] + [cell(gp.layer_cell(x, "vx", i)) for _, x in cols] +
                    [f"{gp.PAPER_LAYER_VELOCITIES[i - 1]:.4f}"])
    for i in range(1, 4):
        p = gp.PAPER_LAYER_VELOCITIES[i - 1] / gp.PAPER_LAYER_VELOCITIES[3]
        rows.append([f"v_{i}/v_4"] + [cell(gp.ratio_cell(x, i)) for _, x in cols] + [f"{p:.3f}"])
    for i in range(1, 5):
        rows.append([f"layer {i} shear rate (1/τ)"] + [cell(gp.layer_cell(x, "shear_rate", i)) for _, x in cols] +
                    ["Fig. 14"])
    for comp in ("x", "y", "z"):
        for i in range(1, 5):
            rows.append([f"layer {i} D_{comp} (d²/τ)"] + [cell(gp.layer_cell(x, "D" + comp, i)) for _, x in cols] +
                        ["Fig. 14"])
    for comp in ("x", "z"):
        for i in (3,):
            rows.append([f"layer {i} wave band ratio ({comp})"] + [cell(gp.band_ratio_cell(x, i, comp))
                                                                  for _, x in cols] + ["x: waves, z: none (Fig. 9)"])
    rows.append(["top surface slope (d/τ)"] + [cell(gp.attr_cell(x.table("top_surface"), "slope", "d/tau"))
                                               for _, x in cols] + [f"{gp.PAPER_TOP_SLOPE}"])
    L += md_table(["quantity"] + [n for n, _ in cols] + ["paper"], rows)
    L.append("")
    L.append("— : not available from that input (the stats files say why). The wave band ratio needs the paper's "
             "noise band (periods 0.25–0.67 τ, frequencies 1.5–4 /τ): snapshots 0.5 τ apart resolve frequencies up "
             "to 1 /τ only, so it is unavailable here; the waves runs (0.05 τ snapshots, section \"Velocity waves\") "
             "give it. Layer positions that read \"used, not fitted\" are those the fit could not resolve (the "
             "configured ones were used for the bands). Errors are one run's block bootstrap; the section "
             "\"Realisations\" measures how far they understate the scatter between runs.")
    L.append("")

    # The headline numbers compared between runs (LAMMPS section and the control)
    checks = [(f"layer {i} position", lambda x, i=i: gp.position_cell(x, i)) for i in range(1, 5)]
    checks += [(f"layer {i} v_x", lambda x, i=i: gp.layer_cell(x, "vx", i)) for i in range(1, 5)]
    checks += [(f"v_{i}/v_4", lambda x, i=i: gp.ratio_cell(x, i)) for i in range(1, 4)]
    checks += [(f"layer {i} D_{c}", lambda x, i=i, c=c: gp.layer_cell(x, "D" + c, i))
               for c in ("x", "y", "z") for i in range(1, 5)]
    checks += [("top surface slope", lambda x: gp.attr_cell(x.table("top_surface"), "slope", "d/tau"))]
    checks += [("smooth-wall layer v_x(12.5–13.5 d) / v_x(6–10 d)", wall_layer_cell)]
    # granflow against LAMMPS
    if lm is not None:
        L.append("## granflow against LAMMPS on the same scene")
        L.append("")
        lt = lm.summary.numbers.get("t1", math.nan) if lm.summary else math.nan
        L.append(f"Window 15–{lt:g} τ for both (the part of the granflow run the LAMMPS run covers).")
        L.append("")
        L.append("Both start from the same settled packing (written for LAMMPS by `bench/lammps/h5_to_data.py`), "
                 "with the same contact law, walls, orifice body, frozen rough wall and timestep. The trajectories "
                 "part within a few τ (chaos amplifies round-off), so the comparison is statistical: the "
                 "difference of each headline number in units of its combined error.")
        L.append("")
        rows, z = [], []
        for name, fn in checks:
            a, b = fn(gfl), fn(lm)
            s = sigma_apart(a, b)
            if s is not None:
                z.append(s)
            rows.append((name, cell(a), cell(b), "—" if s is None else f"{s:.1f}"))
        L += md_table(["quantity", "granflow", "LAMMPS", "|difference| / σ"], rows)
        L.append("")
        if z:
            z = np.array(z)
            L.append(f"{len(z)} numbers compared: median |difference| {np.median(z):.2f}σ, "
                     f"{int((z > 2).sum())} beyond 2σ, {int((z > 3).sum())} beyond 3σ (for independent "
                     f"Gaussian errors expect ~{0.046 * len(z):.1f} and ~{0.0027 * len(z):.2f}; the numbers of one "
                     "run are correlated, so these counts are indicative).")
            L.append("")

    # The control: granflow against granflow
    if C.get("granflow") and C.get("granflow-dt2e-4") and C.get("LAMMPS"):
        g1, g2, cl = C["granflow"], C["granflow-dt2e-4"], C["LAMMPS"]
        L.append("### The control: two granflow realisations against LAMMPS")
        L.append("")
        L.append("How far apart two runs of the same code fall: granflow at dt = 1e-4 and 2e-4 τ (chaos makes them "
                 "independent realisations of the same flow; the dt study shows no timestep effect at this "
                 "precision) and LAMMPS, over 10–25 τ, the window all three cover. If granflow–LAMMPS differences "
                 "exceed granflow–granflow ones, the codes differ; if not, the bootstrap errors understate the "
                 "scatter between realisations.")
        L.append("")
        rows, zg, zl = [], [], []
        for name, fn in checks:
            a, b, c = fn(g1), fn(g2), fn(cl)
            s1, s2, s3 = sigma_apart(a, b), sigma_apart(a, c), sigma_apart(b, c)
            if s1 is not None:
                zg.append(s1)
            zl += [z for z in (s2, s3) if z is not None]
            f = lambda z: "—" if z is None else f"{z:.1f}"
            rows.append((name, cell(a), cell(b), cell(c), f(s1), f(s2), f(s3)))
        L += md_table(["quantity", "granflow dt 1e-4", "granflow dt 2e-4", "LAMMPS", "g1–g2 (σ)", "g1–L (σ)",
                       "g2–L (σ)"], rows)
        L.append("")
        if zg and zl:
            zg, zl = np.array(zg), np.array(zl)
            L.append(f"granflow against granflow: median {np.median(zg):.2f}σ, {int((zg > 2).sum())} of {zg.size} "
                     f"beyond 2σ; granflow against LAMMPS: median {np.median(zl):.2f}σ, {int((zl > 2).sum())} of "
                     f"{zl.size} beyond 2σ.")
            L.append("")

    L += ensemble_section(rep, checks)
    L += waves_section(runs, rep, figdir, checks)
    L += friction_section(rep, figdir, checks)

    # Rate independence
    if rs is not None:
        L.append("## Rate independence (restricted outflow, paper III D and Fig. 6)")
        L.append("")
        L.append("The restricted run enforces v = (-0.3, 0, 0) d/τ in -5 < x < -1 d of the slit (the paper: -0.2 "
                 "in its 60 d wide silo). The paper finds its bulk velocity 4.73 times slower and the profile, "
                 "rescaled, unchanged.")
        L.append("")
        v4u, v4r = gp.layer_cell(gf, "vx", 4), gp.layer_cell(rs, "vx", 4)
        rows = []
        if value(v4u) and value(v4r):
            f = value(v4u) / value(v4r)
            ef = abs(f) * math.hypot((error(v4u) or 0) / value(v4u), (error(v4r) or 0) / value(v4r))
            rows.append(("layer-4 velocity, unrestricted / restricted", f"{f:.2f} ± {ef:.2f}",
                         f"{PAPER_RESTRICTED_FACTOR} (bulk)"))
        for i in range(1, 4):
            a, b = gp.ratio_cell(gf, i), gp.ratio_cell(rs, i)
            s = sigma_apart(a, b)
            p = gp.PAPER_LAYER_VELOCITIES[i - 1] / gp.PAPER_LAYER_VELOCITIES[3]
            rows.append((f"v_{i}/v_4: unrestricted | restricted", f"{cell(a)} | {cell(b)}"
                         + ("" if s is None else f" ({s:.1f}σ apart)"), f"{p:.3f}"))
        for c in ("x", "z"):
            for i in (2, 4):
                a, b = gp.layer_cell(gf, "D" + c, i), gp.layer_cell(rs, "D" + c, i)
                if value(a) and value(b) and value(v4u) and value(v4r):
                    # rate independence: D / |v| (per unit of drop) is the invariant
                    q = [gp.Cell(value(d) / abs(value(v)),
                                 abs(value(d) / value(v)) * math.hypot((error(d) or 0) / value(d),
                                                                       (error(v) or 0) / value(v)), "d")
                         for d, v in ((a, v4u), (b, v4r))]
                    s = sigma_apart(q[0], q[1])
                    rows.append((f"layer {i} D_{c} / |v_4| (per unit drop): unrestricted | restricted",
                                 f"{q[0]} | {q[1]}" + ("" if s is None else f" ({s:.1f}σ apart)"),
                                 "equal if rate independent"))
        L += md_table(["quantity", "reduced model B", "paper"], rows)
        L.append("")
        if rescaled_profile_figure(gf, rs, os.path.join(figdir, "rate_independence.png")):
            L.append("![v_x(y) of both runs, each normalised by its bulk velocity](reproduction/rate_independence.png)")
            L.append("")

    # Figures
    bdir = os.path.join(rep, "B-lammps") if lm is not None else os.path.join(rep, "B")
    L.append("## Figures" + (" (granflow and LAMMPS side by side, the common window)" if lm is not None else ""))
    L.append("")
    for name, new, caption in (
            ("fig03a_velocity_profile", "velocity_profile", "Normalised velocity profile v_x(y) (paper Fig. 3a)."),
            ("fig04_density", "density", "Number density n(y) and the paper's layer positions (Fig. 4)."),
            ("fig05_background", "background", "Background velocity per frame, layers 1–4 (Fig. 5)."),
            ("fig09_spectrum", "spectrum", "Spectra of the background velocity, layer 3 (Fig. 9): the wave band."),
            ("fig11_pdf_drop1", "pdf", "Displacement PDFs after a drop of 1 d (Figs. 11–12)."),
            ("pdf_drop4", "pdf4", "Displacement PDFs after a drop of 4 d (the paper's Fig. 12 is at 8 d)."),
            ("fig13_msd", "msd", "Mean squared displacements against drop (Fig. 13)."),
            ("fig14_diffusion", "diffusion", "Diffusion against shear rate (Fig. 14)."),
            ("fig15_autocorrelation", "autocorrelation", "Velocity autocorrelations (Fig. 15)."),
            ("fig16_autocorrelation_log", "autocorrelation_log", "Velocity autocorrelations, semi-log (Fig. 16)."),
            ("top_surface", "top_surface", "Top surface of the packing.")):
        rel = copy_figure(bdir, name, figdir, new)
        if rel:
            L.append(f"**{caption}**")
            L.append("")
            L.append(f"![{caption}]({rel})")
            L.append("")
    L.append(f"All figures and the per-input report: `RUNS/report/{os.path.basename(bdir)}/report.md` "
             "(`granflow plot`).")
    L.append("")

    # Error against run time
    L.append("## Error against run time")
    L.append("")
    L.append("The granflow run's statistics over windows 15 to 15 + T τ (`granflow compare` with only the window "
             "changed): the 1σ uncertainty of the headline numbers against simulated time T, and the wall-clock "
             "time that T costs at the drainage run's measured rate"
             + (f" ({secs_per_tau / 60:.2f} min per τ on 2 ranks)." if secs_per_tau else "."))
    L.append("")
    table_rows, fig_rows = [], []
    for T in WINDOWS:
        x = W[T].get("granflow")
        if x is None:
            continue
        cells = {"y_2": gp.position_cell(x, 2), "y_4": gp.position_cell(x, 4),
                 "v_2": gp.layer_cell(x, "vx", 2), "v_4": gp.layer_cell(x, "vx", 4),
                 "D_x layer 2": gp.layer_cell(x, "Dx", 2), "D_z layer 2": gp.layer_cell(x, "Dz", 2)}
        fig_rows.append((T, cells))
        wall = f"{T * secs_per_tau / 60:.0f} min" if secs_per_tau else "—"
        table_rows.append([f"{T}", wall] + [cell(c) for c in cells.values()])
    if table_rows:
        L += md_table(["T (τ)", "wall-clock", "y_2 (d)", "y_4 (d)", "v_2 (d/τ)", "v_4 (d/τ)", "D_x, layer 2",
                       "D_z, layer 2"], table_rows)
        L.append("")
        error_vs_time_figure(fig_rows, secs_per_tau, os.path.join(figdir, "error_vs_time.png"))
        L.append("![relative uncertainty against simulated and wall-clock time](reproduction/error_vs_time.png)")
        L.append("")
        L.append("How to read it: the bootstrap uses 10 time blocks, so below ~20 τ a block is shorter than the "
                 "velocity waves' periods (2–10 τ) and consecutive blocks are not independent: the errors of the "
                 "short windows are underestimates, and the 20–45 τ points are the guide. If the layer positions do "
                 "not improve with T, they drift during the run (compare the values down the table): the longer "
                 "windows include later frames, and the bootstrap counts the drift as scatter. For stationary "
                 "quantities the error falls as T^(-1/2) (dashed): half the error costs four times the run.")
        L.append("")
    dt_md = os.path.join(runs, "report", "dt", "dt_study.md")
    if os.path.exists(dt_md):
        L.append(open(dt_md).read().rstrip())
        L.append("")
    else:
        L.append("The change of the headline numbers with dt: `bench/error_vs_dt.sh` (bench/README.md).")
        L.append("")

    # What differs
    L.append("## What differs from the paper, and why")
    L.append("")
    L.append(open(os.path.join(HERE, "..", "scenes", "paper", "reduction-notes.md")).read().rstrip())
    L.append("")
    out = os.path.join(docs, "reproduction.md")
    with open(out + ".partial", "w") as f:
        f.write("\n".join(L) + "\n")
    os.replace(out + ".partial", out)
    print(f"make_reproduction: wrote {out} and {figdir}/")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
